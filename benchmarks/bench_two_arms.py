"""Benchmark issue 26's two arms: the held client during a cut, real time with two arms, the holder's reach.

(1) **The cut with and without the holder holding** (load-independent: ``ArmSimulation`` stepped as fast as it
    goes, in process, no Zenoh). ``bench_client.py``'s line across a taped seam (``bench_client.cut_line``: a
    0.5 m cut along u at v = 0.05 m at 0.1 m/s across a 30 mm seam at u = 0), cut by the first arm from home:

    * ``free``: the holder at its stow (``HOLDER.home_rad``), the client on its docking latch alone;
    * ``held``: the holder driven to the grapple fixture first (its joints by world-frame IK on its base, as
      ``tests/test_two_arms.py`` does, then its PID to rest there), the fixture captured
      (``HolderArm.capture``: the weld, the brakes on), then the same cut.

    Both simulations step the same time before the cut (the holder's move). Over the cutting phase: the client
    body's motion (its frame's displacement, mm, and rotation, deg, from where it was when the cut began: what the
    cut does to it) and its shift and turn from its rest on the latch (``bench_client``'s: a hold also sets the
    client down where the capture locked it), peak and RMS; the cut's lateral deviation in the
    blanket's frame (what ``P/tm/task`` reports, mm); the wrist sensor's force (N, the first arm's); the
    holder's largest brake torque (N·m); and the ratios held/free. ``--soft`` repeats both on a latch a tenth as
    stiff (``bench_client.softened``), where the client moves ten times as much and the hold has more to do.

(2) **Real time with two arms**: a real ``SimServer`` in real time with both cameras at 15 fps (640x480), as
    ``bench_server.py`` measures it (``bench_server.measure_server``), on the scene with the holder and on the
    scene without it (``scene.xml`` compiled alone: ``era_common.model.SceneModel`` takes it, the first arm
    alone, as ``tests/test_arms.py`` checks), interleaved repeats: RTF (telemetry and the server's), joint-state
    rate, each camera's fps. The machine is shared: the load average is printed, and these figures depend on it.

(3) **The step cost**: ``ArmSimulation.step`` (setpoint, PID of both arms, ``mj_step``) per tick at rest, with
    the holder (free, and holding: weld and brakes on) and without it, interleaved rounds: µs per tick and its
    share of the 2 ms tick. Load-dependent; the fastest round (min) is the least disturbed by other processes.

(4) **The reach**: which blanket points each arm's end-effector reaches with its x axis along the blanket's
    normal (the blade's pose of ``era_common.cut.planning.blade_rotation``, at rolls 0/90/180/270°), by IK on its
    base pose (``inverse_kinematics(world_T_base=...)``): the first arm's blade tip, the holder's probe tip, on a
    grid over the blanket. The holder carries no cutter, so no cut line is the holder's: none only it can cut,
    by construction; the grid says what its reach would add if it carried one.

    python benchmarks/bench_two_arms.py
    python benchmarks/bench_two_arms.py --soft --repeats 3 --window 10
    python benchmarks/bench_two_arms.py --only cut,reach
    python benchmarks/bench_two_arms.py --quick        # a shorter line, one short repeat, a coarse grid
"""

from __future__ import annotations

import argparse
import math
import os
import time

import bench_client
import harness
import mujoco
import numpy as np
from bench_server import measure_server
from harness import med, rotations

from era_common.arms import ERA, GRAPPLE, HOLDER, world_T_from
from era_common.assets import SCENE_XML
from era_common.cut.planning import blade_rotation
from era_common.kinematics import (
    CUTTER_LENGTH_M,
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    UnreachableError,
    inverse_kinematics,
)
from era_common.model import SceneModel
from sim_server.arm import ArmSimulation

PARTS = ("cut", "rtf", "step", "reach")
#: The holder's IK seed towards the fixture (``tests/test_arms.py``'s): its grasp, every joint 0.22 rad inside.
GRASP_SEED_RAD = (0.7, 0.0, -1.3, -0.7, 0.5, 0.0)
#: Simulated time for the holder's move to the fixture (s), and for its settling after the capture.
MOVE_S, SETTLE_S = 14.0, 0.5
REACH_ROLLS_DEG = (0.0, 90.0, 180.0, 270.0)


def grasp_joint_angles_rad() -> np.ndarray:
    """The holder's joints with its probe tip on the fixture's capture frame (world-frame IK on its base)."""
    target = world_T_from(GRAPPLE.fixture_world_m, GRAPPLE.fixture_world_wxyz)
    return inverse_kinematics(
        target, q0=GRASP_SEED_RAD, tool_length_m=GRAPPLE.length_m, world_T_base=HOLDER.world_T_base()
    )


# -- (1) the cut, free and held ---------------------------------------------------------------------


def prepared(scene: SceneModel, held: bool) -> tuple[ArmSimulation, dict]:
    """A simulation with the seam, stepped ``MOVE_S + SETTLE_S``: the holder moved to the fixture and capturing it
    (``held``), or left at its stow. Returns it and what the capture found (empty when free)."""
    sim = ArmSimulation(scene, blanket_features=(bench_client.SEAM,))
    found: dict = {}
    if held:
        sim.holder.set_goal(grasp_joint_angles_rad())
    for _ in range(int(MOVE_S / sim.dt_s)):
        sim.step()
    if held:
        m = sim.holder.capture()  # GrappleRefused outside the envelope: the benchmark stops there
        found = {"capture_mm": m.position_m * 1e3, "capture_deg": m.angle_deg}
    for _ in range(int(SETTLE_S / sim.dt_s)):
        sim.step()
    return sim, found


def run_cut(scene: SceneModel, held: bool, half_length_m: float, speed_mps: float) -> dict:
    sim, found = prepared(scene, held)
    client = scene.client
    wrist_n, brake_nm, motion_mm, motion_deg, start = [], [], [], [], []

    def on_tick(s: ArmSimulation) -> None:
        wrist_n.append(float(np.linalg.norm(s.scene.wrist_wrench(s.data)[0])))
        brake_nm.append(float(np.max(np.abs(s.holder.effort))) if s.holder.holding else 0.0)
        world_T_client = client.world_T_client(s.data)
        if not start:
            start.append(world_T_client)
        moved = np.linalg.solve(start[0], world_T_client)  # the client frame since the cut began, in its own
        motion_mm.append(float(np.linalg.norm(moved[:3, 3])) * 1e3)
        motion_deg.append(math.degrees(bench_client.rotation_angle_rad(moved[:3, :3])))

    uv_start, uv_end = bench_client.seam_line(half_length_m)
    r = bench_client.cut_line(sim, uv_start, uv_end, speed_mps, on_tick=on_tick)
    r["turn_deg"] = tuple(math.degrees(v * 1e-3) for v in r["turn_mrad"])
    r["motion_mm"], r["motion_deg"] = bench_client.peak_rms(motion_mm), bench_client.peak_rms(motion_deg)
    r["wrist_n"] = bench_client.peak_rms(wrist_n)
    r["brake_peak_nm"] = max(brake_nm, default=0.0)
    r["holding"] = sim.holder.holding
    return r | found


def cut_rows(name: str, free: dict, held: dict) -> list[list[str]]:
    rows = []
    for label, r in (("free (holder stowed)", free), ("held (grappled, braked)", held)):
        rows.append(
            [
                f"{name}: {label}",
                r["state"],
                f"{100 * r['completion']:.2f}",
                f"{r['motion_mm'][0]:.3g} / {r['motion_mm'][1]:.3g}",
                f"{r['motion_deg'][0]:.3g} / {r['motion_deg'][1]:.3g}",
                f"{r['shift_mm'][0]:.3g} / {r['shift_mm'][1]:.3g}",
                f"{r['turn_deg'][0]:.3g} / {r['turn_deg'][1]:.3g}",
                f"{r['dev_blanket_mm'][0]:.4f} / {r['dev_blanket_mm'][1]:.4f}",
                f"{r['wrist_n'][0]:.2f} / {r['wrist_n'][1]:.2f}",
                f"{r['brake_peak_nm']:.1f}",
            ]
        )

    def ratio(key: str, i: int) -> str:
        return f"{held[key][i] / free[key][i]:.3g}" if free[key][i] > 0 else "n/a"

    rows.append(
        [
            f"{name}: held / free",
            "",
            "",
            f"{ratio('motion_mm', 0)} / {ratio('motion_mm', 1)}",
            f"{ratio('motion_deg', 0)} / {ratio('motion_deg', 1)}",
            f"{ratio('shift_mm', 0)} / {ratio('shift_mm', 1)}",
            f"{ratio('turn_deg', 0)} / {ratio('turn_deg', 1)}",
            f"{ratio('dev_blanket_mm', 0)} / {ratio('dev_blanket_mm', 1)}",
            f"{ratio('wrist_n', 0)} / {ratio('wrist_n', 1)}",
            "",
        ]
    )
    return rows


def run_cuts(args, out: harness.Report) -> None:
    scene = SceneModel()
    latches = [("latched", scene)] + ([("soft (k/10)", bench_client.softened(scene, 0.1))] if args.soft else [])
    rows = []
    for name, variant in latches:
        free = run_cut(variant, False, args.half_length, args.speed)
        held = run_cut(variant, True, args.half_length, args.speed)
        out.data[f"cut {name}"] = {"free": free, "held": held}
        rows += cut_rows(name, free, held)
        print(
            f"  {name}: capture {held.get('capture_mm', float('nan')):.2f} mm, "
            f"{held.get('capture_deg', float('nan')):.2f}°; holding at the end: {held['holding']}",
            flush=True,
        )
    out.table(
        [
            "latch: holder",
            "state",
            "compl %",
            "client motion mm pk/rms",
            "motion deg pk/rms",
            "shift from rest mm pk/rms",
            "turn from rest deg pk/rms",
            "dev blanket mm max/rms",
            "wrist force N pk/rms",
            "brake pk N·m",
        ],
        rows,
        title=f"a {2 * args.half_length:.2f} m cut at {args.speed:g} m/s across a 30 mm seam (u = 0), the first arm",
    )


# -- (2) real time with two arms --------------------------------------------------------------------


def first_arm_scene() -> SceneModel:
    """The scene without the holder: ``scene.xml`` compiled alone (the first arm, the tools, the satellites)."""
    return SceneModel(mujoco.MjModel.from_xml_path(str(SCENE_XML)))


def run_rtf(args, out: harness.Report) -> None:
    scenes = {"two arms": SceneModel(), "first arm alone": first_arm_scene()}
    runs: dict[str, list[dict]] = {name: [] for name in scenes}
    for r, name in rotations(list(scenes), args.repeats):
        runs[name].append(
            measure_server(cameras=True, fps=15.0, warmup_s=args.warmup, window_s=args.window, scene=scenes[name])
        )
        print(f"  repeat {r + 1}/{args.repeats}: {name} done, load average {os.getloadavg()[0]:.2f}", flush=True)
    rows = []
    for name, results in runs.items():
        out.data[f"rtf {name}"] = [{k: v for k, v in x.items() if not k.startswith("frame_")} for x in results]
        cams = sorted({c for x in results for c in x["fps"]})
        rows.append(
            [
                name,
                f"{med(x['rtf_tm'] for x in results):.4f} ({min(x['rtf_tm'] for x in results):.4f})",
                f"{med(x['rtf_server'] for x in results):.4f}",
                f"{med(x['state_hz'] for x in results):.1f}",
                ", ".join(f"{c} {med(x['fps'].get(c, 0.0) for x in results):.1f}" for c in cams),
                f"{med(x['cpu_share'] for x in results):.2f}",
                f"{med(x['others_cores'] for x in results):.2f}",
            ]
        )
    out.table(
        ["scene", "RTF telemetry med (min)", "RTF server", "joint states Hz", "fps per camera", "CPU", "others' cores"],
        rows,
        title=f"real time, both cameras at 15 fps 640x480, {args.window:g} s windows, {args.repeats} repeats (median)",
    )


# -- (3) the step cost ------------------------------------------------------------------------------


def step_us(sim: ArmSimulation, steps: int) -> float:
    """Wall µs per ``sim.step()`` over ``steps`` ticks."""
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    return (time.perf_counter() - t0) / steps * 1e6


def run_steps(args, out: harness.Report) -> None:
    two, one = SceneModel(), first_arm_scene()
    holding, _found = prepared(two, True)
    sims = {"first arm alone": ArmSimulation(one), "two arms, holder free": ArmSimulation(two)}
    sims["two arms, holding"] = holding
    for sim in sims.values():
        step_us(sim, 200)  # warm
    per: dict[str, list[float]] = {name: [] for name in sims}
    for _r, name in rotations(list(sims), args.step_rounds):
        per[name].append(step_us(sims[name], args.steps))
    base = per["first arm alone"]
    rows = []
    for name, values in per.items():
        dt_us = sims[name].dt_s * 1e6
        rows.append(
            [
                name,
                f"{sims[name].model.nv}",
                f"{med(values):.1f} ({min(values):.1f}..{max(values):.1f})",
                f"{med(values) / med(base):.2f} ({min(values) / min(base):.2f})",
                f"{100 * min(values) / dt_us:.1f} %",
            ]
        )
    out.data["step_us"] = per
    out.table(
        ["scene", "nv", "µs per tick med (min..max)", "× first arm alone med (min)", "min of the 2 ms tick"],
        rows,
        title=f"ArmSimulation.step at rest, {args.step_rounds} interleaved rounds of {args.steps} ticks",
    )


# -- (4) the reach ----------------------------------------------------------------------------------


def reach_margin_rad(world_T_target: np.ndarray, tool_length_m: float, world_T_base, seed, restarts: int) -> float:
    """The smallest joint-limit margin (rad) of the IK solution found for the target; NaN when none is."""
    try:
        q = inverse_kinematics(
            world_T_target, q0=seed, restarts=restarts, tool_length_m=tool_length_m, world_T_base=world_T_base
        )
    except UnreachableError:
        return math.nan
    return float(np.min(np.minimum(q - JOINT_LOWER_RAD, JOINT_UPPER_RAD - q)))


def run_reach(args, out: harness.Report) -> None:
    scene = SceneModel()
    blanket = scene.blanket
    su, sv = blanket.size
    us = np.linspace(-su / 2, su / 2, args.grid_u)
    vs = np.linspace(-sv / 2, sv / 2, args.grid_v)
    arms = {
        "era (blade tip)": (CUTTER_LENGTH_M, ERA.world_T_base(), None),
        "holder (probe tip)": (GRAPPLE.length_m, HOLDER.world_T_base(), GRASP_SEED_RAD),
    }
    margins = {name: np.full((len(vs), len(us)), math.nan) for name in arms}
    for name, (length_m, world_T_base, seed) in arms.items():
        for j, v in enumerate(vs):
            for i, u in enumerate(us):
                p = blanket.from_plane([u, v, 0.0])
                for roll in REACH_ROLLS_DEG:
                    T = np.eye(4)
                    T[:3, :3], T[:3, 3] = blade_rotation(blanket, math.radians(roll)), p
                    margins[name][j, i] = reach_margin_rad(T, length_m, world_T_base, seed, args.restarts)
                    if not math.isnan(margins[name][j, i]):
                        break
    grids = {name: ~np.isnan(m) for name, m in margins.items()}
    era, holder = grids["era (blade tip)"], grids["holder (probe tip)"]
    n = era.size

    def margin(name: str) -> str:
        found = margins[name][grids[name]]
        return f"{np.median(found):.2f} ({np.min(found):.2f})" if found.size else "n/a"

    out.data["reach"] = {"u_m": us.tolist(), "v_m": vs.tolist(), **{k: m.tolist() for k, m in margins.items()}}

    def row(name: str, points: np.ndarray, margin_text: str = "") -> list[str]:
        return [name, f"{int(points.sum())} / {n}", f"{100 * points.mean():.0f} %", margin_text]

    out.table(
        ["end-effector", "blanket points reached", "share", "joint-limit margin rad med (min)"],
        [
            *[row(name, g, margin(name)) for name, g in grids.items()],
            row("only the holder's probe", holder & ~era),
            row("neither", ~holder & ~era),
        ],
        title=f"x_n along the blanket normal at rolls {', '.join(f'{r:g}' for r in REACH_ROLLS_DEG)}°, "
        f"a {args.grid_u} x {args.grid_v} grid over the {su:g} x {sv:g} m blanket",
    )
    out.note("Map (rows v from +v to -v, columns u from -u to +u): E era only, H holder only, B both, . neither")
    marks = np.where(era & holder, "B", np.where(era, "E", np.where(holder, "H", ".")))
    for j in reversed(range(len(vs))):
        cells = marks[j]
        out.note(f"    v = {vs[j]:+.3f} m  " + " ".join(cells))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(PARTS), help=f"comma-separated parts of {', '.join(PARTS)}")
    parser.add_argument("--speed", type=float, default=0.1, help="cut speed (m/s)")
    parser.add_argument("--half-length", type=float, default=0.25, help="half the line's length along u (m)")
    parser.add_argument("--soft", action="store_true", help="also cut on a latch a tenth as stiff")
    parser.add_argument("--repeats", type=int, default=2, help="interleaved real-time repeats per scene")
    parser.add_argument("--warmup", type=float, default=2.0, help="real-time warm-up (s)")
    parser.add_argument("--window", type=float, default=8.0, help="real-time window (s)")
    parser.add_argument("--steps", type=int, default=2000, help="ticks per step-cost round")
    parser.add_argument("--step-rounds", type=int, default=5, help="interleaved step-cost rounds per scene")
    parser.add_argument("--grid-u", type=int, default=11, help="reach grid points along u")
    parser.add_argument("--grid-v", type=int, default=7, help="reach grid points along v")
    parser.add_argument("--restarts", type=int, default=12, help="IK random restarts per reach target")
    quick = {"half_length": 0.1, "repeats": 1, "window": 3.0, "steps": 300, "step_rounds": 2, "grid_u": 3, "grid_v": 3}
    args = harness.parse_args(parser, argv, quick=quick)
    parts = [p for p in args.only.split(",") if p]
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        parser.error(f"--only: unknown part(s) {', '.join(unknown)}; valid: {', '.join(PARTS)}")
    out = harness.Report("bench_two_arms", args.json)
    with harness.bounded(1500.0):
        for part, run in (("cut", run_cuts), ("step", run_steps), ("reach", run_reach), ("rtf", run_rtf)):
            if part in parts:
                print(f"-- {part} (load average {os.getloadavg()[0]:.2f})", flush=True)
                run(args, out)
    out.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
