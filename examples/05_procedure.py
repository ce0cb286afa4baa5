"""A servicing procedure onboard: steps that run by themselves and stop where the ground must say.

``TeleopClient.load_procedure`` uploads the steps (``P/tc/procedure`` load); the arm checks them
whole, each from where the previous one leaves it, and answers. ``start_procedure`` runs them; the
arm holds at each gate (here: the ``wait`` between the two moves, and any step marked ``gate``) and
on anomalies, and ``P/tm/procedure`` says so with a hold id. The script answers each hold with
``go`` naming that id: one round trip per gate, however many steps run between gates. While the
script holds command authority its client sends a heartbeat; were it to stop, the arm would hold.

    python examples/05_procedure.py [--connect tcp/127.0.0.1:7447] [--autonomy step]
"""

from __future__ import annotations

import argparse
import time

from era_client import TeleopClient
from era_common.zenoh_session import DEFAULT_ENDPOINT, add_zenoh_arguments, options_from_args

OUT_RAD = [0.2, 0.1, -0.1, 0.2, 0.0, 0.0]
HOME_RAD = [0.0] * 6
STEPS = [
    {"kind": "move", "joints": OUT_RAD},
    {"kind": "wait"},  # a gate and nothing else: the ground looks before the arm goes home
    {"kind": "move", "joints": HOME_RAD},
]


def answered(client: TeleopClient, seq: int, timeout_s: float) -> dict:
    answer = client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=timeout_s)
    print(f"seq {seq}: {answer['code']}: {answer['message']}")
    if answer["code"] != "accepted":
        raise SystemExit(1)
    return answer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--autonomy", choices=["anomaly", "contact", "step"], default="anomaly")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per step")
    add_zenoh_arguments(parser, default_connect=[DEFAULT_ENDPOINT])
    args = parser.parse_args()
    with TeleopClient(options_from_args(args), prefix=args.prefix) as client:
        link = client.link()
        round_trip = link["up_delay_s"] + link["down_delay_s"]
        client.wait_for(lambda c: c.state() is not None and c.procedure() is not None, timeout=round_trip + 10)
        client.claim_authority()  # its heartbeat runs while it holds authority
        try:
            answered(client, client.load_procedure("out and home", STEPS, args.autonomy), round_trip + 30)
            answered(client, client.start_procedure(), round_trip + 30)
            answered_holds: set[int] = set()
            t0 = time.monotonic()
            while True:
                client.wait_for(
                    lambda c: c.procedure()["state"] in ("done", "aborted", "failed")
                    or (c.procedure()["state"] == "held" and c.procedure()["hold"]["hold"] not in answered_holds),
                    timeout=args.timeout + round_trip,
                )
                status = client.procedure()
                if status["state"] != "held":
                    break
                hold = status["hold"]
                print(f"held at step {status['step']} (hold {hold['hold']}, {hold['reason']}): {hold['message']}")
                answered_holds.add(hold["hold"])
                answered(client, client.go(hold["hold"]), round_trip + 10)
            steps = ", ".join(f"{s['what']}: {s['state']}" for s in status["steps"])
            took = time.monotonic() - t0
            print(f"procedure {status['state']} in {took:.1f} s ({len(answered_holds)} holds): {steps}")
        finally:
            client.release_authority()
    print("done")


if __name__ == "__main__":
    main()
