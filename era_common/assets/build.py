"""Build the ERA arm's link meshes (trimesh) and write ``era_arm.xml`` from the D-H table.

Run ``python -m era_common.assets.build`` after changing the D-H table, a mass or a shape; the
outputs (``era_common/assets/meshes/*.stl`` and ``era_common/assets/era_arm.xml``) are committed, and
``tests/test_model.py`` checks that they are up to date.

Body frames: body ``link<i>`` sits on D-H frame i-1 turned by joint i (its hinge is the body's
local z axis through its origin). Its child is placed by the fixed part of the D-H row
``Rz(theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, so the MuJoCo chain is the D-H chain exactly.
Every mesh vertex is written in its body's frame; inertias come from the meshes (uniform density
per link, the link's mass from the seed's Table 2.2). The cameras on link 6 are the registry's
(``era_common.cameras``); ``build(out, cameras=...)`` writes a model with others. Between link 6 and
the cutter sits the wrist force/torque sensor (``wrist_sensor_lines``).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from era_common.assets import ASSETS_DIR
from era_common.cameras import CAMERAS, CameraSpec
from era_common.kinematics import DH_TABLE, JOINT_LOWER_RAD, JOINT_NAMES, JOINT_UPPER_RAD, dh_transform
from era_common.model import WRIST_BODY, WRIST_FORCE_SENSOR, WRIST_SITE, WRIST_TORQUE_SENSOR

#: Link masses (kg), seed Table 2.2. The cutter is its own body on link 6.
LINK_MASS_KG = {
    "link1": 4.0606,  # Base
    "link2": 1.572,  # Lower wrist
    "link3": 10.7876,  # Lower limb
    "link4": 9.9015,  # Upper limb
    "link5": 1.5257,  # Upper wrist
    "link6": 4.0606,  # End-effector
    "cutter": 0.0192,  # Cutter tool (motor housing and blade)
}

#: Reflected motor rotor inertia per joint (kg m^2): a BLDC rotor of ~1e-4 kg m^2 behind a
#: 100:1 harmonic drive. Not in the seed; needed for its PID gains to be stable at a 2 ms step.
ARMATURE_KGM2 = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)

#: Torque limits (N m) of the joint motors. Not in the seed; sized for 2.5 m/s^2 gravity plus the
#: seed's sine test with margin.
TORQUE_LIMIT_NM = (1000.0, 3000.0, 1500.0, 1000.0, 400.0, 400.0)

#: Collision capsule radius per link (m), matching the mesh tube radius.
LINK_RADIUS_M = {"link1": 0.11, "link2": 0.10, "link3": 0.075, "link4": 0.07, "link5": 0.10, "link6": 0.10}

END_EFFECTOR_LENGTH_M = 0.577  # seed Table 2.2; the remaining 0.260 m of a6 is the cutter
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
    meshes["cutter"] = cutter_mesh()
    return meshes


def cutter_mesh() -> trimesh.Trimesh:
    """Cutter tool (Fig. 2.8) in the link-6 frame: motor block, shaft and rotary blade.

    The blade is a disc in the x-z plane of frame n whose rim touches the tool tip at
    ``(a6, 0, 0)``; the blade cuts along ``z_n`` with its edge pointing along ``-x_n``.
    """
    a6 = DH_TABLE[5].a_m
    x0 = -END_EFFECTOR_LENGTH_M
    motor = trimesh.creation.box(extents=[0.1, 0.09, 0.11])
    motor.apply_translation([x0 - 0.05, 0, 0])
    pegs = [cylinder_between([x0, 0, z], [x0 - 0.02, 0, z], 0.01) for z in (-0.04, 0.04)]
    blade_center_x = a6 + BLADE_RADIUS_M
    shaft = cylinder_between([x0 - 0.1, 0, 0], [blade_center_x, 0, 0], 0.012)
    blade = cylinder_between(
        [blade_center_x, -BLADE_THICKNESS_M / 2, 0], [blade_center_x, BLADE_THICKNESS_M / 2, 0], BLADE_RADIUS_M
    )
    return trimesh.util.concatenate([motor, shaft, blade, *pegs])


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
    return fmt(np.concatenate([right, up]), 6)


def camera_lines(cameras: Sequence[CameraSpec], pad: str) -> list[str]:
    """The ``<camera>`` elements of ``cameras`` (link-6 frame), then a black housing box at each."""
    lines = [
        f'{pad}<camera name="{c.mjcf_name}" pos="{fmt(c.position_m)}" fovy="{c.fovy_deg:g}" '
        f'xyaxes="{camera_xyaxes(c.position_m, c.look_at_m, c.up_hint)}"/>'
        for c in cameras
    ]
    lines += [
        f'{pad}<geom class="visual" type="box" size="0.03 0.025 0.025" pos="{fmt(c.position_m)}" material="camera"/>'
        for c in cameras
    ]
    return lines


def wrist_sensor_lines(inertials: dict[str, Inertial], pad: str, indent: str) -> list[str]:
    """The wrist force/torque sensor and the cutter it carries, as children of link 6.

    The sensor is a joint-less, massless body (its housing's mass stays in link 6's 4.0606 kg, so
    the arm's dynamics are unchanged) whose frame is link 6's; its site ``WRIST_SITE`` sits on the
    tool flange (``END_EFFECTOR_LENGTH_M`` along link 6's axis), axes those of frame n. The cutter is
    the sensor's child, so MuJoCo's ``force``/``torque`` sensors on the site read the wrench the arm
    side exerts on the cutter (``era_common.model.SceneModel.wrist_wrench``).
    """
    a6 = DH_TABLE[5].a_m
    x0 = -END_EFFECTOR_LENGTH_M
    tool = pad + indent * 2
    T6 = child_transform(5)
    return [
        f'{pad}<body name="{WRIST_BODY}">',
        f'{pad}{indent}<site name="{WRIST_SITE}" pos="{fmt([x0, 0, 0])}" size="0.012" rgba="0.9 0.6 0.1 1"/>',
        f'{pad}{indent}<body name="cutter">',
        f"{tool}{inertial_xml(inertials['cutter'])}",
        f'{tool}<geom class="visual" mesh="cutter" material="blade"/>',
        f'{tool}<geom class="collision" type="box" size="0.05 0.045 0.055" pos="{fmt([x0 - 0.05, 0, 0])}"/>',
        f'{tool}<geom name="blade" class="collision" type="cylinder" '
        f'size="{BLADE_RADIUS_M} {BLADE_THICKNESS_M / 2}" pos="{fmt([a6 + BLADE_RADIUS_M, 0, 0])}" zaxis="0 1 0"/>',
        f'{tool}<site name="tool_tip" pos="{fmt(T6[:3, 3])}" quat="{fmt(quat_wxyz(T6[:3, :3]))}" size="0.01"/>',
        f"{pad}{indent}</body>",
        f"{pad}</body>",
    ]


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
            lines += wrist_sensor_lines(inertials, inner, indent)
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
    """Write the meshes and ``era_arm.xml`` (with ``cameras``) into ``out_dir``; return the inertials."""
    (out_dir / "meshes").mkdir(parents=True, exist_ok=True)
    inertials = {}
    for name, mesh in link_meshes().items():
        mesh.export(out_dir / "meshes" / f"{name}.stl")
        inertials[name] = inertial_of(mesh, LINK_MASS_KG[name])
    (out_dir / "era_arm.xml").write_text(arm_xml(inertials, cameras))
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
