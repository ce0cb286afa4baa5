"""The servicing scene with every arm of the registry: ``scene.xml`` (the first arm, the world) plus each further
arm attached with ``MjSpec`` from the same arm description (``era_arm.xml``) under its name prefix.

``assemble(scene_path)`` returns the spec; ``era_common.model.load_model`` compiles it. What each attached arm
gets, from its ``era_common.arms.ArmSpec``:

* its bodies, joints and actuators, prefixed (``holder/link1``, ``holder/joint1``), on a frame at its base
  pose, and a site ``<prefix>arm_base`` there (D-H frame 0, as the first arm's ``arm_base``);
* none of the description's cameras and sensors (the registry gives it no cameras; its load is read in its
  joints' efforts) and not its keyframe (the scene's ``home`` holds every arm: ``home_rad``);
* a grapple end-effector (``arms.GrappleSpec``): a probe body on its flange (the wrist site's frame) with
  a collision capsule and the tip site; the fixture on the client (a body drawn only, no contacts, and its
  site); the capture weld between the probe and the fixture, declared inactive (``eq_active`` switches it:
  no recompile), and one joint equality per joint, ``<prefix>brake_<joint>``, inactive, the brakes it holds on while it
  holds the client (``sim_server.holder``);
* collision bits (``contype``/``conaffinity``) such that the two arms collide with each other and with the
  satellites but neither with itself: the first arm's geoms are ``1/0`` and the satellites' ``0/3``
  (``scene.xml``, ``era_tools.xml``), an attached arm's ``2/1``. A pair collides when either's
  ``contype`` meets the other's ``conaffinity``: first arm–satellite 1&3, attached–satellite 2&3,
  first–attached 1&1, first–first 1&0 and attached–attached 2&1 never.

The ``home`` keyframe holds every attached arm at its home (``apply_home``). Not ``qpos0``: MuJoCo turns a hinge
by ``qpos - qpos0`` (``qpos0`` is the joint's ``ref``), so ``qpos0`` stays 0 and a plain ``mj_resetData`` leaves
an attached arm straight up: ``SceneModel.rest_qpos`` (``qpos0`` with every arm at home) is what a reset and a
ground view start from.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from era_common.arms import ARMS, ArmSpec, GrappleSpec

#: Collision bits of an attached arm's geoms (module docstring).
ATTACHED_CONTYPE, ATTACHED_CONAFFINITY = 2, 1
#: The capture weld: as stiff as the tool welds (``build.WELD_SOLIMP``'s impedance); its time constant 10 ms,
#: critically damped. It holds the probe where the capture found it (``sim_server.holder``): no pull.
GRAPPLE_WELD_SOLREF = (0.01, 1.0)
GRAPPLE_WELD_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: The brakes: joint equalities at the stiffest MuJoCo integrates stably (two 2 ms steps), critically damped.
BRAKE_SOLREF = (0.004, 1.0)
BRAKE_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
WRIST_SITE = "wrist_ft"
WRIST_BODY = "wrist_ft"


def assemble(scene_path: Path | str) -> mujoco.MjSpec:
    """The scene at ``scene_path`` with every arm of ``ARMS`` after the first attached (from ``era_arm.xml``
    beside it). The first arm, the tools and the world are the scene's as they are."""
    scene_path = Path(scene_path)
    spec = mujoco.MjSpec.from_file(str(scene_path))
    for arm in ARMS[1:]:
        attach_arm(spec, arm, scene_path.parent / "era_arm.xml")
    return spec


def attach_arm(spec: mujoco.MjSpec, arm: ArmSpec, arm_xml: Path) -> None:
    """Attach one further arm to ``spec`` (module docstring)."""
    child = mujoco.MjSpec.from_file(str(arm_xml))
    for element in [*child.cameras, *child.sensors, *child.keys]:
        child.delete(element)
    frame = spec.worldbody.add_frame(pos=list(arm.base_position_m), quat=list(arm.base_wxyz))
    frame.attach_body(child.body("link1"), arm.prefix, "")
    spec.worldbody.add_site(
        name=arm.mjcf("arm_base"), pos=list(arm.base_position_m), quat=list(arm.base_wxyz), size=[0.02, 0.02, 0.02]
    )
    for geom in spec.geoms:
        if (geom.contype or geom.conaffinity) and _in_arm(geom, arm):
            geom.contype, geom.conaffinity = ATTACHED_CONTYPE, ATTACHED_CONAFFINITY
    if arm.grapple is not None:
        _add_grapple(spec, arm, arm.grapple)
    for joint in arm.mjcf_joint_names:
        spec.add_equality(
            name=arm.mjcf(f"brake_{joint.removeprefix(arm.prefix)}"),
            type=mujoco.mjtEq.mjEQ_JOINT,
            name1=joint,
            active=False,
            solref=list(BRAKE_SOLREF),
            solimp=list(BRAKE_SOLIMP),
            data=np.zeros(12),
        )


def _in_arm(geom, arm: ArmSpec) -> bool:
    """Whether a geom (unnamed ones too) lies on one of ``arm``'s bodies."""
    body = geom.parent
    while body is not None and body.name:
        if body.name.startswith(arm.prefix):
            return True
        body = body.parent
    return False


def _add_grapple(spec: mujoco.MjSpec, arm: ArmSpec, grapple: GrappleSpec) -> None:
    wrist_body = spec.body(arm.mjcf(WRIST_BODY))
    wrist_site = spec.site(arm.mjcf(WRIST_SITE))
    probe = wrist_body.add_body(name=arm.mjcf(grapple.body), pos=list(wrist_site.pos), quat=list(wrist_site.quat))
    length, radius = grapple.length_m, grapple.radius_m
    # A uniform rod along -x from the flange to the tip: its inertia about its centre.
    ixx = grapple.mass_kg * radius**2 / 2
    iyy = grapple.mass_kg * (3 * radius**2 + length**2) / 12
    probe.mass, probe.ipos, probe.inertia = grapple.mass_kg, [-length / 2, 0, 0], [ixx, iyy, iyy]
    probe.explicitinertial = True
    probe.add_geom(
        name=arm.mjcf("grapple_probe"),
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[radius, 0, 0],
        fromto=[-radius, 0, 0, -(length - radius), 0, 0],
        contype=ATTACHED_CONTYPE,
        conaffinity=ATTACHED_CONAFFINITY,
        group=2,
        density=0,
        rgba=[0.3, 0.32, 0.36, 1],
    )
    probe.add_site(name=arm.mjcf(grapple.tip_site), pos=[-length, 0, 0], size=[0.01, 0.01, 0.01], group=5)
    # The fixture: a knob on the client's +X face, drawn only (visual, no contacts, no mass), its site on its
    # outer face in the capture frame; on the client's own body (no body of its own: the scene's bodies stay
    # the first arm's and the spacecraft's). The client's frame at rest has the world's axes (scene.xml).
    client = spec.body(grapple.fixture_body)
    site_p = np.asarray(grapple.fixture_world_m, float) - np.asarray(client.pos, float)
    client.add_geom(
        name=grapple.fixture_geom,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.04, grapple.standoff_m / 2, 0],
        pos=(site_p - [grapple.standoff_m / 2, 0, 0]).tolist(),
        zaxis=[1, 0, 0],
        contype=0,
        conaffinity=0,
        group=1,
        density=0,
        rgba=[0.35, 0.36, 0.4, 1],
    )
    client.add_site(
        name=grapple.fixture_site,
        pos=site_p.tolist(),
        quat=list(grapple.fixture_world_wxyz),
        size=[0.015, 0.015, 0.015],
        group=5,
    )
    # Body to body (the probe to the client), not site to site: a site weld pulls the two frames together, a body
    # weld holds the relative pose in its data, which the capture sets to the pose it finds (sim_server.holder).
    spec.add_equality(
        name=arm.mjcf(grapple.weld),
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1=arm.mjcf(grapple.body),
        name2=grapple.fixture_body,
        active=False,
        solref=list(GRAPPLE_WELD_SOLREF),
        solimp=list(GRAPPLE_WELD_SOLIMP),
    )


def apply_home(model: mujoco.MjModel) -> None:
    """The ``home`` keyframe's joints of every attached arm at its ``home_rad`` (module docstring)."""
    home_key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    for arm in ARMS[1:]:
        for joint, q in zip(arm.mjcf_joint_names, arm.home_rad, strict=True):
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
            if j < 0:
                continue
            if home_key >= 0:
                model.key_qpos[home_key, model.jnt_qposadr[j]] = q
