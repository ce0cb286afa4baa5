"""Aligning the blade by joints and in Cartesian terms (issue 22): round trips, wall time, final error.

A scripted operator brings the blade tip onto a marked point of the blanket's outer surface, within
1 mm and 1 degree of square, through the console's own panels (a ``ConsoleApp`` in this process,
its ``TeleopClient`` on an ``era-sim`` at ``--delay`` s each way, default 2.5 + 2.5 s), three ways:

* **(a) joint sliders**: each round, the operator moves the one joint (on the sliders' 0.1 degree
  grid) that reduces the error most (mm + degrees, on the ground model), sends it (Apply), waits for
  the telemetry to settle, and looks again; until within 1 mm and 1 degree, no joint helps, or
  ``--max-rounds``;
* **(b) jogs in the tool camera's frame**: 10, 1 and 0.1 mm and 5, 1 and 0.1 degree jogs of the ghost
  (each the largest step that fits what is left, the turns first), then one Send joint move;
* **(c) the handle with the fixture on** (depth 0: the outer surface, the blade square): one drag
  of the handle onto the mark, then one Send joint move.

Each starts from rest at the same pose, 0.1 m off the blanket and 0.1 m beside the mark with the
blade 8 degrees off square (the alignment after a gross approach); a cold start: the console
started with the sim, nothing in flight. A round trip is one command sent and its telemetry
settled (every joint rate below 2e-4 rad/s for 0.3 s, the target the one sent). Reported per way:
round trips, jogs or drags, wall time from the first action to the settled telemetry, the error
then (telemetered blade tip against the mark, blade against square).

**(d) jog latency** (server side, this process): ``--jogs`` 1 mm jogs of the ghost in the tool
camera frame, 0.5 s apart: jog -> the ghost's scene update queued (the jog returns: inverse
kinematics, sliders and ghost nodes), and jog -> the predicted tool view of the new ghost pose
handed to the page's frame channel (``FrameHub``). Goal: median <= 150 ms.

Run from the repository root::

    MUJOCO_GL=egl python benchmarks/bench_align.py             # about 4 minutes
    MUJOCO_GL=egl python benchmarks/bench_align.py --quick     # zero delay, 5 jogs: proves it runs
"""

from __future__ import annotations

import argparse
import math
import time

import harness
import numpy as np
from harness import free_endpoint, med, percentile, started
from harness.teleop import peer_client

from console.app import ConsoleApp
from console.jog import JOG_STEPS, blade_roll_rad, square_error_rad
from console.panels.tool import STEP_LABELS
from console.prediction import PREDICTED_NAME
from era_common.cut.planning import blade_rotation
from era_common.kinematics import forward_kinematics, inverse_kinematics, rotation_error
from era_common.rotations import axis_angle_matrix, wxyz_to_matrix

MARK_UV_M = (0.12, -0.08)  # the marked point, blanket (u, v), on its outer surface
WITHIN_M, WITHIN_RAD = 1e-3, math.radians(1.0)
SETTLED_RADPS, SETTLED_S = 2e-4, 0.3
SLIDER_STEP_RAD = math.radians(0.1)
ROLL_RAD = math.radians(60.0)  # every joint 7 degrees or more from its limits over the blanket


def mark_m(blanket) -> np.ndarray:
    return blanket.from_plane(np.array([*MARK_UV_M, blanket.thickness / 2]))


def start_q(blanket) -> np.ndarray:
    """The start: 0.1 m off the blanket, 0.1 m along u from the mark, the blade 8 degrees off square
    (so far from the blanket's centre the arm is near the end of its reach: 0.25 m off is out of it)."""
    T = np.eye(4)
    T[:3, :3] = axis_angle_matrix(blanket.v, math.radians(8.0)) @ blade_rotation(blanket, ROLL_RAD)
    T[:3, 3] = mark_m(blanket) + 0.1 * blanket.normal + 0.1 * blanket.u
    return inverse_kinematics(T)


def task_error(world_T_tool: np.ndarray, blanket) -> tuple[float, float]:
    """(m, rad): the blade tip from the mark, the blade from square."""
    return float(np.linalg.norm(world_T_tool[:3, 3] - mark_m(blanket))), square_error_rad(world_T_tool[:3, :3], blanket)


def telemetered_T(state: dict) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = wxyz_to_matrix(state["tool"]["wxyz"]), state["tool"]["position"]
    return T


def settle(client, q_sent, timeout_s: float = 120.0) -> dict:
    """Wait until the telemetry shows the arm at rest on the target ``q_sent``; that joint state."""
    deadline, still_since = time.monotonic() + timeout_s, None
    while time.monotonic() < deadline:
        state = client.state()
        on_target = state is not None and np.abs(np.subtract(state["target"], q_sent)).max() < 1e-6
        if on_target and np.abs(state["velocity"]).max() < SETTLED_RADPS:
            still_since = still_since or time.monotonic()
            if time.monotonic() - still_since >= SETTLED_S:
                return state
        else:
            still_since = None
        time.sleep(0.02)
    raise TimeoutError(f"the arm did not settle on {np.round(q_sent, 4).tolist()} within {timeout_s} s")


def send_and_settle(app, client, q) -> dict:
    app.joints.pose_ghost(q)
    app.joints.send_joint_targets()
    return settle(client, app.joints.slider_targets_rad)


# -- the three operators ---------------------------------------------------------------------------
def by_sliders(app, client, max_rounds: int) -> dict:
    blanket = app.scene_model.blanket
    lower, upper = app.scene_model.joint_lower_rad, app.scene_model.joint_upper_rad
    state, rounds, t0 = client.state(), 0, time.monotonic()

    def cost(q) -> float:
        e_m, e_rad = task_error(forward_kinematics(q), blanket)
        return e_m / WITHIN_M + e_rad / WITHIN_RAD

    while rounds < max_rounds:
        if all(e <= w for e, w in zip(task_error(telemetered_T(state), blanket), (WITHIN_M, WITHIN_RAD), strict=True)):
            break
        q = np.asarray(state["target"], dtype=float)
        here, best = cost(q), None
        for i in range(6):
            grid = np.arange(math.ceil(lower[i] / SLIDER_STEP_RAD), math.floor(upper[i] / SLIDER_STEP_RAD) + 1)
            for value in grid * SLIDER_STEP_RAD:
                trial = q.copy()
                trial[i] = value
                c = cost(trial)
                if best is None or c < best[0]:
                    best = (c, trial)
        if best is None or best[0] >= here - 1e-9:
            break  # no single joint helps: the operator is stuck
        state = send_and_settle(app, client, best[1])
        rounds += 1
    return {"round_trips": rounds, "actions": rounds, "wall_s": time.monotonic() - t0, "state": state}


def by_jogs(app, client) -> dict:
    tool, blanket, t0 = app.tool, app.scene_model.blanket, time.monotonic()
    tool.frame.value = "tool camera"
    jogs = 0
    for _ in range(2000):
        T = forward_kinematics(app.ctx.ghost_q)
        axes = tool.frames.world_R_frame("tool camera", T)
        square = blade_rotation(blanket, blade_roll_rad(T[:3, :3], blanket))
        turn = axes.T @ rotation_error(square, T[:3, :3])  # what is left to turn, camera axes (rad)
        move = axes.T @ (mark_m(blanket) - T[:3, 3])  # what is left to move, camera axes (m)
        pick = _largest_fitting(turn, 1) or _largest_fitting(move, 0)
        if pick is None:
            break
        name, step = pick
        tool.step.value = STEP_LABELS[step]
        if not tool.jog(name).reached:
            break
        jogs += 1
    app.tool.send_joint_move()
    state = settle(client, app.ctx.ghost_q)
    return {"round_trips": 1, "actions": jogs, "wall_s": time.monotonic() - t0, "state": state}


def _largest_fitting(left, kind: int) -> tuple[str, int] | None:
    """The jog (name, step index) of the largest step that fits the largest of ``left``'s components
    (``kind`` 0: moves, m; 1: turns, rad), or None when even the smallest does not."""
    axis = int(np.argmax(np.abs(left)))
    for step in range(len(JOG_STEPS) - 1, -1, -1):
        if abs(left[axis]) >= 0.5 * JOG_STEPS[step][kind]:  # nearer after the jog than before
            return f"{'+' if left[axis] > 0 else '-'}{'r' if kind else ''}{'xyz'[axis]}", step
    return None


def by_handle(app, client) -> dict:
    tool, blanket, t0 = app.tool, app.scene_model.blanket, time.monotonic()
    tool.depth_mm.value = 0.0
    tool.fixture.value = True  # the ghost onto the fixture: on the surface, the blade square
    tool.drag_handle_to(mark_m(blanket))
    tool.send_joint_move()
    state = settle(client, app.ctx.ghost_q)
    tool.fixture.value = False
    return {"round_trips": 1, "actions": 1, "wall_s": time.monotonic() - t0, "state": state}


# -- (d) jog latency -------------------------------------------------------------------------------
def jog_latency(app, n: int) -> dict:
    tool = app.tool
    tool.frame.value = "tool camera"
    tool.step.value = STEP_LABELS[1]
    scene_s, frame_s = [], []
    for k in range(n):
        time.sleep(0.5)
        t0 = time.perf_counter()
        tool.jog("+x" if k % 2 == 0 else "-x")
        scene_s.append(time.perf_counter() - t0)
        q = app.ctx.ghost_q
        deadline = t0 + 2.0
        while time.perf_counter() < deadline:
            frame = app.frames.latest(PREDICTED_NAME)
            if frame is not None and np.abs(np.subtract(frame.meta.get("q", []) or [9] * 6, q)).max() < 1e-9:
                frame_s.append(time.perf_counter() - t0)
                break
            time.sleep(0.002)
        else:
            frame_s.append(float("nan"))
    return {"scene_s": scene_s, "frame_s": frame_s}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--delay", type=float, default=2.5, help="the link's delay each way (s)")
    parser.add_argument("--max-rounds", type=int, default=40, help="(a): give up after this many round trips")
    parser.add_argument("--jogs", type=int, default=40, help="(d): jogs timed")
    args = harness.parse_args(parser, argv, quick={"delay": 0.0, "max_rounds": 3, "jogs": 5}, timeout_s=1800.0)
    harness.ensure_mujoco_gl()
    out = harness.Report("bench_align", args.json, delay_s=args.delay)
    with harness.bounded(args.timeout):
        run(args, out)
    out.finish()
    return 0


def run(args, out: harness.Report) -> None:
    endpoint = free_endpoint()
    cmd = ["-m", "sim_server", "--listen", endpoint, "--no-cameras"]
    cmd += ["--up-delay", str(args.delay), "--down-delay", str(args.delay)]
    with started(cmd, "era-sim") as sim, peer_client(endpoint) as client:
        sim.wait_line("sim server up")
        app = ConsoleApp(client, port=harness.free_port())
        try:
            client.wait_for(lambda c: c.state() is not None, timeout=60)
            app.ctx.prediction.wait_ready()
            blanket = app.scene_model.blanket
            q0 = start_q(blanket)
            rows = []
            for label, operate in (
                ("(a) joint sliders", lambda: by_sliders(app, client, args.max_rounds)),
                ("(b) jogs, tool camera frame", lambda: by_jogs(app, client)),
                ("(c) handle, fixture on", lambda: by_handle(app, client)),
            ):
                send_and_settle(app, client, q0)  # the start, at rest (not counted)
                result = operate()
                e_m, e_rad = task_error(telemetered_T(result["state"]), blanket)
                within = e_m <= WITHIN_M and e_rad <= WITHIN_RAD
                rows.append([label, result["round_trips"], result["actions"], f"{result['wall_s']:.1f}",
                             f"{e_m * 1e3:.2f}", f"{math.degrees(e_rad):.2f}", "yes" if within else "no"])  # fmt: skip
                out.data[label] = {k: v for k, v in result.items() if k != "state"} | {
                    "error_m": e_m,
                    "error_rad": e_rad,
                }
            out.table(
                ["way", "round trips", "jogs / drags / sends", "wall s", "tip to mark mm", "from square °", "within"],
                rows,
                title=f"Alignment onto a mark at {args.delay:g} s + {args.delay:g} s",
            )
            lat = jog_latency(app, args.jogs)
            out.data["jog_latency"] = lat
            out.table(
                ["jog ->", "median ms", "p90 ms", "max ms", "n"],
                [
                    [name, f"{med(v) * 1e3:.1f}", f"{percentile(v, 90) * 1e3:.1f}", f"{max(v) * 1e3:.1f}", len(v)]
                    for name, v in (
                        ("ghost scene update", lat["scene_s"]),
                        ("predicted frame sent", lat["frame_s"]),
                    )
                ],
                title=f"(d) jog latency, server side, {args.jogs} jogs of 1 mm, 0.5 s apart (goal: median <= 150 ms)",
            )
        finally:
            app.close()


if __name__ == "__main__":
    raise SystemExit(main())
