"""Cartesian moves of the ghost's blade tip: the frames a jog is given in, the step, the virtual fixture.

Pure geometry (no GUI): ``console.panels.tool`` turns it into buttons, keys and a handle.

Every jog moves the **ghost** (what the predicted view shows), never the picture of one delay ago,
and every rotation turns about the blade tip. The frames, each right-handed, at the ghost's pose:

* ``tool camera``: the tool camera's picture, as MuJoCo's camera frame: +x right, +y up, +z out of
  the picture towards the viewer (so "in" is -z). "Left" is left in the predicted picture.
* ``tool``: the blade-tip frame n of the D-H chain (site ``tool_tip``): the blade's edge points
  along -x, its disc lies in the x-z plane (the axle along y) and it cuts along z.
* ``blanket``: u, v (the blanket's sides) and n, its normal, out of the client towards the arm.
* ``world``: frame 0, the arm base's.

The **virtual fixture** holds the tip on a plane parallel to the blanket at a depth below its outer
surface (m, positive into the material) with the blade square to it (along -n), its roll about the
normal left free: jogs and drags keep only what the plane allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from era_common.cut.planning import blade_rotation
from era_common.kinematics import CUTTER_LENGTH_M, forward_kinematics, solve_ik_near
from era_common.model import Blanket, SceneModel
from era_common.rotations import axis_angle_matrix, rotation_angle, slerp_matrix

#: The jog frames, in the order the console offers them (the first is the default).
JOG_FRAMES: tuple[str, ...] = ("tool camera", "tool", "blanket", "world")

#: Jog steps: (translation m, rotation rad), small to large; the console names them "0.1 mm · 0.1°".
JOG_STEPS: tuple[tuple[float, float], ...] = (
    (0.0001, math.radians(0.1)),
    (0.001, math.radians(1.0)),
    (0.010, math.radians(5.0)),
)

#: A drag or a fixture's snap further than this from the ghost is solved in steps of at most this
#: much (m, rad), each seeded from the last: inverse kinematics from a near seed stays on its branch.
MAX_IK_STEP_M = 0.02
MAX_IK_STEP_RAD = math.radians(2.0)


@dataclass(frozen=True)
class Jog:
    """One jog: along (``turn`` False) or about (True) an axis (0, 1, 2 = x, y, z) of a frame, ``sign`` ±1."""

    axis: int
    sign: int
    turn: bool

    @property
    def name(self) -> str:
        """Its wire-safe name: ``+x``, ``-z``, ``+rx`` (turn about x), ..."""
        return f"{'+' if self.sign > 0 else '-'}{'r' if self.turn else ''}{'xyz'[self.axis]}"


#: Every jog by name (``+x`` .. ``-rz``).
JOGS: dict[str, Jog] = {
    j.name: j for j in (Jog(axis, sign, turn) for turn in (False, True) for axis in range(3) for sign in (-1, 1))
}

#: How each frame's axes read to an operator (x, y, z): the buttons' words.
AXIS_WORDS: dict[str, tuple[tuple[str, str], ...]] = {
    "tool camera": (("left", "right"), ("down", "up"), ("in", "out")),
    "tool": (("-x (blade)", "+x"), ("-y", "+y"), ("-z", "+z")),
    "blanket": (("-u", "+u"), ("-v", "+v"), ("-n (into)", "+n (out)")),
    "world": (("-x", "+x"), ("-y", "+y"), ("-z", "+z")),
}


def jog_label(frame: str, jog: Jog) -> str:
    """The button text of ``jog`` in ``frame``: "left", "+u", "turn +z"."""
    if jog.turn:
        return f"turn {'+' if jog.sign > 0 else '-'}{'xyz'[jog.axis] if frame != 'blanket' else 'uvn'[jog.axis]}"
    return AXIS_WORDS[frame][jog.axis][jog.sign > 0]


class JogFrames:
    """The jog frames' axes at a ghost pose.

    Args:
        scene_model: the scene (for the tool camera's mount and the blanket).
        camera: the wire name of the camera whose picture the ``tool camera`` frame follows.
    """

    def __init__(self, scene_model: SceneModel, camera: str = "tool"):
        self.blanket: Blanket = scene_model.blanket
        self.tool_R_camera = _tool_R_camera(scene_model, camera)

    def world_R_frame(self, frame: str, world_T_tool: np.ndarray) -> np.ndarray:
        """The axes of ``frame`` (columns, world frame) with the ghost's tip at ``world_T_tool``."""
        if frame == "tool camera":
            return world_T_tool[:3, :3] @ self.tool_R_camera
        if frame == "tool":
            return world_T_tool[:3, :3].copy()
        if frame == "blanket":
            b = self.blanket
            return np.column_stack([b.u, b.v, b.normal])
        if frame == "world":
            return np.eye(3)
        raise ValueError(f"unknown jog frame {frame!r}; valid: {', '.join(JOG_FRAMES)}")


def _tool_R_camera(scene_model: SceneModel, camera: str) -> np.ndarray:
    """The camera's orientation in the blade-tip frame (fixed: both sit on link 6)."""
    model = scene_model.model
    data = mujoco.MjData(model)
    scene_model.set_joint_positions(data, scene_model.home_qpos)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    world_R_camera = data.cam_xmat[scene_model.camera_ids[camera]].reshape(3, 3)
    world_R_tool = forward_kinematics(scene_model.home_qpos)[:3, :3]
    return world_R_tool.T @ world_R_camera


def jogged(world_T_tool: np.ndarray, world_R_frame: np.ndarray, jog: Jog, step: tuple[float, float]) -> np.ndarray:
    """The tip pose after ``jog`` by ``step`` (m, rad) along/about an axis of ``world_R_frame``.

    A turn keeps the tip where it is and turns the tool about the frame's axis through the tip.
    """
    out = np.array(world_T_tool, dtype=float)
    axis_world = world_R_frame[:, jog.axis]
    if jog.turn:
        out[:3, :3] = axis_angle_matrix(axis_world, jog.sign * step[1]) @ out[:3, :3]
    else:
        out[:3, 3] += jog.sign * step[0] * axis_world
    return out


def fixture_depth_n_m(blanket: Blanket, depth_m: float) -> float:
    """The tip's n-coordinate (from the mid-plane) at ``depth_m`` below the outer surface."""
    return blanket.thickness / 2 - depth_m


def on_fixture(world_T_tool: np.ndarray, blanket: Blanket, depth_m: float) -> np.ndarray:
    """The pose nearest ``world_T_tool`` on the fixture: the tip on the plane at ``depth_m`` below the
    blanket's outer surface and within its outline, the blade (-x of the tool) along -n, the roll
    about n kept."""
    u, v, _n = blanket.to_plane(world_T_tool[:3, 3])
    half_u, half_v = blanket.size[0] / 2, blanket.size[1] / 2
    u, v = min(max(u, -half_u), half_u), min(max(v, -half_v), half_v)
    out = np.eye(4)
    out[:3, 3] = blanket.from_plane(np.array([u, v, fixture_depth_n_m(blanket, depth_m)]))
    out[:3, :3] = blade_rotation(blanket, blade_roll_rad(world_T_tool[:3, :3], blanket))
    return out


def blade_roll_rad(world_R_tool: np.ndarray, blanket: Blanket) -> float:
    """The roll about the normal of a tool orientation, as ``blade_rotation`` counts it (y from u
    towards v), read from whichever of the tool's y and z lies more in the blanket's plane."""
    y, z = world_R_tool[:, 1], world_R_tool[:, 2]
    y_in_plane = math.hypot(y @ blanket.u, y @ blanket.v)
    z_in_plane = math.hypot(z @ blanket.u, z @ blanket.v)
    if y_in_plane >= z_in_plane:
        return math.atan2(y @ blanket.v, y @ blanket.u)
    # blade_rotation's z is n x y = cos(roll) v - sin(roll) u.
    return math.atan2(-(z @ blanket.u), z @ blanket.v)


def square_error_rad(world_R_tool: np.ndarray, blanket: Blanket) -> float:
    """How far the blade is from square to the blanket: the angle between -x of the tool and -n."""
    return math.acos(max(-1.0, min(1.0, float(world_R_tool[:, 0] @ blanket.normal))))


@dataclass(frozen=True)
class Reach:
    """Where inverse kinematics took the ghost on its way to an asked pose.

    ``q_rad``: the last pose reached on the way (the ghost's, unchanged if not even the first step
    was); ``reached``: the whole way; ``short_m``/``short_rad``: how far the asked pose is from the
    tip at ``q_rad``; ``at_limit``: the joints (0-based) on a limit where it stopped.
    """

    q_rad: np.ndarray
    reached: bool
    short_m: float
    short_rad: float
    at_limit: tuple[int, ...]


def reach(
    world_T_from: np.ndarray,
    world_T_to: np.ndarray,
    q_from,
    partial: bool = True,
    tool_length_m: float = CUTTER_LENGTH_M,
) -> Reach:
    """Solve for ``world_T_to`` from the ghost at ``q_from`` (tip at ``world_T_from``), in steps of at
    most ``MAX_IK_STEP_M`` / ``MAX_IK_STEP_RAD`` along the straight line and the geodesic between
    them, each seeded from the last: the solution is continuous with the ghost, and a pose past the
    reach stops it at the last reachable step (``partial``; else it stays at ``q_from``). The poses are
    the tip's of the tool in hand, ``tool_length_m`` beyond the flange (default the cutter's)."""
    distance_m = float(np.linalg.norm(world_T_to[:3, 3] - world_T_from[:3, 3]))
    angle_rad = rotation_angle(world_T_to[:3, :3], world_T_from[:3, :3])
    steps = max(1, math.ceil(distance_m / MAX_IK_STEP_M), math.ceil(angle_rad / MAX_IK_STEP_RAD))
    q = np.asarray(q_from, dtype=float).copy()
    for k in range(1, steps + 1):
        s = k / steps
        target = np.eye(4)
        target[:3, 3] = (1 - s) * world_T_from[:3, 3] + s * world_T_to[:3, 3]
        target[:3, :3] = slerp_matrix(world_T_from[:3, :3], world_T_to[:3, :3], s)
        found = solve_ik_near(target, q, tool_length_m=tool_length_m)
        if not found.reached:
            q = q if partial else np.asarray(q_from, dtype=float).copy()
            at = forward_kinematics(q, tool_length_m)
            short_m = float(np.linalg.norm(world_T_to[:3, 3] - at[:3, 3]))
            return Reach(q, False, short_m, rotation_angle(world_T_to[:3, :3], at[:3, :3]), found.at_limit)
        q = found.q_rad
    return Reach(q, True, 0.0, 0.0, ())
