"""Benchmark the second arm (the holder, ``era_common.arms``): its tip stiffness on its PID and on its brakes,
what holding does to the client's motion under a push, and what the second arm costs per physics step.

No Zenoh, no clock: ``ArmSimulation`` stepped as fast as it goes.

* **Tip stiffness** (N/m): the holder at its grasp pose (the probe tip on the fixture), a static force at the
  probe's tip (``xfrc_applied`` on the probe body, 2 s to settle), along world x, y and z in turn; the tip's
  displacement along the force. On the seed's PID (the holder's joints under control, gravity fed forward)
  and on its brakes (``HolderArm.capture``'s joint locks, the weld off: the arm alone).
* **Holding**: a push of ``--push`` N on the blanket's body along -x and +y for 2 s; the client's largest
  rotation (mrad) and displacement (mm) on its latch: free (the holder at home), held on the PID alone (the
  weld on, the brakes off) and held on the brakes (the capture as the sim does it).
* **Step time** (µs of this process's CPU time, not wall time: the machine may be shared): the median over
  ``--reps`` runs of ``--steps`` ``ArmSimulation.step`` with the first arm moving, and of ``mj_step`` alone, on
  the scene without the holder (``scene.xml`` compiled as it is) and with it, interleaved.

    python benchmarks/bench_holder.py
    python benchmarks/bench_holder.py --push 50 --steps 5000 --reps 9
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from era_common.arms import grasp_joints
from era_common.assets import SCENE_XML
from era_common.model import SceneModel
from sim_server.arm import ArmSimulation


def at_grasp(scene: SceneModel) -> ArmSimulation:
    sim = ArmSimulation(scene)
    sim.holder.set_goal(grasp_joints())
    for _ in range(int(14.0 / sim.dt_s)):
        sim.step()
    return sim


def tip_stiffness(scene: SceneModel, brakes: bool, force_n: float = 20.0) -> list[float]:
    """N/m along world x, y, z at the probe tip: ``2 F / (x(+F) - x(-F))`` after 2 s under each (what gravity
    and the settling do is the same in both and cancels)."""
    found = []
    for axis in range(3):
        ends = []
        for sign in (1.0, -1.0):
            sim = at_grasp(scene)
            h = sim.holder
            if brakes:
                h.capture()
                sim.data.eq_active[h.ids.grapple.weld_eq] = False  # the arm on its brakes, not holding the client
            wrench = np.zeros(6)
            wrench[axis] = sign * force_n
            # xfrc_applied acts at the body's centre of mass, 75 mm from the probe's tip: near enough.
            for _ in range(int(2.0 / sim.dt_s)):
                sim.data.xfrc_applied[h.ids.grapple.probe_body] = wrench
                sim.step()
            ends.append(float(h.world_T_tip()[axis, 3]))
        found.append(2 * force_n / (ends[0] - ends[1]))
    return found


def client_motion(sim: ArmSimulation, push_n: float) -> tuple[float, float]:
    """(largest rotation mrad, largest displacement mm) of the client on its latch under the push."""
    blanket = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "blanket")
    rest = sim.client.dock_displacement(sim.data)
    turn = shift = 0.0
    for _ in range(int(2.0 / sim.dt_s)):
        sim.data.xfrc_applied[blanket] = [-push_n, push_n, 0.0, 0.0, 0.0, 0.0]
        sim.step()
        moved = np.abs(sim.client.dock_displacement(sim.data) - rest)
        shift, turn = max(shift, float(np.max(moved[:3]))), max(turn, float(np.max(moved[3:])))
    return turn * 1e3, shift * 1e3


def step_time_us(scene: SceneModel, steps: int, reps: int) -> tuple[float, float]:
    sim = ArmSimulation(scene)
    sim.set_goal([0.3, 0.2, -0.2, 0.3, 0.0, 0.0])
    stepped, bare = [], []
    data = mujoco.MjData(sim.model)
    for _ in range(reps):
        t0 = time.process_time()
        for _ in range(steps):
            sim.step()
        stepped.append((time.process_time() - t0) / steps * 1e6)
        data.qpos[:], data.qvel[:], data.ctrl[:] = sim.data.qpos, sim.data.qvel, sim.data.ctrl
        data.eq_active[:] = sim.data.eq_active
        t0 = time.process_time()
        for _ in range(steps // 10):  # a short run: the arms fall on constant torques, slowly
            mujoco.mj_step(sim.model, data)
        bare.append((time.process_time() - t0) / (steps // 10) * 1e6)
    return statistics.median(stepped), statistics.median(bare)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--push", type=float, default=200.0, help="the push on the blanket (N), along -x and +y")
    parser.add_argument("--steps", type=int, default=3000, help="steps per timing run")
    parser.add_argument("--reps", type=int, default=7, help="timing runs (the median is reported)")
    args = parser.parse_args()
    scene = SceneModel()
    pid = tip_stiffness(scene, brakes=False)
    braked = tip_stiffness(scene, brakes=True, force_n=2000.0)
    print("tip stiffness (N/m) along x, y, z:")
    print(f"  PID:    {', '.join(f'{k:.3g}' for k in pid)}")
    print(f"  brakes: {', '.join(f'{k:.3g}' for k in braked)}")
    print(f"  the latch: {scene.client.stiffness[0]:.3g} N/m per axis")
    free = client_motion(ArmSimulation(scene), args.push)
    on_pid = at_grasp(scene)
    on_pid.holder.capture()
    on_pid.data.eq_active[on_pid.holder.ids.brake_eqs] = False  # the weld alone: the PID holds
    on_pid.holder.holding = False  # its PID runs (HolderArm.apply)
    held_pid = client_motion(on_pid, args.push)
    on_brakes = at_grasp(scene)
    on_brakes.holder.capture()
    held = client_motion(on_brakes, args.push)
    print(f"client under a {args.push:g} N push: largest rotation (mrad), displacement (mm)")
    for label, (turn, shift) in (("free", free), ("held, PID", held_pid), ("held, brakes", held)):
        print(f"  {label:13s} {turn:8.4f} {shift:8.4f}   ({turn / free[0]:.3g} x free)")
    one = SceneModel(mujoco.MjModel.from_xml_path(str(SCENE_XML)))
    runs = {"one arm": [], "two arms": []}
    for _ in range(args.reps):  # interleaved: a load that comes and goes falls on both
        for label, s in (("one arm", one), ("two arms", scene)):
            runs[label].append(step_time_us(s, args.steps, 1))
    for label, found in runs.items():
        stepped, bare = (statistics.median(r[i] for r in found) for i in (0, 1))
        print(f"{label:9s} ArmSimulation.step {stepped:6.1f} µs (median CPU), mj_step {bare:6.1f} µs")


if __name__ == "__main__":
    main()
