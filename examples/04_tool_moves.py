"""Cartesian moves of the blade tip: a straight line down and back, and a turn about the tip.

``TeleopClient.move_tool`` sends ``P/tc/tool_pose``: a pose of the blade tip in the world frame (the
arm base's, m) and a unit quaternion (w, x, y, z). ``path="line"`` moves the tip along a straight
line from rest, ``path="joint"`` solves inverse kinematics onboard and moves in joint space. Each
move is answered (the joints chosen, or the line's length and planned duration) one round trip
later, and the script waits for the telemetry to show the arm at rest before the next.

    python examples/04_tool_moves.py [--connect tcp/127.0.0.1:7447]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from era_client import TeleopClient
from era_common.rotations import axis_angle_matrix, matrix_to_wxyz, wxyz_to_matrix
from era_common.zenoh_session import DEFAULT_ENDPOINT, add_zenoh_arguments, options_from_args

START_RAD = [0.3, 0.2, -0.2, 0.3, 0.0, 0.0]  # a bent arm: every direction of the tip is free
DOWN_M = 0.03  # the line's length (m)
SPEED_MPS = 0.02
TURN_DEG = 5.0


def answered(client: TeleopClient, seq: int, timeout_s: float) -> dict:
    answer = client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=timeout_s)
    print(f"seq {seq}: {answer['code']}: {answer['message']}")
    if answer["code"] != "accepted":
        raise SystemExit(1)
    return answer


def at_rest(client: TeleopClient, timeout_s: float) -> dict:
    """The first joint state from now on with the arm at rest on its target."""
    since = time.time()
    client.wait_for(
        lambda c: (
            c.state()["stamp"] > since
            and np.abs(c.state()["velocity"]).max() < 1e-4
            and np.abs(np.subtract(c.state()["position"], c.state()["target"])).max() < 1e-4
        ),
        timeout=timeout_s,
    )
    return client.state()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per move")
    add_zenoh_arguments(parser, default_connect=[DEFAULT_ENDPOINT])
    args = parser.parse_args()
    with TeleopClient(options_from_args(args), prefix=args.prefix) as client:
        link = client.link()
        round_trip = link["up_delay_s"] + link["down_delay_s"]
        client.wait_for(lambda c: c.state() is not None, timeout=round_trip + 10)
        answered(client, client.move_joints(START_RAD), round_trip + 10)
        client.wait_for(lambda c: np.abs(np.subtract(c.state()["target"], START_RAD)).max() < 1e-9, args.timeout)
        tip = at_rest(client, args.timeout)["tool"]
        start = np.array(tip["position"])
        for goal in (start - [0.0, 0.0, DOWN_M], start):  # down, and back up
            seq = client.move_tool(goal, tip["wxyz"], path="line", speed=SPEED_MPS)
            t0 = time.time()
            answered(client, seq, round_trip + 10)
            client.wait_for(lambda c, g=goal: np.linalg.norm(np.subtract(c.state()["tool"]["position"], g)) < 1e-3,
                            args.timeout)  # fmt: skip
            at_rest(client, args.timeout)
            print(f"  tip at {np.round(client.state()['tool']['position'], 4).tolist()} after {time.time() - t0:.1f} s")
        R = wxyz_to_matrix(tip["wxyz"])
        turned = axis_angle_matrix(R[:, 2], np.radians(TURN_DEG)) @ R  # about the tool's z, through the tip
        before = client.state()["target"]
        answered(client, client.move_tool(start, matrix_to_wxyz(turned), path="joint"), round_trip + 10)
        client.wait_for(lambda c: np.abs(np.subtract(c.state()["target"], before)).max() > 1e-6, args.timeout)
        end = at_rest(client, args.timeout)["tool"]
        print(
            f"  turned {TURN_DEG:g} deg about the tip: tip moved {np.linalg.norm(end['position'] - start) * 1e3:.2f} mm"
        )
    print("done")


if __name__ == "__main__":
    main()
