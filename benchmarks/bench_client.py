"""Benchmark the client satellite's motion on its docking latch during a cut across a taped seam.

One straight cut (``plan_cut`` + ``CutTask`` on ``ArmSimulation``, stepped as fast as it goes, no Zenoh)
across a seam, run on each docking variant in the same process:

* ``fixed``: the blade's reaction is not put on the blanket (``client_moves=False``): the client stays at
  rest, as before it had a mass;
* ``latched``: the model's docking latch (``era_common/assets/README.md``, *The client satellite*);
* ``soft (k/10)``, with ``--soft``: the latch's stiffnesses a tenth (damping ratios kept), a client
  held by something much softer than a latch (a probe before its latches close): how the motion scales.
  Not much softer: under the scene's 2.5 m/s² the client's weight tips it about the latch (its centre of
  mass 0.75 m above it: 656 N·m/rad of negative stiffness), so at k/100 (500 N·m/rad) it falls over.

For each, over the cutting phase: the client's motion (its body frame's displacement from rest, mm, and
rotation, mrad: peak and RMS; the blanket centre's displacement, mm), the cut's lateral deviation in the
blanket's own frame (what ``P/tm/task`` reports, mm) and in the world frame (the tip against the line where
it was planned), the completion and the peak cutting force.

    python benchmarks/bench_client.py
    python benchmarks/bench_client.py --soft --speed 0.05
    python benchmarks/bench_client.py --quick        # the fixed and latched runs, a shorter line
"""

from __future__ import annotations

import argparse
import copy

import harness
import numpy as np

from era_common.cut import plan_cut
from era_common.cut.geometry import across_line_m
from era_common.model import SceneModel
from sim_server.arm import ArmSimulation
from sim_server.blanket_features import Seam
from sim_server.cut import CutTask


def softened(scene: SceneModel, factor: float) -> SceneModel:
    """A copy of ``scene`` whose docking latch is ``factor`` times as stiff, its damping ratios kept
    (damping x sqrt(factor)) and its preload still carrying the client's weight at rest (springref / factor)."""
    model = copy.deepcopy(scene.model)
    client = scene.client
    joints = model.dof_jntid[client.dof_adr]
    model.jnt_stiffness[joints] *= factor
    model.dof_damping[client.dof_adr] *= np.sqrt(factor)
    model.qpos_spring[client.qpos_adr] /= factor
    return SceneModel(model)


def rotation_angle_rad(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def run_variant(scene: SceneModel, client_moves: bool, uv_start, uv_end, seam: Seam, speed_mps: float) -> dict:
    """One docking variant: a fresh ``ArmSimulation`` on ``scene`` cutting the line (``cut_line``)."""
    sim = ArmSimulation(scene, blanket_features=(seam,), client_moves=client_moves)
    return cut_line(sim, uv_start, uv_end, speed_mps)


def peak_rms(values) -> tuple[float, float]:
    """``(max, RMS)`` of a series (0, 0 when empty)."""
    a = np.asarray(values, float)
    return (float(a.max()), float(np.sqrt(np.mean(a**2)))) if a.size else (0.0, 0.0)


def cut_line(sim: ArmSimulation, uv_start, uv_end, speed_mps: float, on_tick=None) -> dict:
    """Cut the line from ``uv_start`` to ``uv_end`` (blanket plane, m) at ``speed_mps`` with ``sim`` as it stands
    (its first arm at rest, its blanket features set), stepped as fast as it goes; the figures over the cutting
    phase (module docstring). ``on_tick(sim)``, when given, is called after every step of the cutting phase."""
    scene = sim.scene
    blanket = sim.blanket_now()
    start, end = blanket.from_plane([*uv_start, 0.0]), blanket.from_plane([*uv_end, 0.0])
    plan = plan_cut(start, end, speed_mps, scene, q_current=sim.q_target, blanket=blanket)
    task = CutTask(plan, sim)
    sim.start_motion(task)
    client, rest = scene.client, scene.client.world_T_client_rest
    center_rest = np.asarray(scene.blanket.center, float)
    shift_mm, turn_mrad, center_mm, world_dev_mm, force_n = [], [], [], [], []
    for _ in range(int(120.0 / sim.dt_s)):
        sim.step()
        if task.phase == "cutting":
            moved = client.moved_from_rest(client.world_T_client(sim.data))
            shift_mm.append(np.linalg.norm(sim.data.xpos[client.body] - rest[:3, 3]) * 1e3)
            turn_mrad.append(rotation_angle_rad(moved[:3, :3]) * 1e3)
            center_mm.append(np.linalg.norm(moved[:3, :3] @ center_rest + moved[:3, 3] - center_rest) * 1e3)
            tip = sim.data.site_xpos[scene.tool_site]
            world_dev_mm.append(across_line_m(tip - plan.start_m, plan.direction, plan.normal) * 1e3)
            force_n.append(float(np.linalg.norm(sim.resistance.force_world_n)))
            if on_tick is not None:
                on_tick(sim)
        if task.finished:
            break
    res = task.result()
    return {
        "state": res["state"],
        "completion": res["completion"],
        "shift_mm": peak_rms(shift_mm),
        "turn_mrad": peak_rms(turn_mrad),
        "center_mm": peak_rms(center_mm),
        "dev_blanket_mm": (res["deviation_max_m"] * 1e3, res["deviation_rms_m"] * 1e3),
        "dev_world_mm": peak_rms(world_dev_mm),
        "force_peak_n": max(force_n, default=0.0),
        "line_m": plan.length_m,
    }


#: The line of the runs: along u at v = 0.05 m, across a 30 mm taped seam along v at u = 0 (2.5 times the
#: blanket's resistance over its width): the force steps up and down as the blade crosses it.
SEAM = Seam(0.0, -0.3, 0.0, 0.3, 0.03)
LINE_V_M = 0.05


def seam_line(half_length_m: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The line's ends ``(u, v)`` on the blanket plane (m): from ``-half_length_m`` to ``+half_length_m`` along u."""
    return (-half_length_m, LINE_V_M), (half_length_m, LINE_V_M)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=0.1, help="cut speed (m/s)")
    parser.add_argument("--half-length", type=float, default=0.25, help="half the line's length along u (m)")
    parser.add_argument("--soft", action="store_true", help="also run a latch a tenth as stiff")
    args = harness.parse_args(parser, argv, quick={"half_length": 0.1})
    out = harness.Report("bench_client", args.json)
    with harness.bounded(900.0):
        run(args, out)
    out.finish()
    return 0


def run(args, out: harness.Report) -> None:
    scene = SceneModel()
    seam = SEAM
    uv_start, uv_end = seam_line(args.half_length)
    variants = [("fixed", scene, False), ("latched", scene, True)]
    if args.soft:
        variants.append(("soft (k/10)", softened(scene, 0.1), True))
    rows = []
    for name, variant_scene, moves in variants:
        r = run_variant(variant_scene, moves, uv_start, uv_end, seam, args.speed)
        out.data[name] = r
        rows.append(
            [
                name,
                r["state"],
                f"{100 * r['completion']:.2f}",
                f"{r['shift_mm'][0]:.4f} / {r['shift_mm'][1]:.4f}",
                f"{r['turn_mrad'][0]:.4f} / {r['turn_mrad'][1]:.4f}",
                f"{r['center_mm'][0]:.4f} / {r['center_mm'][1]:.4f}",
                f"{r['dev_blanket_mm'][0]:.4f} / {r['dev_blanket_mm'][1]:.4f}",
                f"{r['dev_world_mm'][0]:.4f} / {r['dev_world_mm'][1]:.4f}",
                f"{r['force_peak_n']:.2f}",
            ]
        )
    out.table(
        [
            "client",
            "state",
            "compl %",
            "shift mm pk/rms",
            "turn mrad pk/rms",
            "blanket ctr mm pk/rms",
            "dev blanket mm max/rms",
            "dev world mm max/rms",
            "force pk N",
        ],
        rows,
        title=f"a {2 * args.half_length:.2f} m cut at {args.speed:g} m/s across a 30 mm seam (u = 0)",
    )


if __name__ == "__main__":
    raise SystemExit(main())
