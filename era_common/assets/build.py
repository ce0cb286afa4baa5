"""Build the ERA arm's link meshes (trimesh) and write ``era_arm.xml`` from the D-H table.

Run ``python -m era_common.assets.build`` after changing the D-H table, a mass or a shape; the
outputs (``era_common/assets/meshes/*.stl`` and ``era_common/assets/era_arm.xml``) are committed, and
``tests/test_model.py`` checks that they are up to date.

Body frames: body ``link<i>`` sits on D-H frame i-1 turned by joint i (its hinge is the body's
local z axis through its origin). Its child is placed by the fixed part of the D-H row
``Rz(theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, so the MuJoCo chain is the D-H chain exactly.
Every mesh vertex is written in its body's frame; inertias come from the meshes (uniform density
per link, the link's mass from the seed's Table 2.2). The cameras are the registry's
(``era_common.cameras``): those fixed on link 6 in ``era_arm.xml``, a tool's on its body in
``era_tools.xml``; ``build(out, cameras=...)`` writes a model with others. On link 6's tool
flange sits the wrist force/torque sensor (``wrist_sensor_lines``).

The tools (``era_common.tools``, the cutter among them) are bodies of their own, each with a free
joint, held on the flange or in their slot of the tool box by welds: ``era_tools.xml`` (``tools_xml``),
which ``scene.xml`` includes, holds the box, the tools, their welds and their contact exclusions.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from era_common.assets import ASSETS_DIR
from era_common.cameras import CAMERAS, CameraSpec
from era_common.kinematics import (
    DH_TABLE,
    END_EFFECTOR_LENGTH_M,
    JOINT_LOWER_RAD,
    JOINT_NAMES,
    JOINT_UPPER_RAD,
    dh_transform,
)
from era_common.model import WRIST_BODY, WRIST_FORCE_SENSOR, WRIST_SITE, WRIST_TORQUE_SENSOR
from era_common.tools import CAPTURE_TOL_M, TOOL_BOX, TOOLS, ToolSpec

#: Link masses (kg), seed Table 2.2. The tools' (the cutter's among them) are in ``era_common.tools``.
LINK_MASS_KG = {
    "link1": 4.0606,  # Base
    "link2": 1.572,  # Lower wrist
    "link3": 10.7876,  # Lower limb
    "link4": 9.9015,  # Upper limb
    "link5": 1.5257,  # Upper wrist
    "link6": 4.0606,  # End-effector
}
#: Every body's mass (kg): the links', then the tools'.
BODY_MASS_KG = LINK_MASS_KG | {t.name: t.mass_kg for t in TOOLS}

#: The welds of the tool interface (``<weld solref solimp>``), chosen here (``era_common/assets/README.md``).
#: MuJoCo's soft weld acts like a critically damped spring whose stiffness is the tool's own mass (or
#: inertia) over the time constant squared, and whose static give under a load is ``(1 - d) / d`` of
#: that load's acceleration over the stiffness. So: the impedance d at MuJoCo's highest, 0.9999 (the
#: 19 g cutter then yields 0.02 mm at its tip under the 1.7 N of a cut, where 0.99 let it yield 1.2 mm
#: and the cut drift 0.3 mm); and per tool the shortest time constant, at least two 2 ms steps (the
#: stiffest MuJoCo integrates stably), whose pull on a tool captured at the envelope's edge
#: (``CAPTURE_TOL_M``) stays under ``WELD_PULL_N``, a quarter of the wrist sensor's 40 N limit.
WELD_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
WELD_PULL_N = 10.0
WELD_MIN_TIMECONST_S = 0.004


def weld_solref(tool: ToolSpec) -> tuple[float, float]:
    """``solref`` (time constant s, damping ratio) of ``tool``'s welds: the pull ``m (1/tc²) CAPTURE_TOL_M``
    of a capture at the envelope's edge at most ``WELD_PULL_N``, the time constant at least
    ``WELD_MIN_TIMECONST_S``; critically damped."""
    return max(WELD_MIN_TIMECONST_S, math.sqrt(tool.mass_kg * CAPTURE_TOL_M / WELD_PULL_N)), 1.0


#: Reflected motor rotor inertia per joint (kg m^2): a BLDC rotor of ~1e-4 kg m^2 behind a
#: 100:1 harmonic drive. Not in the seed; needed for its PID gains to be stable at a 2 ms step.
ARMATURE_KGM2 = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)

#: Torque limits (N m) of the joint motors. Not in the seed; sized for 2.5 m/s^2 gravity plus the
#: seed's sine test with margin.
TORQUE_LIMIT_NM = (1000.0, 3000.0, 1500.0, 1000.0, 400.0, 400.0)

#: Collision capsule radius per link (m), matching the mesh tube radius.
LINK_RADIUS_M = {"link1": 0.11, "link2": 0.10, "link3": 0.075, "link4": 0.07, "link5": 0.10, "link6": 0.10}

BLADE_RADIUS_M = 0.06
BLADE_THICKNESS_M = 0.002

SECTIONS = 48


@dataclass(frozen=True)
class Inertial:
    mass_kg: float
    com_m: np.ndarray
    inertia_kgm2: np.ndarray  # 3x3 about the COM, body axes


def cylinder_between(p0, p1, radius: float) -> trimesh.Trimesh:
    """A closed cylinder whose axis runs from p0 to p1 (body frame, m)."""
    return trimesh.creation.cylinder(radius=radius, segment=np.array([p0, p1], dtype=float), sections=SECTIONS)


def housing(center, axis, radius: float, length: float) -> trimesh.Trimesh:
    """A joint housing: a cylinder of ``length`` along ``axis`` centred on ``center``."""
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    center = np.asarray(center, dtype=float)
    return cylinder_between(center - axis * length / 2, center + axis * length / 2, radius)


def child_transform(i: int) -> np.ndarray:
    """Fixed transform from body ``link<i+1>``'s parent (link i, 0-based row i) to its child."""
    row = DH_TABLE[i]
    return dh_transform(row.theta_offset_rad, row.d_m, row.a_m, row.alpha_rad)


def link_meshes() -> dict[str, trimesh.Trimesh]:
    """The link shapes, after the seed's CAD parts (Figs. 2.4-2.8), each in its body frame."""
    meshes: dict[str, trimesh.Trimesh] = {}
    for i in range(6):
        name = f"link{i + 1}"
        T = child_transform(i)
        end, next_axis = T[:3, 3], T[:3, 2]
        r = LINK_RADIUS_M[name]
        parts = []
        if name == "link1":  # Base (Fig. 2.4): flange, barrel, joint-2 housing
            parts += [cylinder_between([0, 0, 0], [0, 0, 0.05], 0.2), cylinder_between([0, 0, 0.05], end, r)]
            parts.append(housing(end, next_axis, 0.13, 0.3))
        elif name in ("link2", "link5"):  # Wrists (Fig. 2.5): short arm, housing of the next joint
            parts += [cylinder_between([0, 0, 0], end, r), housing(end, next_axis, 0.12, 0.28)]
        elif name in ("link3", "link4"):  # Limbs (Figs. 2.6, 2.7): tube with a joint at each end
            parts += [cylinder_between([0, 0, 0], end, r), housing([0, 0, 0], [0, 0, 1], 0.12, 0.22)]
            parts.append(housing(end, next_axis, 0.115, 0.2))
            if name == "link3":  # the lower limb carries the mutual joint surface (elbow collar)
                parts.append(housing(end * 0.93, end, 0.095, 0.12))
        elif name == "link6":  # End-effector (Fig. 2.4 again): barrel ending in the tool flange
            direction = end / np.linalg.norm(end)
            flange = direction * END_EFFECTOR_LENGTH_M
            parts += [housing([0, 0, 0], [0, 0, 1], 0.12, 0.24), cylinder_between([0, 0, 0], flange * 0.92, r)]
            parts.append(cylinder_between(flange * 0.92, flange, 0.16))
        meshes[name] = trimesh.util.concatenate(parts)
    return meshes


def tool_meshes() -> dict[str, trimesh.Trimesh]:
    """Every tool's shape in its mount frame (``era_common.tools``: tip at ``(-length_m, 0, 0)``)."""
    return {"cutter": cutter_mesh(), "gripper": gripper_mesh(), "inspector": inspector_mesh()}


def cutter_mesh() -> trimesh.Trimesh:
    """Cutter tool (Fig. 2.8) in its mount frame: motor block, pegs, shaft and rotary blade.

    The blade is a disc in the x-z plane of frame n whose rim touches the tool tip at
    ``(-CUTTER_LENGTH_M, 0, 0)``; the blade cuts along ``z_n`` with its edge pointing along ``-x_n``.
    (The shape of before issue 24, moved from the link-6 frame by the end-effector's length.)
    """
    tip_x = -_tool("cutter").length_m
    motor = trimesh.creation.box(extents=[0.1, 0.09, 0.11])
    motor.apply_translation([-0.05, 0, 0])
    pegs = [cylinder_between([0, 0, z], [-0.02, 0, z], 0.01) for z in (-0.04, 0.04)]
    blade_center_x = tip_x + BLADE_RADIUS_M
    shaft = cylinder_between([-0.1, 0, 0], [blade_center_x, 0, 0], 0.012)
    blade = cylinder_between(
        [blade_center_x, -BLADE_THICKNESS_M / 2, 0], [blade_center_x, BLADE_THICKNESS_M / 2, 0], BLADE_RADIUS_M
    )
    return trimesh.util.concatenate([motor, shaft, blade, *pegs])


#: The blanket tool's jaws (m): their length along the tool axis, their gap and plate thickness.
GRIPPER_JAW_LENGTH_M = 0.10
GRIPPER_JAW_GAP_M = 0.02
GRIPPER_JAW_THICKNESS_M = 0.01
#: How far short of its tip the blanket tool's collision capsule ends (m): its jaws' last 15 mm are
#: visual only, so a grasp 2.5 mm above the blanket keeps the capsule 17.5 mm off it (clearance 10 mm).
GRIPPER_CAPSULE_SHORT_M = 0.015


def gripper_mesh() -> trimesh.Trimesh:
    """The blanket tool in its mount frame, after RRM's and MDA's blanket manipulation tools: an
    interface plate, a drive housing, and two flat jaws either side of the tool's x-z plane whose tips
    pinch at the tool tip ``(-length_m, 0, 0)`` (a blanket edge goes between them, along ``z_n``)."""
    tip_x = -_tool("gripper").length_m
    plate = cylinder_between([0, 0, 0], [-0.02, 0, 0], 0.08)
    drive = cylinder_between([-0.02, 0, 0], [tip_x + GRIPPER_JAW_LENGTH_M, 0, 0], 0.05)
    jaws = []
    for side in (-1, 1):
        jaw = trimesh.creation.box(extents=[GRIPPER_JAW_LENGTH_M, GRIPPER_JAW_THICKNESS_M, 0.06])
        y = side * (GRIPPER_JAW_GAP_M + GRIPPER_JAW_THICKNESS_M) / 2
        jaw.apply_translation([tip_x + GRIPPER_JAW_LENGTH_M / 2, y, 0])
        jaws.append(jaw)
    return trimesh.util.concatenate([plate, drive, *jaws])


def inspector_mesh() -> trimesh.Trimesh:
    """The inspection camera tool in its mount frame, after RRM's VIPIR: an interface plate, an
    electronics housing, a slender boom and the camera head at the tool tip, looking along ``-x_n``."""
    tip_x = -_tool("inspector").length_m
    plate = cylinder_between([0, 0, 0], [-0.02, 0, 0], 0.08)
    housing_part = cylinder_between([-0.02, 0, 0], [-0.09, 0, 0], 0.05)
    boom = cylinder_between([-0.09, 0, 0], [tip_x + 0.03, 0, 0], 0.012)
    head = trimesh.creation.box(extents=[0.03, 0.04, 0.04])
    head.apply_translation([tip_x + 0.015, 0, 0])
    return trimesh.util.concatenate([plate, housing_part, boom, head])


def _tool(name: str) -> ToolSpec:
    return next(t for t in TOOLS if t.name == name)


def inertial_of(mesh: trimesh.Trimesh, mass_kg: float) -> Inertial:
    """Mass properties of a mesh scaled to ``mass_kg`` (uniform density; overlapping parts add)."""
    volume = mesh.volume
    density = mass_kg / volume
    mesh = mesh.copy()
    mesh.density = density
    return Inertial(mass_kg, np.asarray(mesh.center_mass), np.asarray(mesh.moment_inertia))


def fmt(values, digits: int = 9) -> str:
    return " ".join(f"{float(v):.{digits}g}" for v in np.ravel(values))


def quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    m = rotation
    w = np.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2
    x = np.copysign(x, m[2, 1] - m[1, 2])
    y = np.copysign(y, m[0, 2] - m[2, 0])
    z = np.copysign(z, m[1, 0] - m[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def inertial_xml(inertial: Inertial) -> str:
    i = inertial.inertia_kgm2
    full = [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]
    return f'<inertial pos="{fmt(inertial.com_m)}" mass="{inertial.mass_kg}" fullinertia="{fmt(full)}"/>'


def camera_xyaxes(position, look_at, up_hint) -> str:
    """MuJoCo ``xyaxes`` for a camera at ``position`` looking at ``look_at`` (it looks along -z)."""
    forward = np.asarray(look_at, float) - np.asarray(position, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up_hint)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return fmt(np.concatenate([right, up]) + 0.0, 6)  # (+ 0.0: no -0 written)


def camera_elements(cameras: Sequence[CameraSpec], pad: str) -> list[str]:
    """The ``<camera>`` elements of ``cameras``, each in its mount's frame."""
    return [
        f'{pad}<camera name="{c.mjcf_name}" pos="{fmt(c.position_m)}" fovy="{c.fovy_deg:g}" '
        f'xyaxes="{camera_xyaxes(c.position_m, c.look_at_m, c.up_hint)}"/>'
        for c in cameras
    ]


def camera_lines(cameras: Sequence[CameraSpec], pad: str) -> list[str]:
    """The ``<camera>`` elements of those of ``cameras`` fixed on link 6 (link-6 frame), then a black
    housing box at each."""
    fixed = [c for c in cameras if c.tool is None]
    lines = camera_elements(fixed, pad)
    lines += [
        f'{pad}<geom class="visual" type="box" size="0.03 0.025 0.025" pos="{fmt(c.position_m)}" material="camera"/>'
        for c in fixed
    ]
    return lines


def wrist_sensor_lines(pad: str, indent: str) -> list[str]:
    """The wrist force/torque sensor on link 6's tool flange.

    The sensor is a joint-less, massless body (its housing's mass stays in link 6's 4.0606 kg, so
    the arm's dynamics are unchanged) whose frame is link 6's; its site ``WRIST_SITE`` sits on the
    tool flange (``END_EFFECTOR_LENGTH_M`` along link 6's axis), axes those of frame n. The tool in
    hand is welded to that site (``tools_xml``), so MuJoCo's ``force``/``torque`` sensors on it read the
    wrench the arm side exerts on the tool through the weld (``era_common.model.SceneModel.wrist_wrench``).
    """
    x0 = -END_EFFECTOR_LENGTH_M
    return [
        f'{pad}<body name="{WRIST_BODY}">',
        f'{pad}{indent}<site name="{WRIST_SITE}" pos="{fmt([x0, 0, 0])}" size="0.012" rgba="0.9 0.6 0.1 1"/>',
        f"{pad}</body>",
    ]


def tool_body_lines(
    tool: ToolSpec, inertial: Inertial, world_T_mount: np.ndarray, pad: str, cameras: Sequence[CameraSpec] = CAMERAS
) -> list[str]:
    """One tool: a free body whose frame is its mount frame, placed at ``world_T_mount``; its mesh,
    collision shapes, mount and tip sites, and those of ``cameras`` it carries (their ``tool``: its name;
    the mount frame's coordinates; the camera head of its mesh is their housing)."""
    inner = pad + "    "
    tip = [-tool.length_m, 0.0, 0.0]
    lines = [
        f'{pad}<body name="{tool.name}" childclass="era" pos="{fmt(world_T_mount[:3, 3])}" '
        f'quat="{fmt(quat_wxyz(world_T_mount[:3, :3]))}">',
        f'{inner}<freejoint name="{tool.name}_free"/>',
        f"{inner}{inertial_xml(inertial)}",
        f'{inner}<geom class="visual" mesh="{tool.name}" material="{"blade" if tool.name == "cutter" else "tool"}"/>',
    ]
    if tool.name == "cutter":
        lines += [
            f'{inner}<geom class="collision" type="box" size="0.05 0.045 0.055" pos="{fmt([-0.05, 0, 0])}"/>',
            f'{inner}<geom name="blade" class="collision" type="cylinder" '
            f'size="{BLADE_RADIUS_M} {BLADE_THICKNESS_M / 2}" pos="{fmt([tip[0] + BLADE_RADIUS_M, 0, 0])}" '
            f'zaxis="0 1 0"/>',
        ]
    else:
        # The capsule's end stops short of the tip: the blanket tool's jaws pinch a flap's edge a few
        # millimetres above the blanket (``era_common.flap_slots``) with the capsule clear of it and the hull.
        end = tip[0] + (GRIPPER_CAPSULE_SHORT_M + 0.05 if tool.name == "gripper" else 0.04)
        axis = fmt([-0.03, 0, 0, end, 0, 0])
        lines.append(f'{inner}<geom class="collision" type="capsule" size="0.05" fromto="{axis}"/>')
    lines += [
        f'{inner}<site name="{tool.mount_site}" size="0.008" rgba="0.2 0.8 0.2 1"/>',
        f'{inner}<site name="{tool.tip_site}" pos="{fmt(tip)}" size="0.01"/>',
    ]
    lines += camera_elements([c for c in cameras if c.tool == tool.name], inner)
    lines.append(f"{pad}</body>")
    return lines


def tools_xml(inertials: dict[str, Inertial], cameras: Sequence[CameraSpec] = CAMERAS) -> str:
    """The MJCF text of the tool box and the tools (``era_tools.xml``, included by ``scene.xml``).

    The box is a fixed body (a strut from the servicer's +X face, a tray, a cradle ring per slot) with a
    site per slot (the slot's frame). Each tool is a free body, placed in its slot; two welds hold it:
    ``hold_<tool>`` (the flange site ``wrist_ft`` to the tool's mount site) and ``stow_<tool>`` (its
    slot's site to its mount site). The file has every tool stowed (its ``qpos0`` in its slot, the stow
    welds on), a state that holds as it is; ``SceneModel.place_tools`` (the sim's reset) then takes
    ``DEFAULT_TOOL`` into hand. The tools do not collide with the box (``<exclude>``): stowing is the
    interface's, not the contacts'.
    """
    box = TOOL_BOX
    center = np.asarray(box.center_m)
    half = np.asarray(box.half_extent_m)
    slot_quat = fmt(quat_wxyz(box.world_R_slot))
    strut_from = np.array([0.7, -0.5, -0.4])
    strut_to = center + np.array([-half[0], 0.0, -half[2] / 2])
    spacecraft = 'contype="0" conaffinity="3" group="1" density="0"'  # scene.xml's spacecraft class, written out
    lines = [
        '    <body name="tool_box" pos="0 0 0">',
        f'      <geom name="tool_box_strut" type="capsule" size="0.04" '
        f'fromto="{fmt(np.concatenate([strut_from, strut_to]))}" {spacecraft} material="tool_box"/>',
        f'      <geom name="tool_box_tray" type="box" size="{fmt(half)}" pos="{fmt(center)}" {spacecraft} '
        'material="tool_box"/>',
    ]
    for tool in TOOLS:
        p = np.asarray(box.slot_positions_m[tool.slot])
        lines.append(f'      <site name="{tool.slot}" pos="{fmt(p)}" quat="{slot_quat}" size="0.01"/>')
        ring = p - np.array([0.0, 0.0, 0.04])
        lines.append(
            f'      <geom name="{tool.slot}_cradle" type="cylinder" size="0.09 0.01" pos="{fmt(ring)}" '
            'contype="0" conaffinity="0" group="1" density="0" material="tool_box"/>'
        )
    lines.append("    </body>")
    for tool in TOOLS:
        lines += tool_body_lines(tool, inertials[tool.name], box.world_T_slot(tool.slot), "    ", cameras)
    welds = []
    for tool in TOOLS:
        for name, site1, active in ((tool.hold_weld, WRIST_SITE, False), (tool.stow_weld, tool.slot, True)):
            welds.append(
                f'    <weld name="{name}" site1="{site1}" site2="{tool.mount_site}" active="{str(active).lower()}" '
                f'solref="{fmt(weld_solref(tool), 4)}" solimp="{fmt(WELD_SOLIMP)}"/>'
            )
    excludes = "\n".join(f'    <exclude body1="{t.name}" body2="tool_box"/>' for t in TOOLS)
    meshes = "\n".join(f'    <mesh name="{t.name}" file="{t.name}.stl"/>' for t in TOOLS)
    body_text = "\n".join(lines)
    weld_text = "\n".join(welds)
    return f"""<!-- GENERATED by era_common/assets/build.py from era_common/tools.py. Do not edit. -->
<mujoco model="era_tools">
  <asset>
    <material name="tool" rgba="0.62 0.64 0.68 1" specular="0.5"/>
    <material name="tool_box" rgba="0.3 0.32 0.36 1" specular="0.2"/>
{meshes}
  </asset>

  <worldbody>
{body_text}
  </worldbody>

  <equality>
{weld_text}
  </equality>

  <contact>
{excludes}
  </contact>
</mujoco>
"""


def arm_xml(inertials: dict[str, Inertial], cameras: Sequence[CameraSpec] = CAMERAS) -> str:
    """The MJCF text of the arm (robot only, menagerie style), with ``cameras`` on the end-effector."""
    lines = []
    indent = "    "
    for i in range(6):
        name = f"link{i + 1}"
        pad = indent * (i + 1)
        if i == 0:
            lines.append(f'{pad}<body name="{name}" childclass="era">')
        else:
            T = child_transform(i - 1)
            lines.append(f'{pad}<body name="{name}" pos="{fmt(T[:3, 3])}" quat="{fmt(quat_wxyz(T[:3, :3]))}">')
        inner = pad + indent
        lines.append(f"{inner}{inertial_xml(inertials[name])}")
        lines.append(f'{inner}<joint name="{JOINT_NAMES[i]}" armature="{ARMATURE_KGM2[i]}"/>')
        lines.append(f'{inner}<geom class="visual" mesh="{name}" material="{"limb" if i in (2, 3) else "joint"}"/>')
        end = child_transform(i)[:3, 3]
        if name == "link6":
            end = end / np.linalg.norm(end) * END_EFFECTOR_LENGTH_M
        start = np.zeros(3) if name != "link1" else np.array([0, 0, 0.12])
        lines.append(
            f'{inner}<geom class="collision" type="capsule" size="{LINK_RADIUS_M[name]}" '
            f'fromto="{fmt(np.concatenate([start, end]))}"/>'
        )
        if name == "link6":
            lines += camera_lines(cameras, inner)
            lines += wrist_sensor_lines(inner, indent)
    for i in reversed(range(6)):
        lines.append(f"{indent * (i + 1)}</body>")
    bodies = "\n".join(lines)
    limits = " ".join(f"{lo:.10g} {hi:.10g}" for lo, hi in zip(JOINT_LOWER_RAD, JOINT_UPPER_RAD, strict=True))
    assert len(set(limits.split())) == 2, "per-joint limits differ: write one default per joint"
    lo, hi = JOINT_LOWER_RAD[0], JOINT_UPPER_RAD[0]
    meshes = "\n".join(f'    <mesh name="{n}" file="{n}.stl"/>' for n in LINK_MASS_KG)
    actuators = "\n".join(
        f'    <motor name="{j}" joint="{j}" ctrlrange="{-t:g} {t:g}"/>'
        for j, t in zip(JOINT_NAMES, TORQUE_LIMIT_NM, strict=True)
    )
    return f"""<!-- GENERATED by era_common/assets/build.py from the D-H table in kinematics.py. Do not edit. -->
<mujoco model="era_arm">
  <compiler angle="radian" meshdir="meshes" autolimits="true"/>

  <default>
    <default class="era">
      <joint type="hinge" axis="0 0 1" range="{lo:.10g} {hi:.10g}" damping="0"/>
      <default class="visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <!-- Arm geoms collide with the satellites (conaffinity 1) but not with each other. -->
        <geom contype="1" conaffinity="0" group="3" density="0" rgba="0.8 0.2 0.2 0.4"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="joint" rgba="0.82 0.83 0.85 1" specular="0.4"/>
    <material name="limb" rgba="0.95 0.95 0.93 1" specular="0.3"/>
    <material name="blade" rgba="0.45 0.46 0.5 1" specular="0.8"/>
    <material name="camera" rgba="0.05 0.05 0.05 1"/>
{meshes}
  </asset>

  <worldbody>
    <site name="arm_base" size="0.02"/>
{bodies}
  </worldbody>

  <actuator>
{actuators}
  </actuator>

  <sensor>
    <!-- The wrist F/T sensor: what the arm side exerts on the cutter, in the site's frame, about its origin. -->
    <force name="{WRIST_FORCE_SENSOR}" site="{WRIST_SITE}"/>
    <torque name="{WRIST_TORQUE_SENSOR}" site="{WRIST_SITE}"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
"""


def build(out_dir: Path = ASSETS_DIR, cameras: Sequence[CameraSpec] = CAMERAS) -> dict[str, Inertial]:
    """Write the meshes, ``era_arm.xml`` (with ``cameras``) and ``era_tools.xml`` into ``out_dir``; return
    the inertials."""
    (out_dir / "meshes").mkdir(parents=True, exist_ok=True)
    inertials = {}
    for name, mesh in (link_meshes() | tool_meshes()).items():
        mesh.export(out_dir / "meshes" / f"{name}.stl")
        inertials[name] = inertial_of(mesh, BODY_MASS_KG[name])
    (out_dir / "era_arm.xml").write_text(arm_xml(inertials, cameras))
    (out_dir / "era_tools.xml").write_text(tools_xml(inertials, cameras))
    return inertials


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ASSETS_DIR, help="output folder (default: era_common/assets/)")
    args = parser.parse_args()
    for name, inertial in build(args.out).items():
        print(
            f"{name:7s} m={inertial.mass_kg:8.4f} kg com={fmt(inertial.com_m, 4)} "
            f"I_diag={fmt(np.diag(inertial.inertia_kgm2), 4)} kg m^2"
        )


if __name__ == "__main__":
    main()
