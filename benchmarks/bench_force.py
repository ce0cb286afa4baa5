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

(d) Detection: the onboard force anomaly detector (``sim_server.cut_monitor.CutForceMonitor`` in
    ``CutTask``) on ``--lines`` seeded random lines (``tests.lines.random_line``, ``--seed``), planned from
    home at 0.1 m/s (lines the planner rejects are skipped and counted), each with one ``HardPoint`` on it
    (radius 1-3 cm, centre within half its radius of the line, the line entering it at least 6 cm after
    its start and leaving it 2 cm before its end). Each line is cut to the first tick of its cutting phase
    once; that whole state (MuJoCo's data, controller, task, monitor, the sensor's noise generator) is
    then copied for its variants, so they cut the same line with the same noise samples:

    * through the hard point with the monitor: held? (a hold before the tip reaches the edge is false,
      resumed and counted); the tip's rest past the edge (the point where the line enters the radius,
      the most it reaches in ``HELD_WATCH_S`` of phase ``held``), crossing -> hold and the noise-free force
      leaving the band -> hold (sim time, to the 2 ms tick), the deceleration the hold brakes at
      (``hold_brake_mps2`` from the setpoint it brakes from) and the budget v·t + v²/2a;
    * the same line clean (the hard point taken off the copy), with the monitor, to the end of its
      cutting phase: every hold is false (resumed, counted); stepped in lockstep with a copy without the
      monitor (``task.monitor = None``: as ``CutTask(plan, sim)``), the order swapped every tick, each
      tick's CPU (``time.thread_time_ns``) over the cutting phase: the monitor's cost;
    * the ground comparison: through the hard point with the monitor off, the server's safety monitor
      (contacts, the wrist limit) every tick, and the same detector on the ground's samples (a fresh
      ``CutForceMonitor`` fed every 5th tick's reading: ``P/tm/wrench`` at 100 Hz); its stop lands the
      link's delay (2.5 s down + 2.5 s up) after the sample it detects on. Reported: what stops the blade
      first (the wrist limit, the line's end, or the ground's stop) and where.

    Then the first ``--speed-lines`` lines again at each of ``--hold-speeds`` (planned at that speed).

Run from the repository root::

    MUJOCO_GL=egl python benchmarks/bench_force.py
    MUJOCO_GL=egl python benchmarks/bench_force.py --quick
    MUJOCO_GL=egl python benchmarks/bench_force.py --only cutting --plot /tmp/cutting_force.png
    MUJOCO_GL=egl python benchmarks/bench_force.py --only detection --lines 50
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import harness
import mujoco
import numpy as np

from era_common.assets import SCENE_XML
from era_common.cut import CutInfeasible, plan_cut
from era_common.cut.params import CUT_DEPTH_N_M, HOLD_BRAKE_MAX_MPS2, Phase
from era_common.kinematics import forward_kinematics_and_jacobian
from era_common.link_settings import LinkSettings
from era_common.model import SceneModel
from era_common.wrench_settings import WrenchSettings
from era_common.zenoh_session import ZenohOptions
from sim_server.arm import ArmSimulation
from sim_server.blanket_features import HardPoint
from sim_server.config import ServerConfig
from sim_server.cut import CutTask
from sim_server.cut.task import hold_brake_mps2
from sim_server.cut_monitor import CutForceMonitor
from sim_server.cutting_force import DEFAULT_MATERIAL, cutting_force_uvn
from sim_server.safety import SafetyMonitor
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


# -- (d) detection: the onboard force anomaly detector on seeded lines through a hard point -----------------

#: The cut speed of the detection lines (m/s) and the speeds of its per-speed subset.
DETECT_SPEED_MPS = 0.1
HOLD_SPEEDS_MPS = (0.1, 0.05, 0.02)
#: Issue 23's targets: the blade at rest at most this far past the hard point's edge (m) at 0.1 m/s, and
#: the crossing detected within this (s, sim time).
TARGET_PAST_EDGE_M = 0.005
TARGET_DETECT_S = 0.020
#: Hard points: radius uniform in this range (m), centre within half the radius of the line, the line
#: entering the radius at least ``HARD_POINT_AFTER_START_M`` after the start and leaving it at least
#: ``HARD_POINT_BEFORE_END_M`` before the end.
HARD_POINT_RADIUS_M = (0.01, 0.03)
HARD_POINT_AFTER_START_M = 0.06
HARD_POINT_BEFORE_END_M = 0.02
#: After the hold comes to rest (phase ``held``), how long the tip is watched for where it settles (s).
HELD_WATCH_S = 0.2
DETECT_SEED = 20261221


def hard_point_line(blanket, rng: np.random.Generator, max_length_m: float = 0.8) -> dict:
    """A random line (``tests.lines.random_line``, 0.2 m to ``max_length_m``) and a hard point on it:
    radius in ``HARD_POINT_RADIUS_M``, centre ``offset`` (|offset| <= radius / 2) beside the line, the line
    entering its radius (``edge_m`` along the line) at least ``HARD_POINT_AFTER_START_M`` after the start
    and leaving it ``HARD_POINT_BEFORE_END_M`` before the end; the centre on the blanket."""
    from tests.lines import random_line

    while True:
        start, end = random_line(blanket, rng, max_length_m=max_length_m)
        uv0, uv1 = np.array(blanket.plane_point(start)[:2]), np.array(blanket.plane_point(end)[:2])
        length = float(np.linalg.norm(uv1 - uv0))
        along_uv = (uv1 - uv0) / length
        across_uv = np.array([-along_uv[1], along_uv[0]])
        for _ in range(20):
            radius = rng.uniform(*HARD_POINT_RADIUS_M)
            offset = rng.uniform(-radius / 2, radius / 2)
            half_chord = float(np.sqrt(radius**2 - offset**2))
            room = length - HARD_POINT_BEFORE_END_M - 2 * half_chord - HARD_POINT_AFTER_START_M
            if room <= 0:
                continue
            edge = HARD_POINT_AFTER_START_M + rng.uniform(0, room)
            centre = uv0 + (edge + half_chord) * along_uv + offset * across_uv
            if blanket.in_outline(*centre):
                hard_point = HardPoint(float(centre[0]), float(centre[1]), float(radius))
                return {"start": start, "end": end, "uv0": uv0.tolist(), "uv1": uv1.tolist(), "length_m": length,
                        "hard_point": hard_point, "offset_m": float(offset), "edge_m": float(edge),
                        "chord_m": 2 * half_chord}  # fmt: skip


def in_plane_n(blanket, force_world) -> float:
    """The magnitude of a world force's component in the blanket plane (N)."""
    u, v, _ = blanket.plane_vector(force_world)
    return float(np.hypot(u, v))


class Cut:
    """One cut from home with the wrist sensor and the monitor, stepped to the first tick of its cutting
    phase (``to_cutting``); ``fork`` copies the whole state there (MuJoCo's data, the controller, the
    task, the monitor, the sensor's noise generator), so the variants of a line (clean, through its hard
    point, the monitor off) cut the same line from the same state with the same noise samples."""

    def __init__(self, scene: SceneModel, plan, features, seed: int):
        self.scene, self.plan = scene, plan
        self.sim = ArmSimulation(scene, blanket_features=features)
        self.sensor = WristSensor(scene, self.sim.data, WrenchSettings(), seed=seed)
        self.task = CutTask(plan, self.sim, monitor=CutForceMonitor(scene, self.sensor, plan))
        self.sim.start_motion(self.task)

    def to_cutting(self) -> Cut:
        while self.task.phase != Phase.CUTTING:
            if self.task.finished:
                raise RuntimeError(f"the cut ended before cutting: {self.task.message}")
            self.tick()
        return self

    def tick(self) -> None:
        """One physics tick as the server's: step, then the sensor's reading."""
        self.sim.step()
        self.sensor.read()

    def along_m(self) -> float:
        """The blade tip's distance along the line from its start (m)."""
        return float((self.sim.data.site_xpos[self.scene.tool_site] - self.plan.start_m) @ self.plan.direction)

    def fork(self, features=None, monitor: bool = True) -> Cut:
        """A copy of this cut; ``features`` replaces the blanket's (None: the same); ``monitor=False``: the
        task goes on without its monitor (as ``CutTask(plan, sim)``: before cutting it only waits)."""
        twin = copy.deepcopy(self)
        if features is not None:
            twin.sim.resistance.features = tuple(features)
        if not monitor:
            twin.task.monitor = None
        return twin


def ground_band(cut: Cut) -> CutForceMonitor:
    """The same detector run on the ground: a fresh monitor on the cut's sensor, to be fed every
    ``ground_every`` tick's reading (``P/tm/wrench``)."""
    return CutForceMonitor(cut.scene, cut.sensor, cut.plan)


def ground_every(sim: ArmSimulation) -> int:
    return max(1, round(1.0 / (WrenchSettings().rate_hz * sim.dt_s)))


def hold_run(cut: Cut, line: dict, max_s: float = 60.0) -> dict:
    """Cut ``line`` through its hard point with the monitor, from the first cutting tick, until the hold
    has rested ``HELD_WATCH_S`` (or the line ends). A hold before the tip reaches the edge is false: it is
    resumed, and counted."""
    sim, task, monitor, b = cut.sim, cut.task, cut.task.monitor, cut.scene.blanket
    dt, edge = sim.dt_s, line["edge_m"]
    t_cross = t_true_out = t_hold = t_held = None
    out_since_true = out_since_measured = None
    false_holds, r = [], {}
    rest_along = -np.inf
    t_end = sim.data.time + max_s
    while sim.data.time < t_end:
        was = task.phase
        q_prev, qdot_prev = sim.q_target.copy(), sim.qdot_target.copy()
        cut.tick()
        t, along = sim.data.time, cut.along_m()
        if t_cross is None and along >= edge:
            t_cross = t
        if was == Phase.CUTTING:  # the monitor checked this tick's sample (the reading of the last tick)
            band = monitor.band
            true_out = in_plane_n(b, sim.resistance.force_world_n) > band.high_n
            measured_out = not band.low_n <= monitor.force_n <= band.high_n
            out_since_true = (out_since_true if out_since_true is not None else t) if true_out else None
            out_since_measured = (out_since_measured if out_since_measured is not None else t) if measured_out else None
            if task.phase == Phase.HOLD_BRAKE:
                anomaly = task.anomaly
                if t_cross is None:
                    false_holds.append({"t_s": t, "along_m": float(anomaly.along_m), "reason": anomaly.reason,
                                        "force_n": float(anomaly.force_n),
                                        "high_n": float(anomaly.high_n)})  # fmt: skip
                else:
                    # What ``CutTask._hold_for`` brakes from: the last tick's setpoint and its rate.
                    base_T_tool, jac = forward_kinematics_and_jacobian(q_prev)
                    v0 = float(np.linalg.norm(jac[:3] @ qdot_prev))
                    brake = hold_brake_mps2(q_prev, cut.plan.direction, task.accel_limit_radps2)
                    lead = float((base_T_tool[:3, 3] - cut.plan.start_m) @ cut.plan.direction) - along
                    t_hold, t_true_out = t, out_since_true
                    r = {"reason": anomaly.reason, "learning": anomaly.learning, "hold_along_m": along,
                         "force_n": float(anomaly.force_n), "expected_n": float(anomaly.expected_n),
                         "high_n": float(anomaly.high_n), "v0_mps": v0, "brake_mps2": brake, "lead_m": lead,
                         "measured_out_s": t - out_since_measured + dt}  # fmt: skip
        if task.phase == Phase.HELD:
            if task.hold is not None and t_hold is None:  # false: before the hard point
                task.resume(task.hold.hold)
                continue
            if t_held is None:
                t_held, r["held_along_m"] = t, along
            rest_along = max(rest_along, along)
            if t - t_held >= HELD_WATCH_S:
                break
        elif task.finished or task.phase == Phase.RETRACT:
            break
    held = t_held is not None
    r |= {"held": held, "false_holds": false_holds, "t_cross_s": t_cross, "end_phase": str(task.phase)}
    if held:
        v, a, detect = r["v0_mps"], r["brake_mps2"], t_hold - t_cross
        r |= {"past_edge_m": rest_along - edge, "detect_s": detect,
              "band_to_hold_s": t_hold - t_true_out if t_true_out is not None else float("nan"),
              "budget_m": v * detect + v * v / (2 * a), "target_budget_m": v * TARGET_DETECT_S + v * v / (2 * a),
              "stop_m": v * v / (2 * a)}  # fmt: skip
    return r


def ground_run(cut: Cut, line: dict, delay_s: float, max_s: float = 60.0) -> dict:
    """The line through its hard point with the monitor off; the same band on the ground, fed every
    ``ground_every`` tick's reading, and the server's safety monitor (contacts, the wrist limit) every
    tick. The ground's stop lands ``delay_s`` (down + up) after the sample it detects on."""
    sim, task, b = cut.sim, cut.task, cut.scene.blanket
    band, every = ground_band(cut), ground_every(sim)
    safety = SafetyMonitor(cut.scene, sim, WrenchSettings())
    edge = line["edge_m"]
    t_cross = t_ground = t_safety = None
    r: dict = {"stopped_by": None}
    peak_n, n, rest_along = 0.0, 0, -np.inf
    t_end = sim.data.time + max_s
    while sim.data.time < t_end:
        was = task.phase
        cut.tick()
        n += 1
        t, along = sim.data.time, cut.along_m()
        if t_cross is None and along >= edge:
            t_cross = t
        peak_n = max(peak_n, in_plane_n(b, sim.resistance.force_world_n))
        if was == Phase.CUTTING and n % every == 0 and t_ground is None:
            anomaly = band.check(sim.data.site_xpos[cut.scene.tool_site], every * sim.dt_s)
            if anomaly is not None:
                t_ground = t
                r |= {"ground_along_m": along, "ground_reason": anomaly.reason, "ground_false": t_cross is None}
        message = safety.check()
        if message is None:
            message = safety.check_wrench(cut.sensor.force_n, cut.sensor.torque_nm)
        if message is not None and t_safety is None:
            task.fail(f"safety stop: {message}")
            t_safety = t
            over = " and ".join(w for w in ("force", "torque") if f"{w} " in message.split(": ", 1)[-1])
            r |= {"stopped_by": f"wrist limit ({over})" if "wrench" in message else "contact",
                  "safety_message": message, "safety_torque_nm": float(np.linalg.norm(cut.sensor.torque_nm)),
                  "safety_along_m": along, "safety_force_n": float(np.linalg.norm(cut.sensor.force_n))}  # fmt: skip
        if t_safety is not None:
            rest_along = max(rest_along, along)
            if t - t_safety >= HELD_WATCH_S:
                break
        elif t_ground is not None and t >= t_ground + delay_s:
            r |= {"stopped_by": "the ground's stop", "at_stop_along_m": along}
            break
        elif was == Phase.CUTTING and task.phase != Phase.CUTTING:
            r |= {"stopped_by": "the line's end", "at_end_along_m": along}
            break
    r |= {"t_cross_s": t_cross, "peak_in_plane_n": peak_n, "end_phase": str(task.phase)}
    if t_safety is not None:
        r |= {"safety_past_edge_m": rest_along - edge, "safety_after_cross_s": t_safety - t_cross}
    if t_ground is not None and t_cross is not None:
        r["ground_detect_s"] = t_ground - t_cross
        # Had the blade gone on at the cut's speed: where the ground's stop would land, past the edge.
        r["ground_stop_past_edge_m"] = cut.plan.speed_mps * (t_ground + delay_s - t_cross)
    return r


def clean_run(cut: Cut, twin: Cut, max_s: float = 60.0) -> dict:
    """The clean line with the monitor (``cut``) and without (``twin``), stepped in lockstep over the
    cutting phase, the order swapped every tick; each tick's CPU (``time.thread_time_ns``: ``sim.step``
    and the sensor's reading). Every hold is false (resumed, counted); the ground's band is fed too."""
    band, every = ground_band(cut), ground_every(cut.sim)
    on_ns, off_ns = [], []
    holds, ground_false, n = [], [], 0
    t_end = cut.sim.data.time + max_s
    paired = True
    while cut.sim.data.time < t_end:
        was = cut.task.phase
        pair = (cut, twin) if n % 2 == 0 else (twin, cut)
        for c in pair:
            if c is twin and not paired:
                continue
            t0 = time.thread_time_ns()
            c.tick()
            (on_ns if c is cut else off_ns).append(time.thread_time_ns() - t0)
        n += 1
        if paired and twin.task.phase != Phase.CUTTING:
            paired = False
        if was == Phase.CUTTING and n % every == 0:
            anomaly = band.check(cut.sim.data.site_xpos[cut.scene.tool_site], every * cut.sim.dt_s)
            if anomaly is not None:
                ground_false.append(float(anomaly.along_m))
        if cut.task.phase == Phase.HOLD_BRAKE and was == Phase.CUTTING:
            a = cut.task.anomaly
            holds.append({"along_m": float(a.along_m), "reason": a.reason, "force_n": float(a.force_n)})
            paired = False
        if cut.task.phase == Phase.HELD:
            cut.task.resume(cut.task.hold.hold)
        elif was == Phase.CUTTING and cut.task.phase not in (Phase.CUTTING, Phase.HOLD_BRAKE):
            break
    n_paired = min(len(on_ns), len(off_ns))
    on_us, off_us = np.array(on_ns[:n_paired]) / 1e3, np.array(off_ns[:n_paired]) / 1e3
    return {"holds": holds, "ground_false": ground_false, "end_phase": str(cut.task.phase),
            "completion": cut.task.quality.completion, "ticks": n_paired,
            "tick_on_us": float(np.median(on_us)), "tick_off_us": float(np.median(off_us)),
            "mean_on_us": float(np.mean(on_us)), "mean_off_us": float(np.mean(off_us))}  # fmt: skip


def line_record(line: dict) -> dict:
    """What the JSON keeps of a detection line (blanket coordinates, m)."""
    hp = line["hard_point"]
    keep = ("uv0", "uv1", "length_m", "offset_m", "edge_m", "chord_m")
    return {k: line[k] for k in keep} | {"hard_point_uvr": [hp.u_m, hp.v_m, hp.radius_m]}


def nan_if_none(x):
    """A figure that JSON wrote as null (NaN) back as NaN."""
    return float("nan") if x is None else x


def mm(x: float) -> float:
    return 1e3 * x


def count_within(values, bound: float) -> int:
    return sum(1 for v in values if v == v and v <= bound)


def detection_section(out: harness.Report, args) -> None:
    scene = SceneModel()
    b = scene.blanket
    rng = np.random.default_rng(args.seed)
    link = LinkSettings()
    delay_s = link.down_delay_s + link.up_delay_s
    n_lines = args.lines if args.lines is not None else 50
    runs, rejected = [], []
    t0 = time.monotonic()
    while len(runs) < n_lines:
        line = hard_point_line(b, rng, args.max_length)
        try:
            plan = plan_cut(line["start"], line["end"], DETECT_SPEED_MPS, scene)
        except CutInfeasible as exc:
            rejected.append(exc.check)
            continue
        k = len(runs)
        base = Cut(scene, plan, [line["hard_point"]], seed=k).to_cutting()
        hold = hold_run(base.fork(), line)
        ground = ground_run(base.fork(monitor=False), line, delay_s)
        clean = clean_run(base.fork(features=()), base.fork(features=(), monitor=False))
        runs.append({"line": line, "hold": hold, "ground": ground, "clean": clean})
        h = hold
        print(
            f"  {k:>2} {line['length_m']:.2f} m, r {mm(line['hard_point'].radius_m):.0f} mm: "
            + (f"held {mm(h['past_edge_m']):.2f} mm past the edge, {1e3 * h['detect_s']:.0f} ms, "
               f"{h['brake_mps2']:.2f} m/s²" if h["held"] else f"NOT held ({h['end_phase']})")
            + f"; clean: {len(clean['holds'])} holds; monitor off: {ground['stopped_by']}"
            f" [{time.monotonic() - t0:.0f} s]",
            flush=True,
        )  # fmt: skip
    speeds = [DETECT_SPEED_MPS] + [s for s in args.hold_speeds if s != DETECT_SPEED_MPS]
    subset = runs[: args.speed_lines]
    by_speed = {DETECT_SPEED_MPS: [r["hold"] for r in subset]}
    for speed in speeds[1:]:
        by_speed[speed] = []
        for k, r in enumerate(subset):
            line = r["line"]
            plan = plan_cut(line["start"], line["end"], speed, scene)
            cut = Cut(scene, plan, [line["hard_point"]], seed=k).to_cutting()
            by_speed[speed].append(hold_run(cut, line, max_s=line["length_m"] / speed + 10.0))
            h = by_speed[speed][-1]
            print(f"  {k:>2} at {speed:g} m/s: " + (f"held {mm(h['past_edge_m']):.2f} mm past the edge"
                  if h["held"] else "NOT held"), flush=True)  # fmt: skip
    out.data["detection"] = {
        "seed": args.seed,
        "delay_s": delay_s,
        "rejected": rejected,
        "lines": [{"line": line_record(r["line"]), **{k: r[k] for k in ("hold", "ground", "clean")}} for r in runs],
        "by_speed": {str(s): v for s, v in by_speed.items()},
    }
    detection_tables(out, out.data["detection"])


def detection_tables(out: harness.Report, det: dict) -> None:
    """(d)'s tables from its raw numbers (``Report.data["detection"]``, or the same read back from ``--json``)."""
    runs, rejected, delay_s = det["lines"], det["rejected"], det["delay_s"]
    by_speed = {float(s): hs for s, hs in det["by_speed"].items()}
    n = len(runs)
    holds = [r["hold"] for r in runs]
    held = [h for h in holds if h["held"]]
    early = sum(len(h["false_holds"]) for h in holds)
    clean_holds = sum(len(r["clean"]["holds"]) for r in runs)
    high = sum(1 for h in held if h["reason"] == "force_high")
    past = [mm(h["past_edge_m"]) for h in held]
    detect = [1e3 * h["detect_s"] for h in held]
    band_hold = [1e3 * nan_if_none(h["band_to_hold_s"]) for h in held]
    budget = [mm(h["budget_m"]) for h in held]
    within_budget = sum(1 for h in held if h["past_edge_m"] <= h["budget_m"])
    excess = [mm(h["past_edge_m"] - h["budget_m"]) for h in held]
    target_budget = [mm(h["target_budget_m"]) for h in held]
    brake = [h["brake_mps2"] for h in held]
    radii = [mm(r["line"]["hard_point_uvr"][2]) for r in runs]
    lengths = [r["line"]["length_m"] for r in runs]
    target_mm, target_ms = mm(TARGET_PAST_EDGE_M), 1e3 * TARGET_DETECT_S
    rows = [
        ["hard points held (`force_high`, after the edge)", f"{high} / {n}", "every one", "yes" if high == n else "NO"],
        ["false holds: clean lines / hard-point lines before the edge", f"{clean_holds} / {early}", "0",
         "yes" if clean_holds + early == 0 else "NO"],
        ["blade at rest past the hard point's edge (mm)", harness.spread(past, ".2f"), f"≤ {target_mm:g}",
         f"{count_within(past, target_mm)} / {len(held)}"],
        ["crossing the edge → hold (ms, sim time)", harness.spread(detect, ".0f"), f"≤ {target_ms:g}",
         f"{count_within(detect, target_ms)} / {len(held)}"],
        ["the force leaving the band → hold (ms)", harness.spread(band_hold, ".0f"), "", ""],
        ["deceleration of the hold (m/s²)", harness.spread(brake, ".2f"), f"≤ {HOLD_BRAKE_MAX_MPS2:g}", ""],
        ["budget v·t + v²/2a, t measured (mm)", harness.spread(budget, ".2f"), "rest ≤ budget",
         f"{within_budget} / {len(held)}"],
        ["rest − budget (mm)", harness.spread(excess, ".2f"), "", ""],
        ["budget with t = 20 ms (mm)", harness.spread(target_budget, ".2f"), f"≤ {target_mm:g}",
         f"{count_within(target_budget, target_mm)} / {len(held)}"],
    ]  # fmt: skip
    out.table(
        ["figure", "median (min..max)", "target", "met"],
        rows,
        title=f"(d) detection at {DETECT_SPEED_MPS:g} m/s: {n} lines through a hard point and the same {n} lines "
        f"clean ({len(rejected)} rejected by the planner: {sorted(set(rejected)) or 'none'}); lengths "
        f"{min(lengths):.2f}..{max(lengths):.2f} m, radii {min(radii):.0f}..{max(radii):.0f} mm",
    )  # fmt: skip

    speed_rows = []
    for speed, hs in by_speed.items():
        ok = [h for h in hs if h["held"]]
        p = [mm(h["past_edge_m"]) for h in ok]
        d = [1e3 * h["detect_s"] for h in ok]
        speed_rows.append([
            f"{speed:g}", f"{len(ok)} / {len(hs)}", harness.spread(p, ".2f"),
            f"{count_within(p, mm(TARGET_PAST_EDGE_M))} / {len(ok)}", harness.spread(d, ".0f"),
            f"{count_within(d, 1e3 * TARGET_DETECT_S)} / {len(ok)}",
            harness.spread([mm(h["v0_mps"] * h["detect_s"]) for h in ok], ".2f"),
            harness.spread([h["brake_mps2"] for h in ok], ".2f"),
            harness.spread([mm(h["stop_m"]) for h in ok], ".2f"),
            f"{sum(len(h['false_holds']) for h in hs)}",
        ])  # fmt: skip
    out.table(
        ["speed (m/s)", "held", "past the edge at rest (mm)", "≤ 5 mm", "crossing → hold (ms)", "≤ 20 ms",
         "v·t (mm)", "deceleration (m/s²)", "braking v²/2a (mm)", "false holds"],
        speed_rows,
        title=f"(d) per speed: the first {len(next(iter(by_speed.values())))} hard-point lines, planned again at each "
        "speed; median (min..max)",
    )  # fmt: skip

    grounds = [r["ground"] for r in runs]
    detected = [g for g in grounds if "ground_detect_s" in g]
    stops: dict[str, int] = {}
    for g in grounds:
        stops[str(g["stopped_by"])] = stops.get(str(g["stopped_by"]), 0) + 1
    by_limit = [g for g in grounds if str(g["stopped_by"]).startswith("wrist limit")]
    ground_false = sum(len(r["clean"]["ground_false"]) for r in runs) + sum(1 for g in grounds if g.get("ground_false"))
    to_end = [g for g in grounds if g["stopped_by"] == "the line's end"]
    end_past = [
        mm(g["at_end_along_m"] - r["line"]["edge_m"]) for g, r in zip(grounds, runs, strict=True) if g in to_end
    ]
    landed = [g for g in grounds if g["stopped_by"] == "the ground's stop"]
    landed_past = [mm(g["at_stop_along_m"] - r["line"]["edge_m"]) for g, r in zip(grounds, runs, strict=True)
                   if g in landed]  # fmt: skip
    ground_rows = [
        ["the ground's band (same detector, every 5th reading: 100 Hz) sees the crossing after (ms)",
         harness.spread([1e3 * g["ground_detect_s"] for g in detected], ".0f"),
         f"{len(detected)} / {len(grounds)} detected"],
        ["its false detections (clean lines, hard-point lines before the edge)", f"{ground_false}", ""],
        [f"it knows {delay_s / 2:g} s later; its stop lands {delay_s:g} s after the sample: past the edge by then, at "
         f"{DETECT_SPEED_MPS:g} m/s (computed from the speed, mm)",
         harness.spread([mm(g["ground_stop_past_edge_m"]) for g in detected], ".0f"), ""],
        ["with the monitor off, what stops the blade", ", ".join(f"{k}: {v}" for k, v in sorted(stops.items())), ""],
        ["… the wrist limit (40 N, 8 N·m): the blade at rest past the edge (mm)",
         harness.spread([mm(g["safety_past_edge_m"]) for g in by_limit], ".2f"), f"{len(by_limit)} lines"],
        ["… the wrist limit: after the crossing (ms)",
         harness.spread([1e3 * g["safety_after_cross_s"] for g in by_limit], ".0f"), ""],
        ["… the measured force and torque at the stop (N, N·m)",
         harness.spread([g["safety_force_n"] for g in by_limit], ".1f") + ", "
         + harness.spread([g["safety_torque_nm"] for g in by_limit], ".2f"), ""],
        ["… the line's end, first: the blade through the hard point and on to the end, past the edge (mm)",
         harness.spread(end_past, ".0f"), f"{len(to_end)} lines"],
        ["… the ground's stop, while the blade still cuts: past the edge when it lands (mm)",
         harness.spread(landed_past, ".0f"), f"{len(landed)} lines"],
        ["the blanket's force in the plane, peak (N)", harness.spread([g["peak_in_plane_n"] for g in grounds], ".1f"),
         ""],
    ]  # fmt: skip
    out.table(
        ["ground comparison", "median (min..max)", "note"],
        ground_rows,
        title=f"(d) the same lines from the ground: link {delay_s / 2:g} s + {delay_s / 2:g} s, the monitor off",
    )

    cleans = [r["clean"] for r in runs]
    on = [c["tick_on_us"] for c in cleans]
    off = [c["tick_off_us"] for c in cleans]
    diff = [a - b for a, b in zip(on, off, strict=True)]
    mean_on, mean_off = [c["mean_on_us"] for c in cleans], [c["mean_off_us"] for c in cleans]
    out.table(
        ["variant", "tick CPU, median per line (µs): median (min..max) over lines", "mean per line (µs)", "/ off"],
        [
            ["monitor off (`CutTask(plan, sim)`)", harness.spread(off, ".1f"), harness.spread(mean_off, ".1f"), "1.00"],
            ["monitor on", harness.spread(on, ".1f"), harness.spread(mean_on, ".1f"),
             harness.ratio(harness.med(on), harness.med(off), ".3f")],
            ["on − off, per line", harness.spread(diff, ".1f"), "", ""],
        ],
        title=f"(d) cost: the physics tick (`sim.step` + the sensor's reading) over the cutting phase of the {n} "
        f"clean lines, monitor on and off in lockstep (order swapped every tick), {sum(c['ticks'] for c in cleans)} "
        "tick pairs",
    )  # fmt: skip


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
    parser.add_argument(
        "--only", choices=["static", "cost", "cutting", "detection"], action="append", help="run these sections"
    )
    parser.add_argument(
        "--lines", type=int, help=f"(c): the first N of its {len(CUT_LINES)} lines (default all); (d): N lines through "
        "a hard point, and the same N clean (default 50)"
    )  # fmt: skip
    parser.add_argument("--speeds", type=float, nargs="+", default=list(SPEEDS_MPS), help="cut speeds of (c), m/s")
    parser.add_argument("--no-feedforward", action="store_true", help="(c) without the wrist sensor's feed-forward")
    parser.add_argument("--plot", type=Path, metavar="PNG", help="(c): the force against speed as a PNG (matplotlib)")
    parser.add_argument("--seed", type=int, default=DETECT_SEED, help="(d): the lines' and hard points' seed")
    parser.add_argument(
        "--hold-speeds", type=float, nargs="+", default=list(HOLD_SPEEDS_MPS), help="(d): the per-speed subset's speeds"
    )
    parser.add_argument("--speed-lines", type=int, default=10, help="(d): the per-speed subset, the first N lines")
    parser.add_argument("--max-length", type=float, default=0.8, help="(d): the lines' longest length (m)")
    parser.add_argument(
        "--tables-from", type=Path, metavar="JSON", help="(d): print its tables from a run's --json file, run nothing"
    )
    quick = {"samples": 50, "settle": 0.2, "repeats": 1, "window": 1.0, "lines": 1, "speeds": [0.1],
             "hold_speeds": [0.1], "speed_lines": 1, "max_length": 0.3}  # fmt: skip
    args = harness.parse_args(parser, quick=quick, timeout_s=3600.0)
    sections = set(args.only or ["static", "cost", "cutting", "detection"])
    if args.tables_from is not None:
        out = harness.Report("bench_force", None, tables_from=str(args.tables_from))
        detection_tables(out, json.loads(args.tables_from.read_text())["data"]["detection"])
        out.finish()
        return
    out = harness.Report("bench_force", args.json)
    harness.ensure_mujoco_gl()
    with harness.bounded(args.timeout):
        if "static" in sections:
            static_section(out, args)
        if "cost" in sections:
            cost_section(out, args)
        if "cutting" in sections:
            chosen = dict(list(CUT_LINES.items())[: args.lines or len(CUT_LINES)])
            cutting_section(out, chosen, tuple(args.speeds), not args.no_feedforward, args.plot)
        if "detection" in sections:
            detection_section(out, args)
    out.finish()


if __name__ == "__main__":
    main()
