"""Tools (issue 24): the capture envelope over seeded misalignments, a tool change's duration and the
wrist's peak force at capture and release, and tracking with each tool against the cutter's.

(a) Envelope: ``--trials`` seeded slot misalignments (``--tool-misalign``'s ``ToolMisalign``) inside the
    capture envelope (up to 90 % of 5 mm and 2°) and as many outside it (beyond 110 % of one or the
    other), over the three tools in turn, each tried both ways: a capture (the flange empty, settled on
    the tool's nominal slot frame, ``ToolInterface.capture``) and a stow (the tool in hand, settled there,
    ``ToolInterface.stow``). Inside: every one taken, the tool pulled onto its new frame (residual after
    0.5 s), the wrist's peak force over that 0.5 s. Outside: every one refused, the welds unchanged and
    the tool still where it was after 0.5 s (its drift).

(b) Changes: the onboard change (``plan_tool_change`` + ``ToolChangeTask`` on ``ArmSimulation``, the
    server's own pieces, stepped as fast as it goes, no Zenoh) cutter -> gripper -> inspector -> cutter
    from home, with nominal slots and with the slots 3 mm and 1° off (inside the envelope); and one with
    them 8 mm off (outside: the change fails, the tool safe). Per change: planning wall time, planned
    and onboard duration, the peak wrist force while capturing and releasing, the capture's misalignment.

(c) Tracking: with each tool in hand, a ``P/tc/tool_pose`` line of its tip (0.088 m at 0.05 and 0.1 m/s,
    from a working pose), the tip's largest lateral deviation from the line and its miss at the end.

(d) The flap from the ground (``--flap``; alone unless ``--only`` names more): an ``era-sim`` process
    (``--no-cameras``, real time, the link ``--delay`` each way, default 2.5 s as era-sim's own) and a
    move-and-wait operator (``harness.flap``): three cuts that free a flap, a change to the gripper and a
    fold of the flap to 120°, each sent only once the previous one's ending event is seen in telemetry.
    Per operation: when it was sent and its end seen (ground clock), its onboard check (arrival to the
    answer: the plan), its onboard work (the answer to its ending event, the arm's stamps; and in sim
    time); in all: wall time, commands sent, round trips, the work, the RTF and the load. The fold's
    wrist force (``P/tm/wrench``) by phase (``P/tm/task``): the median while approaching (the gripper's
    weight carried) and the peak in each phase, against the onboard limit; the flap's angle at the end.

Run from the repository root::

    MUJOCO_GL=egl python benchmarks/bench_tools.py
    MUJOCO_GL=egl python benchmarks/bench_tools.py --flap             # (d) only: about 4 minutes
    MUJOCO_GL=egl python benchmarks/bench_tools.py --quick
"""

from __future__ import annotations

import argparse
import math
import time

import harness
import numpy as np
from harness.flap import FOLD_DEG, flap_steps, load1, move_and_wait, sim_and_ground

from era_common.kinematics import forward_kinematics
from era_common.model import SceneModel
from era_common.tool_change import plan_tool_change
from era_common.tools import CAPTURE_TOL_DEG, CAPTURE_TOL_M, TOOLS
from sim_server.arm import ArmSimulation
from sim_server.tool_change import ToolChangeTask
from sim_server.tool_interface import CaptureRefused, ToolMisalign
from tests.tool_cases import lateral_deviation_m, q_at_slot, tip_line, wrist_forces

SETTLE_S = 0.3
WATCH_S = 0.5


def run(sim: ArmSimulation, seconds: float) -> float:
    """Step ``sim``; the largest wrist force norm (N) on the way."""
    return max(wrist_forces(sim, seconds))


def draw(rng: np.random.Generator, inside: bool) -> tuple[float, float]:
    """A misalignment (m, rad): inside up to 90 % of both tolerances, outside beyond 110 % of one."""
    if inside:
        return rng.uniform(0.0, 0.9 * CAPTURE_TOL_M), math.radians(rng.uniform(0.0, 0.9 * CAPTURE_TOL_DEG))
    if rng.random() < 0.5:
        return rng.uniform(1.1 * CAPTURE_TOL_M, 4 * CAPTURE_TOL_M), math.radians(rng.uniform(0, CAPTURE_TOL_DEG))
    return rng.uniform(0.0, CAPTURE_TOL_M), math.radians(rng.uniform(1.1 * CAPTURE_TOL_DEG, 4 * CAPTURE_TOL_DEG))


def trial(scene: SceneModel, tool: str, action: str, misalign: ToolMisalign, q_slot: np.ndarray) -> dict:
    """One capture or stow of ``tool`` with the slots off by ``misalign``."""
    sim = ArmSimulation(scene, tool_misalign=misalign, blanket_material=None)
    sim.reset(q_slot)
    sim.tools.reset(None if action == "capture" else tool)
    run(sim, SETTLE_S)
    ids = scene.tools[tool]
    holder = scene.wrist_site if action == "stow" else ids.slot_site  # what holds the tool until the switch

    def offset() -> np.ndarray:
        return sim.data.site_xpos[ids.mount_site] - sim.data.site_xpos[holder]

    before = offset()
    welds = (int(sim.data.eq_active[ids.hold_eq]), int(sim.data.eq_active[ids.stow_eq]))
    try:
        found = sim.tools.capture(tool) if action == "capture" else sim.tools.stow()
    except CaptureRefused as exc:
        run(sim, WATCH_S)
        after = (int(sim.data.eq_active[ids.hold_eq]), int(sim.data.eq_active[ids.stow_eq]))
        drift = float(np.linalg.norm(offset() - before))  # still where its weld holds it
        m = exc.misalignment
        return {"taken": False, "mm": m.position_m * 1e3, "deg": m.angle_deg, "drift_m": drift, "welds": welds == after}
    peak = run(sim, WATCH_S)
    frame = scene.wrist_site if action == "capture" else ids.slot_site
    residual = float(np.linalg.norm(sim.data.site_xpos[ids.mount_site] - sim.data.site_xpos[frame]))
    return {"taken": True, "mm": found.position_m * 1e3, "deg": found.angle_deg, "peak_n": peak, "residual_m": residual}


def envelope_section(out: harness.Report, scene: SceneModel, trials: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    slots = {t.name: q_at_slot(t.name) for t in TOOLS}
    rows, raw = [], []
    for inside in (True, False):
        for action in ("capture", "stow"):
            results = []
            for k in range(trials):
                tool = TOOLS[k % len(TOOLS)].name
                offset_m, angle_rad = draw(rng, inside)
                misalign = ToolMisalign(offset_m, angle_rad, int(rng.integers(2**31)))
                results.append(trial(scene, tool, action, misalign, slots[tool]) | {"tool": tool})
            raw += [r | {"inside": inside, "action": action} for r in results]
            taken = [r for r in results if r["taken"]]
            refused = [r for r in results if not r["taken"]]
            peaks = [r["peak_n"] for r in taken]
            rows.append(
                [
                    "inside" if inside else "outside",
                    action,
                    len(results),
                    f"{len(taken)}/{len(results)}",
                    f"{max(r['mm'] for r in results):.2f} mm, {max(r['deg'] for r in results):.2f}°",
                    harness.spread(peaks, ".1f") if peaks else "-",
                    f"{max(r['residual_m'] for r in taken) * 1e6:.1f} µm" if taken else "-",
                    f"{max(r['drift_m'] for r in refused) * 1e6:.2f} µm, welds kept {sum(r['welds'] for r in refused)}"
                    f"/{len(refused)}"
                    if refused
                    else "-",
                ]
            )
    out.table(
        [
            "misalignment",
            "action",
            "trials",
            "taken",
            "largest measured",
            "peak wrist force (N)",
            "residual after 0.5 s",
            "refused: tool drift, welds unchanged",
        ],
        rows,
        title="(a) The capture envelope (5 mm, 2°): seeded slot misalignments, a capture and a stow each",
    )
    per_tool = {}
    for r in raw:
        if r["taken"]:
            per_tool.setdefault((r["tool"], r["action"]), []).append(r["peak_n"])
    out.table(
        ["tool", "mass (kg)", "capture", "stow (release)"],
        [
            [
                t.name,
                t.mass_kg,
                harness.spread(per_tool.get((t.name, "capture"), [math.nan]), ".1f"),
                harness.spread(per_tool.get((t.name, "stow"), [math.nan]), ".1f"),
            ]
            for t in TOOLS
        ],
        title="(a) Peak wrist force (N) inside the envelope, per tool: median (min..max)",
    )
    out.data["envelope"] = raw


def change(scene: SceneModel, sim: ArmSimulation, tool: str) -> dict:
    """One change to ``tool`` from where ``sim`` stands: plan, run to its end."""
    t0 = time.perf_counter()
    plan = plan_tool_change(
        scene, tool, sim.tools.in_hand, sim.q_target, sim.shaper.velocity_limit_radps, sim.shaper.accel_limit_radps2
    )
    planning_s = time.perf_counter() - t0
    task = ToolChangeTask(plan, sim)
    sim.start_motion(task)
    peaks = {"capture": 0.0, "release": 0.0}
    while not task.finished:
        sim.step()
        if task.phase in peaks:
            peaks[task.phase] = max(peaks[task.phase], float(np.linalg.norm(sim.scene.wrist_wrench(sim.data)[0])))
    last = sim.tools.last
    return {
        "from": plan.tool_from,
        "to": tool,
        "state": task.state,
        "message": task.message,
        "planning_s": planning_s,
        "planned_s": plan.duration_s,
        "onboard_s": task.elapsed_s,
        "peak_capture_n": peaks["capture"],
        "peak_release_n": peaks["release"],
        "capture_mm": None if last is None else last.position_m * 1e3,
        "in_hand": sim.tools.in_hand,
    }


def change_row(r: dict) -> list[str]:
    """One row of (b)'s table."""
    figures = (r["planning_s"], r["planned_s"], r["onboard_s"], r["peak_capture_n"], r["peak_release_n"])
    formats = (".2f", ".1f", ".1f", ".2f", ".2f")
    cells = [format(v, f) for v, f in zip(figures, formats, strict=True)]
    return [r["case"], f"{r['from']} -> {r['to']}", r["state"], *cells, f"{r['capture_mm']:.2f}"]


def changes_section(out: harness.Report, scene: SceneModel, sequence: list[str]) -> None:
    raw = []
    cases = {"nominal slots": None, "slots 3 mm, 1° off": ToolMisalign(0.003, math.radians(1.0), 7)}
    for label, misalign in cases.items():
        sim = ArmSimulation(scene, tool_misalign=misalign, blanket_material=None)
        raw += [change(scene, sim, tool) | {"case": label} for tool in sequence]
    sim = ArmSimulation(scene, tool_misalign=ToolMisalign(0.008, 0.0, 7), blanket_material=None)
    r = change(scene, sim, sequence[0]) | {"case": "slots 8 mm off"}
    raw.append(r)
    rows = [change_row(x) for x in raw]
    out.table(
        [
            "slots",
            "change",
            "end",
            "planning (s)",
            "planned (s)",
            "onboard (s)",
            "peak force capture (N)",
            "peak force release (N)",
            "last misalignment (mm)",
        ],
        rows,
        title="(b) Tool changes from home, each from where the last ended (sim time; planning: wall time here)",
    )
    out.note(f"the 8 mm case: {r['message']}; in hand afterwards: {r['in_hand']}")
    out.data["changes"] = raw


def tracking_section(out: harness.Report, scene: SceneModel, speeds: list[float]) -> None:
    rows, raw = [], []
    for tool in TOOLS:
        for speed in speeds:
            q_end, start, goal, tips = tip_line(scene, tool.name, speed)
            deviation = lateral_deviation_m(tips, start[:3, 3], goal)
            miss = float(np.linalg.norm(tips[-1] - goal))
            fk = float(np.linalg.norm(forward_kinematics(q_end, tool.length_m)[:3, 3] - tips[-1]))
            raw.append({"tool": tool.name, "speed": speed, "deviation_m": deviation, "miss_m": miss, "fk_m": fk})
            rows.append(
                [tool.name, tool.mass_kg, speed, f"{deviation * 1e3:.4f}", f"{miss * 1e3:.4f}", f"{fk * 1e6:.2f}"]
            )
    out.table(
        [
            "tool",
            "mass (kg)",
            "speed (m/s)",
            "max lateral deviation (mm)",
            "miss at the end (mm)",
            "tip vs FK of the joints (µm)",
        ],
        rows,
        title="(c) Tracking with each tool: a 0.088 m line of its tip from a working pose",
    )
    out.data["tracking"] = raw


def flap_section(out: harness.Report, scene: SceneModel, delay_s: float, speed: float) -> None:
    wrench: list[tuple[float, float]] = []  # (onboard stamp, ‖force‖ N)
    phases: list[tuple[float, str]] = []  # the fold's P/tm/task: (onboard stamp, phase)

    def on_sample(kind: str, body: dict) -> None:
        if kind == "wrench":
            wrench.append((float(body["stamp"]), float(np.linalg.norm(body["force"]))))
        elif kind == "task" and body.get("task") == "fold":
            phases.append((float(body["stamp"]), str(body.get("phase") or body["state"])))

    load_start = load1()
    with sim_and_ground(delay_s, speed) as (_sim, client):
        limit_n = float((client.info().get("wrench") or {}).get("limit_force_n", math.nan))
        client.add_listener(on_sample)
        try:
            row = move_and_wait(client, flap_steps(scene, back_to_cutter=False))
            client.wait_for(lambda c: bool(c.flaps()) and abs(c.flaps()[0]["angle_deg"] - FOLD_DEG) < 5, timeout=30)
            flaps = client.flaps()
        finally:
            client.remove_listener(on_sample)
    load_end = load1()
    rtt = 2 * delay_s
    ops = row["operations"]
    rows = [
        [
            o.name,
            f"{o.sent_s:.1f}",
            f"{o.seen_s:.1f}",
            f"{o.check_s:.2f}",
            f"{o.work_s:.1f}",
            f"{o.work_sim_s:.1f}",
            f"{o.seen_s - o.sent_s - o.work_s - o.check_s:.2f}",
            o.end,
        ]
        for o in ops
    ]
    out.table(
        [
            "operation",
            "sent at s",
            "its end seen at s",
            "onboard check s",
            "onboard work s",
            "sim s",
            "seen − sent − check − work s (the RTT)",
            "end",
        ],
        rows,
        title=f"(d) the flap from the ground, move-and-wait, link {delay_s:g} + {delay_s:g} s (RTT {rtt:g} s)",
    )
    wall, work = row["wall_s"], row["work_wall_s"]
    out.table(
        [
            "wall s",
            "commands",
            "round trips",
            "onboard work s (sim s)",
            "onboard checks s",
            "wall − work − checks s (÷ RTT)",
            "wall ÷ work",
            "RTF",
            "load average (start, end)",
        ],
        [
            [
                f"{wall:.1f}",
                row["commands"],
                row["trips"],
                f"{work:.1f} ({row['work_sim_s']:.1f})",
                f"{row['checks_s']:.1f}",
                f"{wall - work - row['checks_s']:.1f} ({(wall - work - row['checks_s']) / rtt:.2f})",
                f"{wall / work:.3f}",
                f"{row['rtf'] / speed:.3f}",
                f"{load_start:.2f}, {load_end:.2f}",
            ]
        ],
        title="(d) in all (the baseline: the onboard work, the arm's own time for the same operations)",
    )
    fold = next(o for o in ops if o.kind == "fold")
    in_fold = [(t, f) for t, f in wrench if fold.answer_stamp <= t <= fold.end_stamp]
    by_phase: dict[str, list[float]] = {}
    for t, f in in_fold:
        before = [p for s, p in phases if s <= t]
        by_phase.setdefault(before[-1] if before else "approach", []).append(f)
    weight = harness.med(by_phase.get("approach", [math.nan]))
    rows = [
        [phase, len(forces), f"{harness.med(forces):.2f}", f"{max(forces):.2f}", f"{max(forces) / limit_n:.3f}"]
        for phase, forces in by_phase.items()
    ]
    peak = max(f for _, f in in_fold) if in_fold else math.nan
    rows.append(
        [
            "the whole fold",
            len(in_fold),
            f"{harness.med([f for _, f in in_fold]):.2f}",
            f"{peak:.2f}",
            f"{peak / limit_n:.3f}",
        ]
    )
    out.table(
        ["phase (P/tm/task)", "wrench samples", "median ‖F‖ N", "peak ‖F‖ N", f"peak ÷ limit ({limit_n:g} N)"],
        rows,
        title=f"(d) the fold's wrist force by phase (P/tm/wrench; the gripper carried: {weight:.2f} N median "
        "while approaching)",
    )
    out.note(f"  flaps at the end: {[(f['id'], round(f['angle_deg'], 2)) for f in flaps]}; the fold: {fold.message}")
    out.data["flap"] = {
        **{k: v for k, v in row.items() if k != "operations"},
        "operations": [o.__dict__ for o in ops],
        "fold_wrench": in_fold,
        "fold_phases": phases,
        "flaps": flaps,
        "load": [load_start, load_end],
        "limit_force_n": limit_n,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=60, help="(a) misalignments per side and action")
    parser.add_argument("--seed", type=int, default=24)
    parser.add_argument("--only", choices=["envelope", "changes", "tracking", "flap"], action="append")
    parser.add_argument("--speeds", type=float, nargs="+", default=[0.05, 0.1], help="(c) line speeds, m/s")
    parser.add_argument("--flap", action="store_true", help="(d) the flap from the ground (alone without --only)")
    parser.add_argument("--delay", type=float, default=2.5, help="(d) link delay each way, s")
    parser.add_argument("--speed", type=float, default=1.0, help="(d) era-sim --speed (default 1: real time)")
    quick = {"trials": 3, "speeds": [0.1], "delay": 0.2, "speed": 4.0}
    args = harness.parse_args(parser, quick=quick, timeout_s=1800.0)
    sections = set(args.only or ([] if args.flap else ["envelope", "changes", "tracking"]))
    if args.flap:
        sections.add("flap")
    out = harness.Report("bench_tools", args.json)
    scene = SceneModel()
    with harness.bounded(args.timeout):
        if "envelope" in sections:
            envelope_section(out, scene, args.trials, args.seed)
        if "changes" in sections:
            sequence = ["gripper"] if args.quick else ["gripper", "inspector", "cutter"]
            changes_section(out, scene, sequence)
        if "tracking" in sections:
            tracking_section(out, scene, args.speeds)
        if "flap" in sections:
            flap_section(out, scene, args.delay, args.speed)
    out.finish()


if __name__ == "__main__":
    main()
