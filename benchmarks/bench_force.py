"""The wrist force/torque sensor (issue 23): what it reads of the tool at rest, and what it costs.

(a) Static: the arm held still by its controller at a few poses, the sensor (``WristSensor``, the
    sim's own, default noise, seeded) reads the cutter's weight in the scene's gravity: expected
    m·|g| held up, in the sensor frame. Per pose: the noise-free reading against the expected
    (MuJoCo's), the measured noise σ per axis, the share of single samples within 2 % of the weight
    + 3σ per component (99.7 % expected of Gaussian noise), and the mean of 1 s of samples (500)
    against 2 % + 3σ/√n.

(b) Cost: the physics loop's CPU (the physics thread of an in-process ``SimServer``, cameras off,
    zero delay, no subscriber) and its real-time factor, with the wrench on (100 Hz, and 500 Hz) and
    off, the off case twice: on the packaged model (MuJoCo still computes its sensors) and on the
    model with the sensors deleted (``mjSpec``: what the physics cost before the sensor existed).
    Variants interleaved, order rotated every repeat; medians, ratios to the sensorless baseline.

(c) Cutting: the blanket's resistance (``sim_server.cutting_force``) as the wrist sensor feels it,
    against the model, over cut speeds 0.02..0.1 m/s. Fixed lines (``CUT_LINES``) planned from home
    and cut (``plan_cut`` + ``CutTask`` on ``ArmSimulation``, stepped as fast as it goes, no Zenoh);
    after every tick the sim's own ``WristSensor`` (default noise, seeded) is read, as the server
    does. Over the cutting phase's cruise (its speed ramps left out) the measured external force is
    the reading turned into the world, reversed, less the tool's weight held up (``P/tm/wrench``'s
    convention), projected on the blanket plane. The model's prediction for each line is its force at
    the planned depth, the commanded speed along the line and the planned roll of the disc (its yaw
    to the line), plain blanket: what the ground could predict from the plan alone. Printed per
    speed: the prediction, the measured median and p90 of its magnitude, their ratio, the median
    residual of the measurement against the model evaluated on the tip's actual state (noise,
    inertial load and the tick's lag), and the cut's lateral deviation. ``--plot PATH`` writes a PNG
    (matplotlib). ``--no-feedforward``: the controller without the wrist sensor's feed-forward.

Run from the repository root::

    MUJOCO_GL=egl python benchmarks/bench_force.py
    MUJOCO_GL=egl python benchmarks/bench_force.py --quick
    MUJOCO_GL=egl python benchmarks/bench_force.py --only cutting --plot /tmp/cutting_force.png
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import harness
import mujoco
import numpy as np

from era_common.assets import SCENE_XML
from era_common.cut import plan_cut
from era_common.cut.params import CUT_DEPTH_N_M, Phase
from era_common.link_settings import LinkSettings
from era_common.model import SceneModel
from era_common.wrench_settings import WrenchSettings
from era_common.zenoh_session import ZenohOptions
from sim_server.arm import ArmSimulation
from sim_server.config import ServerConfig
from sim_server.cut import CutTask
from sim_server.cutting_force import DEFAULT_MATERIAL, cutting_force_uvn
from sim_server.server import SimServer
from sim_server.wrist_sensor import WristSensor

#: Poses (rad) clear of both satellites: home, and three with every joint turned.
POSES = {
    "home": np.zeros(6),
    "A": np.array([0.3, 0.2, -0.4, 0.5, 0.2, 0.7]),
    "B": np.array([-0.6, 0.5, -0.9, 0.8, -0.4, -1.2]),
    "C": np.array([1.2, -0.3, 0.6, -0.5, 1.0, 0.4]),
}
CUTTER = "cutter"
#: The cut lines of (c): (u, v) of start and end on the blanket (m), 0.25-0.3 m long, three directions.
CUT_LINES = {
    "L1": ((-0.15, -0.10), (0.15, -0.10)),
    "L2": ((-0.05, 0.20), (0.10, -0.05)),
    "L3": ((0.20, 0.15), (-0.05, 0.05)),
}
SPEEDS_MPS = (0.02, 0.04, 0.06, 0.08, 0.1)


def static_reading(scene: SceneModel, q: np.ndarray, samples: int, settle_s: float, seed: int) -> dict:
    """The arm settled at ``q``; then ``samples`` sensor readings, one per tick."""
    sim = ArmSimulation(scene)
    sim.reset(q)
    for _ in range(round(settle_s / sim.dt_s)):
        sim.step()
    settings = WrenchSettings()
    sensor = WristSensor(scene, sim.data, settings, seed=seed)
    cutter = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, CUTTER)
    mass_kg = float(scene.model.body_subtreemass[cutter])
    world_R_site = sim.data.site_xmat[scene.wrist_site].reshape(3, 3)
    expected = world_R_site.T @ (-mass_kg * scene.model.opt.gravity)  # held up, in the sensor frame
    forces, truth = np.empty((samples, 3)), np.empty((samples, 3))
    for i in range(samples):
        sim.step()
        sensor.read()
        forces[i] = sensor.force_n
        truth[i] = scene.wrist_wrench(sim.data)[0]
    weight_n = mass_kg * float(np.linalg.norm(scene.model.opt.gravity))
    sigma = settings.noise_force_n
    single_bound = 0.02 * weight_n + 3 * sigma
    mean_bound = 0.02 * weight_n + 3 * sigma / np.sqrt(samples)
    return {
        "weight_n": weight_n,
        "truth_error_n": float(np.abs(truth - expected).max()),
        "sigma_n": forces.std(axis=0).tolist(),
        "within_single": float(np.mean(np.abs(forces - expected) <= single_bound)),
        "mean_error_n": float(np.abs(forces.mean(axis=0) - expected).max()),
        "mean_bound_n": float(mean_bound),
        "single_bound_n": float(single_bound),
    }


def sensorless_scene() -> SceneModel:
    """The packaged scene with its sensors deleted (the model as it was before the wrist sensor)."""
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    for sensor in list(spec.sensors):
        spec.delete(sensor)
    return SceneModel(spec.compile())


def physics_cost(scene: SceneModel, wrench: WrenchSettings | None, window_s: float) -> dict:
    """One in-process sim server for ``window_s`` after a 1 s warm-up: its physics thread's CPU (cores)
    and its real-time factor (sim time stepped per wall second)."""
    config = ServerConfig(
        link=LinkSettings(0.0, 0.0),
        cameras=False,
        wrench=wrench,
        seed=1,
        zenoh=ZenohOptions(mode="peer", listen=[harness.free_endpoint()]),
    )
    server = SimServer(config, scene=scene)
    server.start()
    try:
        thread = server.serve_in_thread()
        time.sleep(1.0)
        cpu0, wall0, sim0 = harness.thread_cpu_s(thread.native_id), time.monotonic(), server.sim.data.time
        time.sleep(window_s)
        cpu1, wall1, sim1 = harness.thread_cpu_s(thread.native_id), time.monotonic(), server.sim.data.time
    finally:
        server.stop()
    return {"cores": (cpu1 - cpu0) / (wall1 - wall0), "rtf": (sim1 - sim0) / (wall1 - wall0)}


def tool_weight_n(scene: SceneModel) -> np.ndarray:
    """The tool's weight (N, world): the sensor holds it up at rest."""
    tool = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, CUTTER)
    return float(scene.model.body_subtreemass[tool]) * np.asarray(scene.model.opt.gravity)


def predicted_inputs(scene: SceneModel, plan, speed_mps: float) -> dict:
    """What the model is given for ``plan``'s cruise: the planned depth, the commanded velocity along the
    line (u, v, n; m/s) and the disc's normal on the blanket plane (the planned roll)."""
    b = scene.blanket
    return {
        "depth_m": b.thickness / 2 - CUT_DEPTH_N_M,
        "velocity_uvn": (speed_mps * np.array(b.plane_vector(plan.direction))).tolist(),
        "disc_uv": list(b.plane_vector(plan.world_R_tool[:, 1])[:2]),
    }


def predicted_force_uvn(scene: SceneModel, inputs: dict, speed_mps: float | None = None) -> np.ndarray:
    """The model's force (u, v, n; N) on plain blanket for ``predicted_inputs`` (at another speed if given)."""
    velocity = np.array(inputs["velocity_uvn"])
    if speed_mps is not None:
        velocity = velocity / np.linalg.norm(velocity) * speed_mps
    b = scene.blanket
    return np.array(cutting_force_uvn(DEFAULT_MATERIAL, b.thickness, inputs["depth_m"], velocity, inputs["disc_uv"]))


def cut_felt(scene: SceneModel, line: tuple, speed_mps: float, seed: int, feedforward: bool) -> dict:
    """One cut from home at ``speed_mps``; the sensor's reading over the cutting phase's cruise."""
    b = scene.blanket
    (u0, v0), (u1, v1) = line
    plan = plan_cut(b.from_plane([u0, v0, 0.0]), b.from_plane([u1, v1, 0.0]), speed_mps, scene)
    sim = ArmSimulation(scene, wrench_feedforward=feedforward)
    sensor = WristSensor(scene, sim.data, WrenchSettings(), seed=seed)
    task = CutTask(plan, sim)
    sim.start_motion(task)
    weight = tool_weight_n(scene)
    felt, model, cut_s = [], [], 0.0
    planned_s = plan.durations_s[Phase.CUTTING]
    ramp_s = 1.0  # era_common.trajectory.LINE_RAMP_S: the cut's speed ramps at each end
    while not task.finished:
        applied = sim.resistance.force_world_n  # the model on the tip's state this tick
        sim.step()
        sensor.read()
        if task.phase != Phase.CUTTING:
            continue
        cut_s += sim.dt_s
        if ramp_s <= cut_s <= planned_s - ramp_s:
            world_R_site = sim.data.site_xmat[scene.wrist_site].reshape(3, 3)
            external = -(world_R_site @ sensor.force_n) - weight
            felt.append(b.plane_vector(external))
            model.append(b.plane_vector(applied))
    felt_uvn, model_uvn = np.array(felt), np.array(model)
    magnitude = np.linalg.norm(felt_uvn[:, :2], axis=1)
    direction_uv = np.array(b.plane_vector(plan.direction)[:2])
    result = task.result()
    inputs = predicted_inputs(scene, plan, speed_mps)
    return {
        "model_inputs": inputs,
        "predicted_uvn": predicted_force_uvn(scene, inputs).tolist(),
        "yaw_deg": float(np.degrees(np.arcsin(min(1.0, abs(plan.world_R_tool[:, 1] @ plan.direction))))),
        "median_n": float(np.median(magnitude)),
        "p10_n": float(np.percentile(magnitude, 10)),
        "p90_n": float(np.percentile(magnitude, 90)),
        "along_median_n": float(np.median(-felt_uvn[:, :2] @ direction_uv)),
        "residual_median_n": float(np.median(np.linalg.norm(felt_uvn - model_uvn, axis=1))),
        "samples": len(magnitude),
        "completion": result["completion"],
        "deviation_max_mm": 1e3 * result["deviation_max_m"],
        "depth_error_max_mm": 1e3 * result["depth_error_max_m"],
        "duration_ratio": result["cutting_duration_ratio"],
    }


def cutting_section(out: harness.Report, lines: dict, speeds: tuple, feedforward: bool, plot: Path | None) -> None:
    scene = SceneModel()
    runs = {}
    for k, (name, line) in enumerate(lines.items()):
        for speed in speeds:
            runs[name, speed] = cut_felt(scene, line, speed, seed=k, feedforward=feedforward)
            print(f"  {name} at {speed:g} m/s: measured median {runs[name, speed]['median_n']:.3f} N", flush=True)
    out.data["cutting"] = {f"{name}@{speed}": r for (name, speed), r in runs.items()}
    rows = []
    for name in lines:
        for speed in speeds:
            r = runs[name, speed]
            predicted = float(np.linalg.norm(r["predicted_uvn"][:2]))
            rows.append([
                name,
                f"{r['yaw_deg']:.0f}°",
                f"{speed:g}",
                f"{predicted:.3f}",
                f"{r['median_n']:.3f}",
                f"{r['p90_n']:.3f}",
                f"{r['median_n'] / predicted:.3f}",
                f"{r['residual_median_n']:.3f}",
                f"{r['deviation_max_mm']:.3f}",
                f"{100 * r['completion']:.2f} %",
                f"{r['duration_ratio']:.3f}",
            ])  # fmt: skip
    out.table(
        ["line", "disc yaw", "speed (m/s)", "model (N)", "measured median (N)", "p90 (N)", "median / model",
         "residual vs model on the actual state, median (N)", "lateral deviation max (mm)", "completion",
         "cutting time / plan"],
        rows,
        title=f"(c) cutting force in the blanket plane, wrist sensor (σ {WrenchSettings().noise_force_n} N) vs model; "
        f"wrench feed-forward {'on' if feedforward else 'off'}",
    )  # fmt: skip
    if plot is not None:
        write_plot(scene, lines, speeds, runs, plot)


def write_plot(scene: SceneModel, lines: dict, speeds: tuple, runs: dict, path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("--plot needs matplotlib, which is not installed: pip install -e '.[plot]'; no plot written")
        return
    fig, ax = plt.subplots(figsize=(7, 4.5))
    dense = np.linspace(0.005, 0.1, 60)
    for k, name in enumerate(lines):
        color = f"C{k}"
        first = runs[name, speeds[0]]
        model = [np.hypot(*predicted_force_uvn(scene, first["model_inputs"], s)[:2]) for s in dense]
        ax.plot(dense, model, color=color, lw=1.5, label=f"{name} model (disc yaw {first['yaw_deg']:.0f}°)")
        med = [runs[name, s]["median_n"] for s in speeds]
        low = [runs[name, s]["median_n"] - runs[name, s]["p10_n"] for s in speeds]
        high = [runs[name, s]["p90_n"] - runs[name, s]["median_n"] for s in speeds]
        ax.errorbar(speeds, med, yerr=[low, high], fmt="o", color=color, capsize=3, label=f"{name} measured (p10..p90)")
    ax.set_xlabel("cut speed (m/s)")
    ax.set_ylabel("force in the blanket plane (N)")
    ax.set_title("Cutting force: wrist sensor against the model (mid-plane depth, plain blanket)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    print(f"plot written to {path}")


def static_section(out: harness.Report, args) -> None:
    scene = SceneModel()
    static = {name: static_reading(scene, q, args.samples, args.settle, seed=i) for i, (name, q) in
              enumerate(POSES.items())}  # fmt: skip
    out.data["static"] = static
    first = next(iter(static.values()))
    headers = ["pose", "noise-free − expected (N)", "σ measured x / y / z (N)", "samples within 2 % + 3σ"]
    headers += [f"mean of {args.samples} − expected (N)", "bound 2 % + 3σ/√n (N)", "met"]
    out.table(
        headers,
        [
            [
                name,
                f"{r['truth_error_n']:.1e}",
                " / ".join(f"{s:.4f}" for s in r["sigma_n"]),
                f"{100 * r['within_single']:.2f} %",
                f"{r['mean_error_n']:.5f}",
                f"{r['mean_bound_n']:.5f}",
                "yes" if r["mean_error_n"] <= r["mean_bound_n"] else "NO",
            ]
            for name, r in static.items()
        ],
        title=f"(a) static: the cutter's weight, {first['weight_n']:.4f} N, set σ "
        f"{WrenchSettings().noise_force_n} N; single-sample bound {first['single_bound_n']:.4f} N",
    )


def cost_section(out: harness.Report, args) -> None:
    scene = SceneModel()
    bare = sensorless_scene()
    variants = {
        "no sensor in the model, wrench off": (bare, None),
        "sensor in the model, wrench off": (scene, None),
        "wrench on, 100 Hz": (scene, WrenchSettings()),
        "wrench on, 500 Hz": (scene, WrenchSettings(rate_hz=500.0)),
    }
    runs: dict[str, list[dict]] = {name: [] for name in variants}
    for _repeat, name in harness.rotations(list(variants), args.repeats):
        runs[name].append(physics_cost(*variants[name], args.window))
    out.data["cost"] = runs
    base = harness.med(r["cores"] for r in runs["no sensor in the model, wrench off"])
    rows = []
    for name, results in runs.items():
        cores = harness.med(r["cores"] for r in results)
        rows.append([
            name,
            harness.spread([r["cores"] for r in results], ".4f"),
            harness.ratio(cores, base),
            harness.spread([r["rtf"] for r in results], ".4f"),
        ])  # fmt: skip
    out.table(
        ["variant", "physics thread, cores: median (min..max)", "/ no sensor", "real-time factor"],
        rows,
        title=f"(b) the physics loop's CPU, {args.repeats} repeats × {args.window:g} s, interleaved",
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=500, help="static readings per pose (one per 2 ms tick)")
    parser.add_argument("--settle", type=float, default=2.0, help="settling time before reading (s)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--window", type=float, default=6.0, help="measured seconds per cost run")
    parser.add_argument("--only", choices=["static", "cost", "cutting"], action="append", help="run these sections")
    parser.add_argument("--lines", type=int, default=len(CUT_LINES), help="cut lines of (c), the first N")
    parser.add_argument("--speeds", type=float, nargs="+", default=list(SPEEDS_MPS), help="cut speeds of (c), m/s")
    parser.add_argument("--no-feedforward", action="store_true", help="(c) without the wrist sensor's feed-forward")
    parser.add_argument("--plot", type=Path, metavar="PNG", help="(c): the force against speed as a PNG (matplotlib)")
    quick = {"samples": 50, "settle": 0.2, "repeats": 1, "window": 1.0, "lines": 1, "speeds": [0.1]}
    args = harness.parse_args(parser, quick=quick, timeout_s=1200.0)
    sections = set(args.only or ["static", "cost", "cutting"])
    out = harness.Report("bench_force", args.json)
    harness.ensure_mujoco_gl()
    with harness.bounded(args.timeout):
        if "static" in sections:
            static_section(out, args)
        if "cost" in sections:
            cost_section(out, args)
        if "cutting" in sections:
            chosen = dict(list(CUT_LINES.items())[: args.lines])
            cutting_section(out, chosen, tuple(args.speeds), not args.no_feedforward, args.plot)
    out.finish()


if __name__ == "__main__":
    main()
