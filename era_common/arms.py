"""The arms on the servicer, in one table (as ``era_common.cameras`` is for cameras, ``era_common.tools`` for tools).

Two arms, both from the one arm description (``era_common/assets/era_arm.xml``, the seed's D-H table):

* ``era``, the first arm: today's arm exactly, its base (D-H frame 0) at the world origin on the
  servicer's top face, its cameras and its tools; its keys are today's (``P/tm/joint_states``,
  ``P/tc/joints``, …), so scripts, the recorder and the ROS bridge work unchanged for it.
* ``holder``, the second arm: the same description attached with ``MjSpec`` under the name prefix
  ``holder/`` (``era_common.arm_mount``) at a base on the servicer's +Y face, its axis along +Y, low
  (below the first arm's workspace); no cameras, no tools: a fixed grapple end-effector on its flange (a
  probe, ``GRAPPLE``) that captures the client's grapple fixture. Its keys are under ``P/arm/holder``
  (``P/arm/holder/tm/joint_states``, ``P/arm/holder/tc/joints``, ``…/tc/stop``, ``…/tc/grapple``).

Why the same description for the holder and not a shorter holding arm: one D-H table, one tested
kinematics, the seed's PID gains unchanged, and its 5 m reach covers the fixture from the servicer
with every joint at least 0.24 rad inside its limits (``era_common/assets/README.md``, *The second arm*).

Conventions: world frame (the first arm's base), m, rad; ``base_wxyz`` a unit quaternion, scalar first;
``world_T_base`` maps an arm's D-H frame 0 coordinates to world coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from era_common.cameras import CAMERA_NAMES
from era_common.kinematics import JOINT_NAMES, inverse_kinematics
from era_common.tools import TOOL_NAMES
from era_common.wire.keys import Keys

#: The first arm's name: its keys are the prefix's own (``Keys(P)``).
FIRST_ARM = "era"
#: The second arm's name.
HOLDER_ARM = "holder"


@dataclass(frozen=True)
class GrappleSpec:
    """A fixed grapple end-effector on an arm's flange and the fixture it captures on the client.

    The probe is a body on the flange (the wrist site's frame, D-H frame n with no tool): a capsule
    along ``-x_n`` whose tip site (``tip_site``) lies ``length_m`` beyond the flange with the flange's
    axes, so D-H frame n of the arm is the probe tip (``tool_length_m = length_m``). The fixture is a
    site on the client's body (``fixture_site``, on a knob ``fixture_geom`` standing ``standoff_m`` off
    the client's +X face, drawn only) whose frame is the one the probe tip's must match: its x out of the
    client (+X world), so the probe points into the fixture; y and z turned 90° about x (the pose the
    holder reaches with the largest joint margins). The capture weld (``weld``) is switched on only
    inside the envelope (``envelope_m``, ``envelope_deg``: the distance of the two origins and the angle
    between the frames), as the tool interface's (``sim_server.tool_interface``); it joins the probe's body
    to the client's (``fixture_body``) where the capture finds them (``sim_server.holder``). ``grasp_seed_rad``:
    an IK seed on the branch of the grasp (``grasp_joints``).
    """

    length_m: float
    radius_m: float
    mass_kg: float
    fixture_world_m: tuple[float, float, float]
    fixture_world_wxyz: tuple[float, float, float, float]
    standoff_m: float
    envelope_m: float
    envelope_deg: float
    grasp_seed_rad: tuple[float, ...]
    body: str = "grapple"
    tip_site: str = "grapple_tip"
    fixture_body: str = "client"
    fixture_geom: str = "grapple_fixture"
    fixture_site: str = "grapple_fixture"
    weld: str = "grapple"


#: The holder's grapple. The fixture on the client's +X face (x = -3.506 m; the face spans y ±0.9, z 0.1..1.9)
#: at y = +0.8, z = 0.3: off the blanket (y within ±0.5, z 0.7..1.3), low and to the side, where the holder
#: reaches it from below the first arm's cutting poses (their upper and lower limbs stay above z 0.65 m);
#: its frame turned 90° about x (the grasp with the widest joint margins from the holder's base). The
#: probe's tip meets it 0.1 m out from the hull, so the probe never touches the hull at capture. The
#: envelope is wider than a tool's (5 mm, 2°): a grapple fixture's guides (a probe and drogue, a snare's
#: cam) are larger than a tool changer's pins. Probe mass 0.5 kg (chosen, as the inspector's: a light probe).
_HALF = math.sqrt(0.5)
GRAPPLE = GrappleSpec(
    length_m=0.15,
    radius_m=0.03,
    mass_kg=0.5,
    fixture_world_m=(-3.406, 0.8, 0.3),
    fixture_world_wxyz=(_HALF, _HALF, 0.0, 0.0),
    standoff_m=0.1,
    envelope_m=0.010,
    envelope_deg=3.0,
    grasp_seed_rad=(0.0, 0.0, -1.2, -1.3, 1.0, 0.3),
)


@dataclass(frozen=True)
class ArmSpec:
    """One arm on the servicer.

    Args:
        name: the wire name (``P/sim/info`` ``arms[].name``, the authority request's ``arm``).
        prefix: the MJCF name prefix of its bodies, joints, actuators and sites (``""``: the first arm's
            names as ``era_arm.xml`` has them; ``"holder/"``: attached with that prefix).
        joint_names: its joints in D-H order, as the wire names them (without the MJCF prefix).
        base_position_m: its D-H frame 0's origin, world frame (m).
        base_wxyz: its D-H frame 0's orientation, world frame (unit quaternion, scalar first).
        home_rad: its joints at home (rad): the first arm's is the ``home`` keyframe's; the holder's is its
            stow, clear of the first arm's workspace.
        cameras: the wire names of the cameras it carries (``era_common.cameras``).
        tools: the wire names of the tools it can take (``era_common.tools``).
        end_effector: ``"tool"`` (a tool interface on the flange) or ``"grapple"`` (``grapple``, fixed).
        grapple: the grapple end-effector and its fixture (only with ``end_effector == "grapple"``).
        key_path: where its keys live under the prefix P (``""``: P itself; ``"arm/holder"``).
    """

    name: str
    prefix: str
    joint_names: tuple[str, ...]
    base_position_m: tuple[float, float, float]
    base_wxyz: tuple[float, float, float, float]
    home_rad: tuple[float, ...]
    cameras: tuple[str, ...]
    tools: tuple[str, ...]
    end_effector: str
    grapple: GrappleSpec | None = None
    key_path: str = ""

    def mjcf(self, name: str) -> str:
        """The MJCF name of one of its elements (``"joint1"`` -> ``"holder/joint1"``)."""
        return f"{self.prefix}{name}"

    @property
    def mjcf_joint_names(self) -> tuple[str, ...]:
        return tuple(self.mjcf(n) for n in self.joint_names)

    def world_T_base(self) -> np.ndarray:
        """Its D-H frame 0 in the world (4x4)."""
        return world_T_from(self.base_position_m, self.base_wxyz)

    def keys(self, prefix: str) -> Keys:
        """Its keys under the prefix P: ``Keys(P)`` for the first arm, ``Keys(P/arm/<name>)`` for another."""
        return Keys(prefix if not self.key_path else f"{prefix}/{self.key_path}")


def world_T_from(position_m, wxyz) -> np.ndarray:
    """A 4x4 transform from a position (m) and a unit quaternion (scalar first)."""
    w, x, y, z = (float(v) for v in wxyz)
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = position_m
    return T


ERA = ArmSpec(
    name=FIRST_ARM,
    prefix="",
    joint_names=JOINT_NAMES,
    base_position_m=(0.0, 0.0, 0.0),
    base_wxyz=(1.0, 0.0, 0.0, 0.0),
    home_rad=(0.0,) * len(JOINT_NAMES),
    cameras=CAMERA_NAMES,
    tools=TOOL_NAMES,
    end_effector="tool",
)

#: The holder: its base on the servicer's +Y face (y = 0.7 m) at x = -0.2, z = -0.45, 0.27 m above that side's
#: solar wing (z = -0.72), its D-H z along +Y (turned -90° about x, then -75° about its own z, which puts
#: joint 1 near 0 at the grasp). Why there and not on the top face beside the first arm: two 5 m arms with
#: the seed's ±90° limits both reaching the client 3.5 m away take the same corridor from a top face (their
#: upper limbs clashed in the first arm's cuts, measured); from the side face, low, the holder's links run
#: under the first arm's (which stay above z 0.65 m towards the client) and out along +Y, 0.4 m clear of
#: every pose of six cuts across the blanket. Home (its stow): straight out along +Y over its wing, low,
#: away from everything the first arm does. The grasp has every joint 0.24 rad or more inside its limits.
_BASE_R = (math.cos(math.radians(-45.0)), math.sin(math.radians(-45.0)), 0.0, 0.0)  # -90° about x
_ROLL = (math.cos(math.radians(-37.5)), 0.0, 0.0, math.sin(math.radians(-37.5)))  # -75° about z


def _quat_mul(a, b) -> tuple[float, float, float, float]:
    """The Hamilton product ``a b`` of two ``wxyz`` quaternions (``b`` applied first, in ``a``'s frame)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


HOLDER = ArmSpec(
    name=HOLDER_ARM,
    prefix="holder/",
    joint_names=JOINT_NAMES,
    base_position_m=(-0.2, 0.72, -0.45),
    base_wxyz=_quat_mul(_BASE_R, _ROLL),
    home_rad=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    cameras=(),
    tools=(),
    end_effector="grapple",
    grapple=GRAPPLE,
    key_path=f"arm/{HOLDER_ARM}",
)

#: Every arm, the first first.
ARMS: tuple[ArmSpec, ...] = (ERA, HOLDER)
ARM_NAMES: tuple[str, ...] = tuple(a.name for a in ARMS)


def arm_spec(name: str) -> ArmSpec:
    """The arm called ``name``; ValueError naming the arms otherwise (a command's reason)."""
    for arm in ARMS:
        if arm.name == name:
            return arm
    raise ValueError(f"no arm '{name}': arms are {', '.join(ARM_NAMES)}")


def grasp_joints(arm: ArmSpec | None = None) -> np.ndarray:
    """The holder's joints (rad) with its probe's tip on the fixture at rest: IK in the world frame on its base,
    from ``GrappleSpec.grasp_seed_rad``. UnreachableError if the registry's numbers do not reach it."""
    arm = HOLDER if arm is None else arm
    g = arm.grapple
    target = world_T_from(g.fixture_world_m, g.fixture_world_wxyz)
    return inverse_kinematics(target, q0=g.grasp_seed_rad, tool_length_m=g.length_m, world_T_base=arm.world_T_base())


def arm_keys(name: str, prefix: str) -> Keys:
    """The keys of arm ``name`` under the prefix P (``arm_spec(name).keys(prefix)``)."""
    return arm_spec(name).keys(prefix)
