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

Run from the repository root::

    MUJOCO_GL=egl python benchmarks/bench_force.py
    MUJOCO_GL=egl python benchmarks/bench_force.py --quick
"""

from __future__ import annotations

import argparse
import time

import harness
import mujoco
import numpy as np

from era_common.assets import SCENE_XML
from era_common.link_settings import LinkSettings
from era_common.model import SceneModel
from era_common.wrench_settings import WrenchSettings
from era_common.zenoh_session import ZenohOptions
from sim_server.arm import ArmSimulation
from sim_server.config import ServerConfig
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=500, help="static readings per pose (one per 2 ms tick)")
    parser.add_argument("--settle", type=float, default=2.0, help="settling time before reading (s)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--window", type=float, default=6.0, help="measured seconds per cost run")
    args = harness.parse_args(
        parser, quick={"samples": 50, "settle": 0.2, "repeats": 1, "window": 1.0}, timeout_s=600.0
    )
    out = harness.Report("bench_force", args.json)
    harness.ensure_mujoco_gl()
    with harness.bounded(args.timeout):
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
    out.finish()


if __name__ == "__main__":
    main()
