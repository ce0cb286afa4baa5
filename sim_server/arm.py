"""The arm simulation: MuJoCo physics plus the joint controllers, stepped one 2 ms tick at a time.

``ArmSimulation`` knows nothing about Zenoh or wall-clock time: the server paces it, tests and
benchmarks step it as fast as they like. Its setpoint comes either from the setpoint shaper
(joint targets) or from an active ``motion`` object that has a ``step(dt) -> (q, qdot)`` method
(the resolved-rate line motion, the cut executor).

A deliberate model error (``joint_offset_rad``, ``era-sim --joint-offset``): each joint's link
stands that far from what its encoder reads. ``q`` is the encoder's reading (what the controller
tracks and the telemetry reports), ``data.qpos`` the links' true angles (what MuJoCo simulates,
the cameras show and the blade tip, ``world_T_tool``, really is). The ground model knows no such
offset, so its prediction misses the real arm by what the offset turns it.

The blanket resists the blade (``blanket_material``, ``sim_server.cutting_force``): every tick, before
``mj_step``, the cutting force of the tip's state is put on the cutter (``xfrc_applied``), where the
wrist sensor reads it, and its reaction on the blanket, which moves the client satellite on its docking
latch (``client_moves``; ``era_common.client``); ``blanket_material=None`` turns it off (the blade then
passes freely, as before issue 23). The controller feeds the wrist sensor's reading forward
(``wrench_feedforward``, ``sim_server.wrench_feedforward``): without it the seed's soft gains let that
force push the tip millimetres off the cut line.

The tools (``sim_server.tool_interface``, ``tools``): free bodies welded to the flange or to their slot
of the tool box; a reset puts every one in its slot but the cutter, in hand. ``world_T_tool`` is the
tip of the tool in hand (the flange with none). ``tool_misalign`` (``era-sim --tool-misalign``) moves
the slots on the sim's own copy of the model, a model error the ground does not know. The blanket's
flaps (``sim_server.flaps``, ``flaps``) are placed in ``model`` as the cuts free them; a reset clears them.

The second arm (``holder``, ``sim_server.holder``; None in a scene without it): its joints are stepped with the
first arm's every tick (its torques set before ``mj_step``), a reset puts it home with its grapple released.
The first arm's dynamics are unchanged by it (its dofs are another tree: bit for bit the same trajectory).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Protocol

import mujoco
import numpy as np

from era_common.arms import HOLDER_ARM
from era_common.kinematics import DEFAULT_ACCEL_LIMIT_RADPS2, DEFAULT_VELOCITY_LIMIT_RADPS
from era_common.model import SceneModel
from sim_server.blanket_features import BlanketFeature
from sim_server.control import JointPid, PidGains, SetpointShaper
from sim_server.cutting_force import DEFAULT_MATERIAL, BlanketMaterial, BlanketResistance
from sim_server.flaps import BlanketFlaps
from sim_server.holder import HolderArm
from sim_server.tool_interface import ToolInterface, ToolMisalign
from sim_server.wrench_feedforward import WrenchFeedforward


class Motion(Protocol):
    """Anything that drives the setpoint: one ``step`` per physics tick."""

    def step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]: ...


class ArmSimulation:
    """One MuJoCo model and data with PID joint control at the model's timestep."""

    def __init__(
        self,
        scene: SceneModel | None = None,
        gains: PidGains | None = None,
        velocity_limit_radps: np.ndarray = DEFAULT_VELOCITY_LIMIT_RADPS,
        accel_limit_radps2: np.ndarray = DEFAULT_ACCEL_LIMIT_RADPS2,
        model_feedforward: bool = True,
        joint_offset_rad=None,
        blanket_material: BlanketMaterial | None = DEFAULT_MATERIAL,
        blanket_features: Sequence[BlanketFeature] = (),
        wrench_feedforward: bool = True,
        tool_misalign: ToolMisalign | None = None,
        client_moves: bool = True,
    ):
        self.scene = scene if scene is not None else SceneModel()
        #: Link angle minus encoder reading, per joint (rad): zero unless a model error is asked for.
        self.joint_offset_rad = np.zeros(6) if joint_offset_rad is None else np.asarray(joint_offset_rad, float).copy()
        if self.joint_offset_rad.shape != (6,) or not np.isfinite(self.joint_offset_rad).all():
            raise ValueError(f"joint_offset_rad must be 6 finite angles (rad), got {joint_offset_rad!r}")
        # The sim's own copy: the flaps it places and the slots ``tool_misalign`` moves stay out of the scene's
        # model, which stays nominal for whoever shares it (a console in the same process, its renderers).
        self.model = copy.deepcopy(self.scene.model)
        if tool_misalign is not None:  # the slots moved on purpose, unknown to the ground
            tool_misalign.apply(self.model, self.scene)
        self.data = mujoco.MjData(self.model)
        #: The tool interface: which tool is held, which stowed, their welds.
        self.tools = ToolInterface(self.scene, self.model, self.data)
        #: The blanket's flaps (``sim_server.flaps``): formed from the cuts, placed in ``model``.
        self.flaps = BlanketFlaps(self.scene, self.model, self.data)
        self.dt_s = float(self.model.opt.timestep)
        self.pid = JointPid(self.scene.torque_limit_nm, gains or PidGains())
        self.shaper = SetpointShaper(np.asarray(velocity_limit_radps, float), np.asarray(accel_limit_radps2, float))
        self.model_feedforward = model_feedforward
        #: The wrist sensor's external wrench fed forward to the joints (None: off, or no sensor in the model).
        has_sensor = self.scene.wrist_force_index is not None
        self.wrench_feedforward = WrenchFeedforward(self.scene) if wrench_feedforward and has_sensor else None
        self._qacc = np.zeros(self.model.nv)
        self._tau_inertial = np.zeros(self.model.nv)
        #: The blanket's force on the blade (None: the blade passes through freely).
        self.resistance = (
            None
            if blanket_material is None
            else BlanketResistance(self.scene, blanket_material, blanket_features, react=client_moves)
        )
        #: The client satellite (``era_common.client``): moved by the blade's reaction on its docking latch
        #: (``client_moves``; False: the reaction is not applied and, nothing else pushing it in a cut, the
        #: client stays at rest, as before it had a mass).
        self.client = self.scene.client
        self.client_moves = client_moves
        #: The second arm (``sim_server.holder``; None in a scene without it): stepped with the first, every tick.
        holder = self.scene.arms.get(HOLDER_ARM)
        self.holder = None if holder is None else HolderArm(holder, self.model, self.data, gains)
        self.motion: Motion | None = None
        self.q_target = np.zeros(6)
        self.qdot_target = np.zeros(6)
        self.reset()

    # -- state -------------------------------------------------------------------------------
    def reset(self, q=None) -> None:
        """Arm at ``q`` (encoder reading; default: the ``home`` keyframe) at rest, setpoint there, no motion; the
        second arm at its home, the grapple released."""
        mujoco.mj_resetData(self.model, self.data)
        q = self.scene.home_qpos if q is None else np.asarray(q, dtype=float)
        self.scene.set_joint_positions(self.data, q + self.joint_offset_rad)
        if self.holder is not None:
            self.holder.reset()
        self.tools.reset()
        self.flaps.reset()
        mujoco.mj_forward(self.model, self.data)
        if self.resistance is not None:
            self.resistance.reset()  # mj_resetData zeroed xfrc_applied
        self.pid.reset()
        self.shaper.reset(q)
        self.motion = None
        self.q_target, self.qdot_target = self.shaper.position.copy(), np.zeros(6)

    @property
    def q(self) -> np.ndarray:
        """The joint angles as the encoders read them (rad): the links' minus ``joint_offset_rad``."""
        return self.data.qpos[self.scene.qpos_index] - self.joint_offset_rad

    @property
    def qdot(self) -> np.ndarray:
        return self.scene.joint_velocities(self.data)

    @property
    def effort(self) -> np.ndarray:
        return self.data.ctrl[self.scene.actuator_index].copy()

    @property
    def goal(self) -> np.ndarray:
        """Where the arm is going: the shaper's goal, or the active motion's setpoint."""
        return self.q_target.copy() if self.motion is not None else self.shaper.goal.copy()

    @property
    def holding(self) -> bool:
        """True when the setpoint stands still (no motion, the shaper at its goal)."""
        return self.motion is None and self.shaper.settled

    def world_T_tool(self) -> np.ndarray:
        """Pose of the tip of the tool in hand in the world frame (4x4): the cutter's ``tool_tip`` site by
        default, the flange's ``wrist_ft`` with none in hand."""
        site = self.tools.tip_site
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[site].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[site]
        return T

    def tip_in_blanket(self) -> np.ndarray:
        """The blade tip (``tool_tip`` site, as MuJoCo computed it last) in the blanket's rest coordinates
        (``era_common.client``): where on the blanket it is, whatever the client's motion."""
        return self.client.to_rest(self.data, self.data.site_xpos[self.scene.tool_site])

    def blanket_now(self):
        """The blanket where the client holds it now (world frame; ``era_common.model.Blanket``)."""
        return self.client.blanket_at(self.data)

    # -- commands ----------------------------------------------------------------------------
    def set_goal(self, q_goal) -> None:
        """New joint goal reached through the setpoint shaper; cancels any motion."""
        if self.motion is not None:
            self.shaper.reset(self.q_target)
            self.shaper.velocity = self.qdot_target.copy()
            self.motion = None
        self.shaper.goal = np.asarray(q_goal, dtype=float).copy()

    def hold(self) -> None:
        """Stop dead: the setpoint freezes where it is now (safety stops)."""
        self.motion = None
        self.shaper.hold(self.q_target)

    def brake(self) -> None:
        """Stop smoothly: brake the setpoint at the acceleration limits and hold where it stops."""
        self.motion = None
        self.shaper.decelerate(self.q_target, self.qdot_target)

    def start_motion(self, motion: Motion) -> None:
        self.motion = motion

    # -- stepping ----------------------------------------------------------------------------
    def step(self) -> None:
        """One physics tick: update the setpoint, compute the PID torques, ``mj_step``."""
        if self.motion is not None:
            q_target, qdot_target = self.motion.step(self.dt_s)
        else:
            q_target, qdot_target = self.shaper.step(self.dt_s)
        self.step_with_targets(q_target, qdot_target)

    def step_with_targets(self, q_target, qdot_target) -> None:
        """One tick tracking the given setpoint (rad, rad/s) directly, bypassing shaper and motion."""
        q_target, qdot_target = np.asarray(q_target, float), np.asarray(qdot_target, float)
        feedforward = None
        if self.model_feedforward:
            # Computed-torque feed-forward: M(q) qddot_target + bias (gravity, Coriolis).
            qddot_target = (qdot_target - self.qdot_target) / self.dt_s
            dof = self.scene.dof_index
            self._qacc[dof] = qddot_target
            mujoco.mj_mulM(self.model, self.data, self._tau_inertial, self._qacc)
            feedforward = self._tau_inertial[dof] + self.data.qfrc_bias[dof]
        if self.wrench_feedforward is not None:
            external = self.wrench_feedforward.torques(self.model, self.data)
            feedforward = external if feedforward is None else feedforward + external
        self.q_target, self.qdot_target = q_target, qdot_target
        tau = self.pid.compute(self.q, self.qdot, q_target, qdot_target, self.dt_s, feedforward)
        self.data.ctrl[self.scene.actuator_index] = tau
        if self.resistance is not None:
            self.resistance.apply(self.model, self.data)
        if self.holder is not None:
            self.holder.apply(self.dt_s)
        mujoco.mj_step(self.model, self.data)
