"""The blanket resists the blade: a cutting-force model, and its force on the cutter every physics tick.

The cut itself stays geometric (``sim_server.blanket``; the blade-blanket contact is excluded in
``scene.xml``); what the blade feels is this model, applied as an external force at the blade tip.

**Frames and signs.** The model works in blanket coordinates (``era_common.model.Blanket``): ``u``,
``v`` in the blanket plane and ``n`` along its normal, out of the client satellite towards the arm (m,
m/s). The blade tip's *depth* is how far it is below the blanket's outer face, ``thickness / 2 - n``
(0 at the outer face, ``thickness`` at the inner one). The tool frame is D-H frame n (the
``tool_tip`` site): the blade's edge points along ``-x``, its disc lies in the tool's x-z plane and
cuts along ``z`` (``era_common/assets/build.py``), so ``y`` is the disc's normal. Every force here is
the force **the blanket exerts on the blade** (N): it opposes the blade's motion.

**The model** (``cutting_force_uvn``; parameters in ``BlanketMaterial``), only while the tip is inside
the material (``Blanket.inside_material``), zero at rest:

* *cutting resistance* along the cut: the layers above the tip are being cut, ``layers engaged =
  layers x depth / thickness`` (fractional: the force grows smoothly with depth), each at
  ``cut_per_layer_n``, against the tip's velocity in the blanket plane;
* *friction* of the disc's flanks in the kerf, against the same velocity: ``depth / thickness x
  (friction_full_depth_n + friction_full_depth_ns_per_m x speed)``, growing with depth and speed;
* *side force* when the disc is yawed to its travel: the velocity's component across the disc
  (along the disc normal ``y`` projected on the blanket plane) meets the disc's flank, at
  ``side_ratio`` x the cutting resistance, against that component (``sin(yaw)`` of the travel);
* *normal force* while plunging (the tip moving into the material, ``v_n < 0``): ``pierce_n``, along
  ``+n``; nothing while the blade rises or moves in the plane;
* every component times the ``toughness`` where the tip is (``sim_server.blanket_features``: 1 on
  plain blanket, more on a seam or a hard point).

**No stiction singularity.** A resistance against the direction of motion (``-F v/|v|``) is
undefined at rest, and a step there would make the explicit integrator chatter. Each direction's
unit vector is regularized, ``v / sqrt(|v|² + ε²)``: zero at rest, ``v/|v|`` within 1 % above
``7 ε``. ε is chosen so that the force's slope at rest, ``F / ε`` (a damping, N·s/m) is at most
``max_damping_ns_per_m``: the resistance is then a damper no stiffer than the integrator takes at a
2 ms step. The arm's smallest tip inertia at cutting poses is about 1.8 kg (``(J M⁻¹ Jᵀ)⁻¹``); the
force, computed with this tick's velocity, is applied explicitly, so a damper ``c`` decays without
ringing for ``c dt / m < 1`` (900 N·s/m) and is stable below twice that; 600 keeps a third in hand.
For a plain-blanket cut (about 2 N of coefficients at the mid-plane) ε is 3.5 mm/s, under the slowest
cut speed (5 mm/s); on a hard point (tens of N) ε grows, so the point resists like a stiff damper
at slow speeds and at its full force only well above ε (the regularization's price, measured in
``benchmarks/README.md``).

**Where it acts** (``BlanketResistance.apply``, every tick before ``mj_step``): on the ``cutter`` body,
as ``xfrc_applied``: the force at the tip, carried to the body's centre of mass (``xipos``) with its
moment ``(tip - com) x f``. The wrist sensor (between link 6 and the cutter) therefore reads it, as it
would the real blade's load. Its reaction, ``-f`` at the same point, acts on the ``blanket`` body
(``react=True``, the default): the blade pushes the blanket, so the client satellite moves on its
docking latch (``era_common.client``). The model's coordinates are the blanket's own: the tip's place,
its velocity *relative to the blanket* and the disc's axis are taken in rest coordinates
(``ClientBody.to_rest``), so a moving client changes what the blade feels only by how it moves.
``qfrc_applied = Jᵀ f`` would move the arm exactly the same but act on the joints directly, bypassing
the sensor: never use it here. The force is computed from the state MuJoCo computed in the previous step
(one tick, 2 ms, old: the tip's position and orientation as ``CutTask`` reads them) and this tick's
joint velocities, in plain Python floats (as ``era_common.kinematics``): this runs every tick.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import mujoco
import numpy as np

from era_common.model import SceneModel
from sim_server.blanket_features import BlanketFeature, toughness

#: The body the blanket's force acts on (the wrist sensor reads everything that acts on it).
TOOL_BODY = "cutter"


@dataclass(frozen=True)
class BlanketMaterial:
    """The blanket's resistance to the blade: its layup, the force per layer, and the regularization.

    The blanket is 6 mm thick (``scene.xml``; ``Blanket.thickness``). What we chose and why (the order
    of magnitude matters more than the decimals; ``era_common/assets/README.md`` says the same):

    * ``layers = 20``: a typical MLI layup is 10 to 20 reflector layers (aluminized Kapton or Mylar,
      6 to 25 µm) separated by polyester netting, under an outer cover; 20 counts the cover and the
      reflectors of a 6 mm blanket (about 0.3 mm of loft per layer with its netting).
    * ``cut_per_layer_n = 0.1`` N: what it takes to part one layer as the blade advances. DuPont's
      Kapton HN data sheet gives the *propagating* tear strength (Elmendorf, ASTM D1922) as 0.07 N at
      25 µm and 0.21 N at 50 µm: a blade moving along an open cut propagates it, so this is the
      per-layer figure. Thin reflectors (~10 µm) tear at less than 0.07 N, the cover and the netting
      at more: 0.1 N, between the two Kapton figures. Full depth, 2 N; at the cut depth (the
      mid-plane, ``era_common.cut.params.CUT_DEPTH_N_M``), 10 layers, 1 N.
    * ``side_ratio = 1``: a disc dragged across its own plane pushes its flank against the layers it
      has not cut; taken as much again as its edge cuts (a blade square to its travel, the worst,
      feels twice the aligned cut). Chosen here: no data.
    * ``friction_full_depth_n = 0.2`` N, ``friction_full_depth_ns_per_m = 2`` N·s/m: the flanks rubbing
      the kerf, 10 % of the cutting resistance at rest at full depth, doubling by 0.1 m/s (the top cut
      speed). Chosen here: no data for aluminized film on steel at these speeds.
    * ``pierce_n = 1.5`` N: the blade's edge pressed into a layer must start a cut. DuPont's *initial*
      tear strength (Graves, ASTM D1004) is 7.2 N at 25 µm and 16.3 N at 50 µm, but it is measured
      pulling a notched specimen apart; a sharp edge starts a cut with a fraction of that. 1.5 N, a
      fifth of the 25 µm figure, one layer at a time as the tip goes down. Chosen here.
    * ``seam_factor = 2.5``: where blankets are joined they overlap (twice the layers) under Kapton
      tape (50 µm and its adhesive, on both faces): 2.5 times plain blanket.
    * ``hard_point_peak_factor = 50``: a fastener or harness is not cut; at its centre the resistance
      is 50 times the blanket's (about 50 N at rest at the cut depth, over the onboard limit of 40 N).
      At 0.1 m/s the regularization's damper cap halves what the blade meets (26-46 N in the plane,
      median 30, on 50 seeded lines): the 40 N force limit then rarely trips and the wrist's 8 N·m
      torque limit only on some lines, so the anomaly detector is the line of defence that holds
      every time (benchmarks/README.md, bench_force.py (d)).
    * ``max_damping_ns_per_m = 600`` N·s/m, ``min_regularization_mps = 1e-3`` m/s: the regularization
      at rest (module docstring): the force's slope at rest is at most 600 N·s/m, ε never below 1 mm/s.
    """

    layers: int = 20
    cut_per_layer_n: float = 0.1
    side_ratio: float = 1.0
    friction_full_depth_n: float = 0.2
    friction_full_depth_ns_per_m: float = 2.0
    pierce_n: float = 1.5
    seam_factor: float = 2.5
    hard_point_peak_factor: float = 50.0
    max_damping_ns_per_m: float = 600.0
    min_regularization_mps: float = 1e-3

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"'{f.name}' must be a finite number >= 0, got {value!r}")
        if self.seam_factor < 1 or self.hard_point_peak_factor < 1:
            raise ValueError("'seam_factor' and 'hard_point_peak_factor' must be >= 1 (a feature is tougher)")
        if self.max_damping_ns_per_m <= 0 or self.min_regularization_mps <= 0:
            raise ValueError("'max_damping_ns_per_m' and 'min_regularization_mps' must be > 0")


#: The blanket of the packaged scene (the default everywhere the blanket resists).
DEFAULT_MATERIAL = BlanketMaterial()


def regularization_mps(material: BlanketMaterial, force_n: float) -> float:
    """ε (m/s) for a resistance of ``force_n``: its slope at rest ``force_n / ε`` within the damping cap."""
    return max(material.min_regularization_mps, force_n / material.max_damping_ns_per_m)


def cutting_force_uvn(
    material: BlanketMaterial,
    thickness_m: float,
    depth_m: float,
    velocity_uvn_mps: Sequence[float],
    disc_normal_uv: Sequence[float],
    toughness_factor: float = 1.0,
) -> tuple[float, float, float]:
    """The force the blanket exerts on the blade (N), in blanket coordinates (u, v, n): the module's model.

    Args:
        material: the parameters.
        thickness_m: the blanket's full thickness (m).
        depth_m: the tip's depth below the outer face (m, clamped to 0..thickness).
        velocity_uvn_mps: the tip's velocity (u, v, n components, m/s; ``n`` out of the blanket).
        disc_normal_uv: the disc's normal (the tool's ``y`` axis) projected on the blanket plane, (u, v)
            components (any length; none, no side force).
        toughness_factor: the features' factor where the tip is (1: plain blanket).
    """
    grip = min(1.0, max(0.0, depth_m / thickness_m))  # the share of the layers above the tip
    vu, vv, vn = velocity_uvn_mps
    cut_n = grip * material.layers * material.cut_per_layer_n * toughness_factor
    side_n = material.side_ratio * cut_n
    friction_rest_n = grip * material.friction_full_depth_n * toughness_factor
    speed_mps = math.hypot(vu, vv)
    friction_n = friction_rest_n + grip * material.friction_full_depth_ns_per_m * toughness_factor * speed_mps
    eps = regularization_mps(material, cut_n + side_n + friction_rest_n)
    inverse = 1.0 / math.sqrt(speed_mps * speed_mps + eps * eps)
    along = (cut_n + friction_n) * inverse
    fu, fv = -along * vu, -along * vv
    cu, cv = disc_normal_uv
    length = math.hypot(cu, cv)
    if length > 1e-9 and side_n > 0.0:
        cu, cv = cu / length, cv / length
        across = side_n * (vu * cu + vv * cv) * inverse
        fu, fv = fu - across * cu, fv - across * cv
    fn = 0.0
    if vn < 0.0:  # plunging: every layer the tip enters must be pierced, from the outer face down
        pierce_n = material.pierce_n * toughness_factor
        eps_n = regularization_mps(material, pierce_n)
        fn = pierce_n * -vn / math.sqrt(vn * vn + eps_n * eps_n)
    return fu, fv, fn


class BlanketResistance:
    """The blanket's force on the blade, applied to ``data`` every physics tick (``apply``, before ``mj_step``).

    Adds its own wrench to the cutter's ``xfrc_applied`` and takes the previous tick's away, so a force
    someone else puts on the same body (a test's push) stays.

    Args:
        scene: the scene model (the blanket, the ``tool_tip`` site, the ``cutter`` body).
        material: the parameters (``BlanketMaterial``).
        features: seams and hard points (``sim_server.blanket_features``), unknown to the ground.

    Attributes:
        force_world_n: the force applied on the last tick (world, N; zeros outside the material).
        toughness_factor: the features' factor where the tip was on the last tick inside (1 outside).
    """

    def __init__(
        self,
        scene: SceneModel,
        material: BlanketMaterial | None = None,
        features: Sequence[BlanketFeature] = (),
        react: bool = True,
    ):
        #: The blanket at rest: the model's coordinates are rest coordinates (``era_common.client``).
        self.blanket = scene.blanket
        self.client = scene.client
        #: Whether the blade's force is put back, reversed, on the blanket (False: a client that never moves).
        self.react = react
        self._blanket_body = scene.client.blanket_body
        self._jacp_blanket = np.zeros((3, scene.model.nv))
        self.material = material if material is not None else BlanketMaterial()
        self.features = tuple(features)
        self._tip_site = scene.tool_site
        self.body = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, TOOL_BODY)
        #: The body the held cutter is welded to (the flange's): the tip's velocity is the one it carries.
        self._carrier = int(scene.model.site_bodyid[scene.wrist_site])
        self._jacp = np.zeros((3, scene.model.nv))  # the tip's translational Jacobian (world)
        axes = (self.blanket.u, self.blanket.v, self.blanket.normal)
        self._axes = tuple(tuple(np.asarray(a, float).tolist()) for a in axes)
        self._half_thickness_m = self.blanket.thickness / 2
        self.reset()

    def reset(self) -> None:
        """Forget the wrench applied (``mj_resetData`` zeroed ``xfrc_applied``)."""
        self._applied = (0.0,) * 6
        self._reaction = (0.0,) * 6
        self.force_world_n = (0.0, 0.0, 0.0)
        self.toughness_factor = 1.0

    def toughness_at(self, u_m: float, v_m: float) -> float:
        m = self.material
        return toughness(self.features, u_m, v_m, m.seam_factor, m.hard_point_peak_factor)

    def force_uvn(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[float, float, float] | None:
        """The model's force at the tip in ``data``'s last computed state (u, v, n; N); None outside the material."""
        b, client = self.blanket, self.client
        tip_world = data.site_xpos[self._tip_site]
        u, v, n = b.plane_point(client.to_rest(data, tip_world))
        if not b.inside_material_uvn(u, v, n):
            return None
        # The tip's velocity as the flange carries it (the cutter is a body of its own, welded to the flange:
        # era_common.tools). The weld holds it within micrometres; its own velocity would add the 19 g
        # body's tiny motion about the weld, against which the regularized damper (up to 600 N·s/m on 19 g)
        # would chatter: the damper is sized for the arm's ~1.8 kg of tip inertia, as before tools.
        mujoco.mj_jac(model, data, self._jacp, None, tip_world, self._carrier)
        # Relative to the blanket: less the velocity of the blanket's point under the tip (the client moves).
        mujoco.mj_jac(model, data, self._jacp_blanket, None, tip_world, self._blanket_body)
        relative_world = (self._jacp - self._jacp_blanket) @ data.qvel  # this tick's, through last tick's Jacobians
        velocity = b.plane_vector(client.vector_to_rest(data, relative_world))
        r = data.site_xmat[self._tip_site]  # the tool's y axis is column 1
        yu, yv, _ = b.plane_vector(client.vector_to_rest(data, r.reshape(3, 3)[:, 1]))
        self.toughness_factor = self.toughness_at(u, v)
        return cutting_force_uvn(
            self.material, b.thickness, self._half_thickness_m - n, velocity, (yu, yv), self.toughness_factor
        )

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Put this tick's force on the cutter (``xfrc_applied``: force at its centre of mass and the moment
        of the force at the tip about it, world frame), replacing last tick's."""
        uvn = self.force_uvn(model, data)
        if uvn is None:
            if any(self._applied):
                self._write(data, (0.0,) * 6)
                self.force_world_n = (0.0, 0.0, 0.0)
                self.toughness_factor = 1.0
            return
        fu, fv, fn = uvn
        (ux, uy, uz), (vx, vy, vz), (nx, ny, nz) = self._axes
        f_rest = (fu * ux + fv * vx + fn * nx, fu * uy + fv * vy + fn * ny, fu * uz + fv * vz + fn * nz)
        fx, fy, fz = self.client.vector_from_rest(data, f_rest).tolist()  # the blanket's axes where they are now
        px, py, pz = data.site_xpos[self._tip_site].tolist()
        cx, cy, cz = data.xipos[self.body].tolist()
        rx, ry, rz = px - cx, py - cy, pz - cz  # from the centre of mass to the tip
        self._write(data, (fx, fy, fz, ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx))
        self.force_world_n = (fx, fy, fz)

    def _write(self, data: mujoco.MjData, wrench: tuple[float, ...]) -> None:
        """Replace the wrench this object applied on the cutter by ``wrench`` (force, torque; world), and its
        reaction on the blanket (``react``): ``-f`` at the tip, carried to the blanket body's ``xipos``."""
        old = self._applied
        delta = [new - was for new, was in zip(wrench, old, strict=True)]
        data.xfrc_applied[self.body] += delta
        if self.react:
            old_reaction = self._reaction
            fx, fy, fz = wrench[:3]
            if any(wrench):
                px, py, pz = data.site_xpos[self._tip_site].tolist()
                cx, cy, cz = data.xipos[self._blanket_body].tolist()
                rx, ry, rz = px - cx, py - cy, pz - cz
                reaction = (-fx, -fy, -fz, -(ry * fz - rz * fy), -(rz * fx - rx * fz), -(rx * fy - ry * fx))
            else:
                reaction = (0.0,) * 6
            change = [new - was for new, was in zip(reaction, old_reaction, strict=True)]
            data.xfrc_applied[self._blanket_body] += change
            self._reaction = reaction
        self._applied = wrench
