"""The standard flap (issues 24 and 25), as ``bench_tools.py --flap`` and ``bench_procedure.py`` run it
from the ground: its cuts, the fold, an ``era-sim`` with a ground client holding command authority, and
the move-and-wait operator that sends one operation at a time, each once it has seen the last one's
result in telemetry.

The flap is three sides of a 0.30 m x 0.15 m rectangle centred on the blanket (``FLAP_UV``, blanket
coordinates u, v in m, cut in this order, each from where the last ended; the fourth side, v = -0.075,
is the hinge), then the blanket tool (``gripper``) and a fold of its free edge (``EDGE``) to
``FOLD_DEG``: the flap of ``tests/test_fold.py``.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from era_client import TeleopClient
from era_common.model import SceneModel
from harness.procs import Proc, free_endpoint, started
from harness.teleop import peer_client

FLAP_UV = (
    ((-0.15, -0.075), (-0.15, 0.075)),  # a side, 0.15 m
    ((-0.15, 0.075), (0.15, 0.075)),  # the free edge, 0.30 m
    ((0.15, 0.075), (0.15, -0.075)),  # the other side, 0.15 m
)
EDGE = [[-0.15, 0.075], [0.15, 0.075]]  # the free edge, as a fold names it
FOLD_DEG = 120.0
SPEED_MPS = 0.1
#: Each operation's ending events (``P/tm/events``), by its kind.
ENDINGS = {
    "cut": ("cut_done", "cut_aborted", "cut_failed"),
    "tool_change": ("tool_change_done", "tool_change_aborted", "tool_change_failed"),
    "fold": ("fold_done", "fold_aborted", "fold_failed"),
}


def load1() -> float:
    """The 1-minute load average now."""
    return os.getloadavg()[0]


def flap_lines(scene: SceneModel) -> list[tuple[list[float], list[float]]]:
    """``FLAP_UV`` in the world frame (m): (start, end) per cut."""
    b = scene.blanket
    return [tuple(b.from_plane([*uv, 0.0]).tolist() for uv in line) for line in FLAP_UV]


def cut_steps(scene: SceneModel) -> list[dict]:
    """The three cuts as procedure steps."""
    return [{"kind": "cut", "start": s, "end": e, "speed": SPEED_MPS} for s, e in flap_lines(scene)]


def flap_steps(scene: SceneModel, back_to_cutter: bool = True) -> list[dict]:
    """The whole flap: the cuts, the change to the gripper, the fold; and the change back to the cutter."""
    steps = [
        *cut_steps(scene),
        {"kind": "tool_change", "tool": "gripper"},
        {"kind": "fold", "edge": EDGE, "angle_deg": FOLD_DEG},
    ]
    return [*steps, {"kind": "tool_change", "tool": "cutter"}] if back_to_cutter else steps


def step_name(step: dict) -> str:
    """A short name for a step: ``cut 1``, ``change to gripper``, ``fold to 120°``."""
    if step["kind"] == "tool_change":
        return f"change to {step['tool']}"
    if step["kind"] == "fold":
        return f"fold to {step['angle_deg']:g}°"
    return step["kind"]


@contextlib.contextmanager
def sim_and_ground(delay_s: float, speed: float, *extra: str) -> Iterator[tuple[Proc, TeleopClient]]:
    """A fresh ``era-sim`` (``--no-cameras``, the link ``delay_s`` each way, ``--speed``, ``extra`` flags)
    and a ground client holding command authority (its heartbeat running), once the ground sees the arm;
    yields (sim, client)."""
    endpoint = free_endpoint()
    cmd = ["-m", "sim_server", "--listen", endpoint, "--up-delay", str(delay_s), "--down-delay", str(delay_s)]
    cmd += ["--no-cameras", "--speed", str(speed), *extra]
    with started(cmd, "era-sim") as sim:
        sim.wait_line("sim server up")
        with peer_client(endpoint) as client:
            client.wait_for(lambda c: c.state() is not None and c.procedure() is not None, timeout=60 + 4 * delay_s)
            client.link()  # the client's SentCommand gets the link's delays
            if not client.claim_authority()["granted"]:
                raise RuntimeError("command authority not granted")
            try:
                yield sim, client
            finally:
                with contextlib.suppress(Exception):
                    client.release_authority()


def answer_of(client: TeleopClient, seq: int, timeout: float) -> dict:
    """The ``accepted`` / ``rejected`` event answering the command ``seq``."""
    return client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=timeout)


def arrival_s(client: TeleopClient, seq: int) -> float:
    """When the command ``seq`` reached the arm (onboard wall s): its stamp plus the up delay."""
    sent = next(c for c in client.sent_commands() if c.seq == seq)
    return sent.reaches_arm_s if sent.reaches_arm_s is not None else sent.stamp


def events_after(client: TeleopClient, after: int) -> list[dict]:
    """The events that came after ``after`` (an ``event_count``)."""
    return client.events()[-(client.event_count - after) :] if client.event_count > after else []


class SimClock:
    """The sim's clock against the arm's wall clock, from the joint states (``stamp``, ``sim_time``) seen
    while it is attached: sim seconds between two onboard stamps, and the real-time factor."""

    def __init__(self, client: TeleopClient):
        self.client = client
        self.stamps: list[float] = []
        self.sim: list[float] = []
        client.add_listener(self._on)

    def _on(self, kind: str, body: dict) -> None:
        if kind == "joint_states":
            self.stamps.append(float(body["stamp"]))
            self.sim.append(float(body["sim_time"]))

    def close(self) -> None:
        self.client.remove_listener(self._on)

    def sim_s(self, stamp0: float, stamp1: float) -> float:
        """Sim seconds between two onboard stamps (interpolated between joint states)."""
        return float(np.interp(stamp1, self.stamps, self.sim) - np.interp(stamp0, self.stamps, self.sim))

    def rtf(self) -> float:
        """Sim time over the arm's wall time since attached."""
        span = self.stamps[-1] - self.stamps[0] if len(self.stamps) > 1 else 0.0
        return (self.sim[-1] - self.sim[0]) / span if span > 0 else math.nan


@dataclass
class Operation:
    """One operation of the move-and-wait operator, as the ground saw it."""

    name: str
    kind: str
    seq: int
    sent_s: float  # monotonic, ground
    seen_s: float = math.nan  # monotonic, ground: its ending event seen
    check_s: float = math.nan  # onboard: arrival -> answer (the plan)
    work_s: float = math.nan  # onboard wall: answer -> ending event
    work_sim_s: float = math.nan
    answer_stamp: float = math.nan
    end_stamp: float = math.nan
    end: str = ""
    message: str = ""
    extra: dict = field(default_factory=dict)


def send(client: TeleopClient, step: dict) -> int:
    """Send ``step`` (a procedure step) as its own telecommand; the ``seq``."""
    if step["kind"] == "cut":
        return client.start_cut(step["start"], step["end"], step.get("speed", SPEED_MPS))
    if step["kind"] == "tool_change":
        return client.change_tool(step["tool"])
    if step["kind"] == "fold":
        return client.fold(step["angle_deg"], edge=step["edge"])
    raise ValueError(f"no telecommand for a {step['kind']!r} step (cut, tool_change, fold)")


def move_and_wait(client: TeleopClient, steps: list[dict], timeout_s: float = 900.0) -> dict:
    """The move-and-wait operator: each of ``steps`` sent as its own telecommand only once the previous
    one's ending event (``cut_done``, ``tool_change_done``, ``fold_done``) is seen; every one must end
    done. Returns the operations, the wall time from the first send to the last ending seen, the round
    trips (one per command: the ground waits for each one's result) and the sim's RTF."""
    clock = SimClock(client)
    ops: list[Operation] = []
    t0 = time.monotonic()
    try:
        for k, step in enumerate(steps):
            after = client.event_count
            name = step_name(step) if step["kind"] != "cut" else f"cut {k + 1}"
            op = Operation(name, step["kind"], send(client, step), time.monotonic() - t0)
            ops.append(op)
            answer = answer_of(client, op.seq, timeout_s)
            if answer["code"] != "accepted":
                raise RuntimeError(f"{name}: rejected: {answer['message']}")
            event = client.wait_for_event(ENDINGS[step["kind"]], timeout=timeout_s, after=after)
            op.seen_s = time.monotonic() - t0
            op.answer_stamp, op.end_stamp = float(answer["stamp"]), float(event["stamp"])
            op.check_s = op.answer_stamp - arrival_s(client, op.seq)
            op.work_s = op.end_stamp - op.answer_stamp
            op.work_sim_s = clock.sim_s(op.answer_stamp, op.end_stamp)
            op.end, op.message = event["code"], event["message"]
            op.extra = {"result": event.get("result")}
            if not event["code"].endswith("_done"):
                raise RuntimeError(f"{name}: {event['code']}: {event['message']}")
        wall = time.monotonic() - t0
        rtf = clock.rtf()
    finally:
        clock.close()
    return {
        "operations": ops,
        "wall_s": wall,
        "from_start_s": wall,
        "commands": len(ops),
        "trips": len(ops),
        "step_wall_s": [o.work_s for o in ops],
        "work_wall_s": sum(o.work_s for o in ops),
        "work_sim_s": sum(o.work_sim_s for o in ops),
        "step_sim_s": [o.work_sim_s for o in ops],
        "checks_s": sum(o.check_s for o in ops),
        "gates": 0,
        "rtf": rtf,
    }
