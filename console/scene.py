"""The console's 3D scene: the MJCF scene drawn in viser, with the telemetered arm, its ghost, D-H frames and cuts.

Scene code only, no GUI: the viewer (``console/panels/``) owns the widgets and calls the setters here.
The meshes come from the very MJCF the sim loads (``era_common.model.SceneModel``): every visual
geom (groups 1 and 2; collision group 3 is skipped) is converted to a trimesh and the geoms of each
body are merged into one node. World-fixed bodies (servicer, client, blanket) are sent once; the arm
bodies are posed from forward kinematics of a private ``MjData``, so an update sends only 7 poses.
Every other arm of the registry (the holder) is a ``console.arm_figure.ArmFigure`` (``figures``): its
bodies and its ghost posed the same way, on its own base pose.

Conventions: all positions are in the world frame (= D-H frame 0, z up), metres; quaternions are
``wxyz`` (scalar first), as in MuJoCo and viser; a node pose ``(position, wxyz)`` is ``world_T_body``.
"""

from __future__ import annotations

import copy
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
import viser

from console.arm_figure import ArmFigure
from console.flaps import ShownFlap
from era_common.arms import FIRST_ARM
from era_common.client import pose_matrix
from era_common.kinematics import N_JOINTS, as_joint_angles, frame_transforms
from era_common.model import ARM_BODIES, SceneModel
from era_common.rotations import matrix_to_wxyz
from era_common.tools import DEFAULT_TOOL, TOOL_NAMES

#: Geom groups drawn by the console: 1 = spacecraft, 2 = arm visual meshes (3 = collision, skipped).
VISUAL_GROUPS: tuple[int, ...] = (1, 2)

#: Scene-tree roots of the node families.
SPACECRAFT_ROOT = "/spacecraft"
ARM_ROOT = "/arm"
GHOST_ROOT = "/ghost"
DH_ROOT = "/dh"
CUTS_NODE = "/cuts"
TOOL_PATH_NODE = "/tool_path"
#: ``ConsoleScene.set_ghost_tool``'s "the tool in hand": the ghost carries what the arm carries.
IN_HAND = object()
FLAPS_ROOT = "/flaps"  # the telemetered flaps and the openings under them
GHOST_FLAPS_ROOT = "/ghost_flaps"  # a preview's flaps, where their angles differ from the telemetered ones
COMMAND_MARKER_NODE = "/command_lands"  # where a command in flight will find the blade tip

#: Line points farther than this from the world origin (m) are not drawn: the scene spans a few
#: metres, and beyond about 3e38 m a point is not even a float32 (what the browser draws with).
MAX_DRAWN_DISTANCE_M = 1000.0


@dataclass(frozen=True)
class SceneStyle:
    """How the console draws the overlays (colours are RGB 0-255, lengths in metres)."""

    #: The ghost (commanded, predicted) arm: amber and see-through against the telemetered arm's
    #: white and grey, and inflated along its normals so that where the two coincide (at rest, on
    #: target) the ghost is a shell around the arm, never coplanar with it (no z-fighting).
    ghost_rgb: tuple[int, int, int] = (255, 165, 30)
    ghost_opacity: float = 0.4
    ghost_inflate_m: float = 0.006
    cut_rgb: tuple[int, int, int] = (25, 20, 15)
    cut_thickness_m: float = 0.008
    #: Cut lines are drawn this far outside the blanket's outer surface, so they are not hidden in it.
    cut_lift_m: float = 0.002
    tool_path_rgb: tuple[int, int, int] = (230, 60, 40)
    tool_path_thickness_m: float = 0.006
    #: Where a command in flight lands (console/panels/in_flight.py): red, larger than the blade.
    command_marker_rgb: tuple[int, int, int] = (230, 30, 30)
    command_marker_radius_m: float = 0.06
    dh_axes_length_m: float = 0.35
    dh_axes_radius_m: float = 0.015
    #: A preview's flap (``ConsoleScene.set_ghost_flaps``): the ghost's colour, a little more solid.
    ghost_flap_opacity: float = 0.5


@dataclass(frozen=True)
class CameraView:
    """Initial viewpoint of new clients, world frame (m); ``None`` fields are derived from the scene."""

    position: tuple[float, float, float] | None = None
    look_at: tuple[float, float, float] | None = None
    fov_deg: float = 50.0


#: Where the initial view puts the arm, in normalised device coordinates of a 1366x768 page (x right,
#: y up, -1..1): left of the control panel (x < 967 px) and above the camera panes (y < 465 px), with a margin.
FRAMED_NDC = ((-0.95, 0.36), (-0.12, 0.93))
#: The page aspect the framing is computed for (width / height).
FRAMED_ASPECT = 1366 / 768
#: The side the initial view looks from (world, towards the camera): +x+y and above.
VIEW_FROM = (4.5, 6.5, 3.9)


def project_ndc(points: np.ndarray, position, look_at, fov_v_rad: float, aspect: float) -> np.ndarray:
    """Normalised device coordinates ``(n, 2)`` of world points seen by a z-up pinhole camera at
    ``position`` looking at ``look_at`` (vertical field of view ``fov_v_rad``); points behind it: NaN."""
    position, look_at = np.asarray(position, float), np.asarray(look_at, float)
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = np.asarray(points, float) - position
    depth = rel @ forward
    tan_v = math.tan(fov_v_rad / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = np.column_stack([(rel @ right) / (depth * tan_v * aspect), (rel @ up) / (depth * tan_v)])
    ndc[depth <= 0] = np.nan
    return ndc


def framing_camera(
    points: np.ndarray, view_from, fov_v_rad: float, aspect: float = FRAMED_ASPECT, region=FRAMED_NDC
) -> tuple[np.ndarray, np.ndarray]:
    """``(position, look_at)`` of a camera looking along ``-view_from`` that shows every point inside
    ``region`` (``((x0, x1), (y0, y1))``, normalised device coordinates): as close as that allows."""
    points = np.asarray(points, float)
    direction = np.asarray(view_from, float) / np.linalg.norm(view_from)
    (x0, x1), (y0, y1) = region
    look_at = points.mean(axis=0)
    distance = 2.0 * float(np.linalg.norm(points - look_at, axis=1).max()) / math.tan(fov_v_rad / 2)
    for _ in range(60):  # fixed point: centre the points' box on the region's, then scale it to fit
        position = look_at + distance * direction
        ndc = project_ndc(points, position, look_at, fov_v_rad, aspect)
        lo, hi = ndc.min(axis=0), ndc.max(axis=0)
        fill = max((hi[0] - lo[0]) / (x1 - x0), (hi[1] - lo[1]) / (y1 - y0))
        shift = 0.5 * (lo + hi) - (0.5 * (x0 + x1), 0.5 * (y0 + y1))
        forward = -direction
        right = np.cross(forward, (0.0, 0.0, 1.0))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        tan_v = math.tan(fov_v_rad / 2)
        # Moving the look-at point by +d (image right/up, at its depth) moves the points' images by -d.
        look_at = look_at + distance * tan_v * (shift[0] * aspect * right + shift[1] * up)
        distance *= fill**0.5 if fill > 0 else 1.0
    position = look_at + distance * direction
    ndc = project_ndc(points, position, look_at, fov_v_rad, aspect)
    if not np.all((ndc[:, 0] >= x0) & (ndc[:, 0] <= x1) & (ndc[:, 1] >= y0) & (ndc[:, 1] <= y1)):
        distance *= 1.1  # the fixed point had not quite settled: a little farther always fits
    return look_at + distance * direction, look_at


# --------------------------------------------------------------------------------------------
# MJCF -> trimesh
# --------------------------------------------------------------------------------------------


def geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """RGBA (0-1) of a geom as MuJoCo draws it: its material's colour if it has one, else its own."""
    matid = int(model.geom_matid[geom_id])
    return (model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[geom_id]).astype(float)


def _primitive_mesh(geom_type: int, size: np.ndarray) -> trimesh.Trimesh:
    """Uncoloured mesh of a primitive geom in its own frame (MuJoCo half-sizes)."""
    if geom_type == mujoco.mjtGeom.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * size)
    if geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=48)
    if geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(radius=size[0], height=2.0 * size[1], count=(24, 24))
    if geom_type == mujoco.mjtGeom.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(radius=size[0], subdivisions=3)
    if geom_type == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(radius=1.0, subdivisions=3)
        mesh.apply_scale(size)
        return mesh
    if geom_type == mujoco.mjtGeom.mjGEOM_PLANE:
        # An infinite plane (size 0) is drawn 20 m wide, as MuJoCo's default grid.
        extent = [2.0 * s if s > 0 else 20.0 for s in size[:2]]
        return trimesh.creation.box(extents=(*extent, 0.001))
    valid = "box, cylinder, capsule, sphere, ellipsoid, plane, mesh"
    raise ValueError(f"geom type {mujoco.mjtGeom(geom_type).name} cannot be drawn; supported: {valid}")


def _mesh_asset(model: mujoco.MjModel, mesh_id: int) -> trimesh.Trimesh:
    """A mesh asset as compiled by MuJoCo (vertices in the geom frame)."""
    v0, nv = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    f0, nf = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
    return trimesh.Trimesh(
        vertices=np.array(model.mesh_vert[v0 : v0 + nv], dtype=float),
        faces=np.array(model.mesh_face[f0 : f0 + nf], dtype=np.int64),
        process=False,
    )


def geom_to_trimesh(model: mujoco.MjModel, geom_id: int) -> trimesh.Trimesh:
    """One geom as an uncoloured trimesh in its body's frame (geom_pos/geom_quat applied)."""
    geom_type = int(model.geom_type[geom_id])
    if geom_type == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = _mesh_asset(model, int(model.geom_dataid[geom_id]))
    else:
        mesh = _primitive_mesh(geom_type, model.geom_size[geom_id])
    body_T_geom = np.eye(4)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[geom_id])
    body_T_geom[:3, :3] = rot.reshape(3, 3)
    body_T_geom[:3, 3] = model.geom_pos[geom_id]
    mesh.apply_transform(body_T_geom)
    return mesh


def _split_sharp_edges(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Unshare vertices across sharp edges so box faces and cylinder caps shade flat, curves smooth."""
    return trimesh.graph.smooth_shade(mesh)


def visual_geoms_by_body(model: mujoco.MjModel, groups: Sequence[int] = VISUAL_GROUPS) -> dict[int, list[int]]:
    """``{body id: [geom ids]}`` of the visible geoms in ``groups`` (transparent geoms skipped)."""
    found: dict[int, list[int]] = {}
    for gid in range(model.ngeom):
        if int(model.geom_group[gid]) in groups and geom_rgba(model, gid)[3] > 0:
            found.setdefault(int(model.geom_bodyid[gid]), []).append(gid)
    return found


def body_mesh(model: mujoco.MjModel, geom_ids: Sequence[int]) -> trimesh.Trimesh:
    """The geoms of one body merged into a single mesh in the body frame, coloured per vertex."""
    parts = []
    for gid in geom_ids:
        part = _split_sharp_edges(geom_to_trimesh(model, gid))
        rgba = np.round(np.clip(geom_rgba(model, gid), 0.0, 1.0) * 255).astype(np.uint8)
        part.visual = trimesh.visual.ColorVisuals(part, vertex_colors=np.tile(rgba, (len(part.vertices), 1)))
        parts.append(part)
    merged = parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)
    _ = merged.vertex_normals  # cached normals are exported to the GLB (else the client shades flat)
    return merged


# --------------------------------------------------------------------------------------------
# Forward kinematics of the arm bodies
# --------------------------------------------------------------------------------------------


class ArmPoser:
    """World poses of the arm bodies for given joint positions, from a private ``MjData``.

    Args:
        scene_model: the compiled scene; its joint qpos addresses and arm bodies are used.
    """

    def __init__(self, scene_model: SceneModel):
        self._scene = scene_model
        self._model = scene_model.model
        self._data = mujoco.MjData(self._model)
        self.body_names: tuple[str, ...] = ARM_BODIES
        self.body_ids = np.array([mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_BODY, b) for b in ARM_BODIES])
        mujoco.mj_kinematics(self._model, self._data)
        site = scene_model.base_site
        self.world_T_base = np.eye(4)
        self.world_T_base[:3, :3] = self._data.site_xmat[site].reshape(3, 3)
        self.world_T_base[:3, 3] = self._data.site_xpos[site]

    def body_poses(self, q, tool_in_hand: str | None = DEFAULT_TOOL) -> tuple[np.ndarray, np.ndarray]:
        """``(positions, wxyz)`` of the arm bodies in the world frame, in ``ARM_BODIES`` order: the links at
        ``q`` (rad), ``tool_in_hand`` (None: none) on the flange, every other tool in its slot."""
        q = as_joint_angles(q)
        self._data.qpos[:] = self._model.qpos0  # every tool in its slot, then the one in hand on the flange
        self._scene.set_joint_positions(self._data, q, tool_in_hand)
        mujoco.mj_kinematics(self._model, self._data)
        return self._data.xpos[self.body_ids].copy(), self._data.xquat[self.body_ids].copy()

    def dh_frames(self, q) -> list[np.ndarray]:
        """``world_T_i`` (4x4) of the D-H frames 0..n, from ``era_common.kinematics.frame_transforms``."""
        return [self.world_T_base @ base_T_i for base_T_i in frame_transforms(q)]


@dataclass(frozen=True)
class FlapBox:
    """One box of a flap slot posed in the world: ``dimensions`` (full extents, m), ``position`` (m),
    ``wxyz``, ``rgb`` (0-255) as the model colours it."""

    dimensions: tuple[float, float, float]
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    rgb: tuple[int, int, int]


class FlapPoser:
    """The flaps' boxes and the openings under them in the world, from a private copy of the model whose
    slots ``era_common.flap_slots`` places (the sim's and its renderers' own call) and whose hinges turn
    to the flaps' angles: what the sim's cameras see, box for box.

    Args:
        scene_model: the compiled scene with its flap slots.
    """

    def __init__(self, scene_model: SceneModel):
        self._scene = scene_model
        self._model = copy.copy(scene_model.model)
        self._data = mujoco.MjData(self._model)

    def _box(self, geom: int) -> FlapBox:
        rgba = np.round(np.clip(geom_rgba(self._model, geom), 0.0, 1.0) * 255).astype(int)
        return FlapBox(
            tuple(float(x) for x in 2.0 * self._model.geom_size[geom]),
            tuple(float(x) for x in self._data.geom_xpos[geom]),
            tuple(float(x) for x in matrix_to_wxyz(self._data.geom_xmat[geom].reshape(3, 3))),
            tuple(int(x) for x in rgba[:3]),
        )

    def boxes(self, flaps: Sequence[ShownFlap]) -> dict[int, tuple[FlapBox, FlapBox]]:
        """``{flap id: (its flap box, its opening)}`` for ``flaps`` (ids within the model's slots)."""
        slots = self._scene.flap_slots
        slots.show(self._model, self._scene.blanket, [f.flap for f in flaps])
        self._data.qpos[:] = self._model.qpos0
        for shown in flaps:
            self._data.qpos[slots.slot(shown.flap.id).qpos_adr] = math.radians(shown.angle_deg)
        mujoco.mj_kinematics(self._model, self._data)
        out = {}
        for shown in flaps:
            ids = slots.slot(shown.flap.id)
            out[shown.flap.id] = (self._box(ids.geom), self._box(ids.opening_geom))
        return out


def polylines_to_segments(polylines: Sequence[np.ndarray]) -> np.ndarray:
    """Line segments ``(N, 2, 3)`` joining consecutive points of each ``(k, 3)`` polyline."""
    segments = []
    for line in polylines:
        pts = np.asarray(line, dtype=float).reshape(-1, 3)
        if len(pts) >= 2:
            segments.append(np.stack([pts[:-1], pts[1:]], axis=1))
    return np.concatenate(segments) if segments else np.zeros((0, 2, 3))


def drawable_segments(segments: np.ndarray) -> np.ndarray:
    """The segments whose points are finite and within ``MAX_DRAWN_DISTANCE_M`` of the origin."""
    with np.errstate(over="ignore", invalid="ignore"):
        keep = np.all(np.isfinite(segments), axis=(1, 2)) & np.all(
            np.abs(segments) <= MAX_DRAWN_DISTANCE_M, axis=(1, 2)
        )
    return segments[keep]


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------


class ConsoleScene:
    """The servicing scene in a viser server: spacecraft, telemetered arm, ghost arm, D-H frames, cuts.

    Meshes are sent once, at construction; the setters only move nodes or replace the small line
    nodes, inside ``server.atomic()`` and under a lock, so they may be called from any thread. The
    last joint positions are cached, so a visibility toggle re-renders without a new sample.

    Args:
        server: the viser server (bind it to ``127.0.0.1`` unless asked otherwise).
        scene_model: the compiled scene, the same MJCF the sim loads.
        style: colours and sizes of the overlays.
        camera: initial viewpoint of new clients; by default it frames the arm and the blanket.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        scene_model: SceneModel,
        style: SceneStyle = SceneStyle(),
        camera: CameraView = CameraView(),
    ):
        self.server = server
        self.scene_model = scene_model
        self.style = style
        self._lock = threading.Lock()
        self._poser = ArmPoser(scene_model)
        self._arm_q = scene_model.home_qpos.copy()
        self._ghost_q = scene_model.home_qpos.copy()
        self._ghost_visible = True
        self._tool_in_hand: str | None = DEFAULT_TOOL  # as P/tm/tool says (the console's AlwaysInView)
        self._ghost_tool: object = IN_HAND  # what a preview puts on the ghost's flange (set_ghost_tool)
        self._dh_visible = False
        self._cuts_handle: viser.LineSegmentsHandle | None = None
        self._flap_poser = FlapPoser(scene_model)
        self._flaps: tuple[ShownFlap, ...] = ()
        self.flap_handles: dict[str, viser.BoxHandle] = {}  # node name -> handle (FLAPS_ROOT, GHOST_FLAPS_ROOT)
        self._flap_shapes: dict[str, tuple] = {}  # node name -> (dimensions, rgb, opacity) it was made with
        self._tool_path_handle: viser.LineSegmentsHandle | None = None
        self._marker_handle: viser.IcosphereHandle | None = None
        self._marker_label: viser.LabelHandle | None = None
        self._marker_text = ""

        server.scene.set_up_direction("+z")
        self._set_initial_camera(camera)
        with server.atomic():
            self.static_handles = self._add_static_bodies()
            self.arm_handles, self.ghost_handles = self._add_arm_bodies()
            self.dh_frame_handles = self._add_dh_frames()
        #: The arms other than the first (``console.arm_figure``), by name: each drawn at its home until its
        #: joint states come, its ghost hidden.
        self.figures: dict[str, ArmFigure] = self._add_other_arms()
        self.set_arm(self._arm_q)
        self.set_ghost(self._ghost_q)
        with self._lock:
            self._show_ghost_bodies()

    # ---------------------------------------------------------------- construction

    def arm_extent_points(self) -> np.ndarray:
        """The corners ``(8, 3)`` of the world box around the arm at home and the blanket (each arm geom's
        bounding sphere): what the initial view frames."""
        model, data = self.scene_model.model, mujoco.MjData(self.scene_model.model)
        self.scene_model.set_joint_positions(data, self.scene_model.home_qpos)
        mujoco.mj_kinematics(model, data)
        arm = set(self._poser.body_ids.tolist())
        geoms = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in arm]
        centres, radii = data.geom_xpos[geoms], model.geom_rbound[geoms][:, None]
        blanket = np.asarray(self.scene_model.blanket.center, float)[None, :]
        lo = np.vstack([centres - radii, blanket]).min(axis=0)
        hi = np.vstack([centres + radii, blanket]).max(axis=0)
        return np.array(
            [[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
        )

    def _set_initial_camera(self, camera: CameraView) -> None:
        # The arm at home and the blanket, seen from +x+y and above, framed in the part of a 1366x768 page
        # that the panel and the camera panes leave free (FRAMED_NDC).
        if camera.look_at is None and camera.position is None:
            position, look_at = framing_camera(self.arm_extent_points(), VIEW_FROM, math.radians(camera.fov_deg))
        else:
            blanket_center = self.scene_model.blanket.center
            look_at = np.array(camera.look_at) if camera.look_at else np.array([0.57 * blanket_center[0], 0.0, 0.6])
            position = np.array(camera.position) if camera.position else look_at + np.array(VIEW_FROM)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self.server.initial_camera.fov = float(np.deg2rad(camera.fov_deg))
        self.server.initial_camera.position = tuple(position)
        self.server.initial_camera.look_at = tuple(look_at)

    def _body_name(self, body_id: int) -> str:
        return mujoco.mj_id2name(self.scene_model.model, mujoco.mjtObj.mjOBJ_BODY, body_id) or f"body{body_id}"

    def _add_static_bodies(self) -> dict[str, viser.GlbHandle]:
        model = self.scene_model.model
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        arm_ids = set(self._poser.body_ids.tolist())
        # The other arms (era_common.arms) are ArmFigures of their own (_add_other_arms).
        other_arms = self.scene_model.other_arm_body_ids
        # The flap slots (era_common.flap_slots) are specks in the blanket until a flap forms: not drawn here.
        slots = self.scene_model.flap_slots.slots
        flap_ids, openings = {ids.body for ids in slots}, {ids.opening_geom for ids in slots}
        handles = {}
        #: The client's bodies drawn (the client, its blanket): their world poses at rest (``set_client``).
        self._client_rest: dict[str, np.ndarray] = {}
        for body_id, all_geom_ids in visual_geoms_by_body(model).items():
            geom_ids = [g for g in all_geom_ids if g not in openings]
            if body_id in arm_ids or body_id in flap_ids or body_id in other_arms or not geom_ids:
                continue
            name = self._body_name(body_id)
            # The client satellite and its blanket move on the docking latch (era_common.client): drawn at rest
            # here, moved by set_client.
            moves_with_client = int(model.body_rootid[body_id]) == self.scene_model.client.body
            if int(model.body_weldid[body_id]) != 0 and not moves_with_client:
                raise ValueError(f"body {name!r} moves but is not an arm body {ARM_BODIES}; the console cannot pose it")
            if moves_with_client:
                self._client_rest[name] = pose_matrix(data.xpos[body_id], data.xmat[body_id])
            handles[name] = self.server.scene.add_mesh_trimesh(
                f"{SPACECRAFT_ROOT}/{name}",
                body_mesh(model, geom_ids),
                position=data.xpos[body_id].copy(),
                wxyz=data.xquat[body_id].copy(),
            )
        return handles

    def _add_arm_bodies(self) -> tuple[dict[str, viser.GlbHandle], dict[str, viser.MeshHandle]]:
        model = self.scene_model.model
        geoms = visual_geoms_by_body(model)
        arm, ghost = {}, {}
        for name, body_id in zip(self._poser.body_names, self._poser.body_ids, strict=True):
            if int(body_id) not in geoms:
                continue
            mesh = body_mesh(model, geoms[int(body_id)])
            arm[name] = self.server.scene.add_mesh_trimesh(f"{ARM_ROOT}/{name}", mesh)
            ghost[name] = self.server.scene.add_mesh_simple(
                f"{GHOST_ROOT}/{name}",
                mesh.vertices + self.style.ghost_inflate_m * mesh.vertex_normals,
                mesh.faces,
                color=self.style.ghost_rgb,
                opacity=self.style.ghost_opacity,
                cast_shadow=False,
                receive_shadow=False,
            )
        return arm, ghost

    def _add_other_arms(self) -> dict[str, ArmFigure]:
        model = self.scene_model.model
        geoms = visual_geoms_by_body(model)
        figures = {}
        for name, ids in self.scene_model.arms.items():
            if name == FIRST_ARM:
                continue
            meshes = {b: body_mesh(model, geoms[b]) for b in sorted(ids.body_ids) if b in geoms}
            style = self.style
            figures[name] = ArmFigure(
                self.server, self.scene_model, ids, meshes, style.ghost_rgb, style.ghost_opacity, style.ghost_inflate_m
            )
        return figures

    def _add_dh_frames(self) -> list[viser.FrameHandle]:
        return [
            self.server.scene.add_frame(
                f"{DH_ROOT}/frame{i}",
                axes_length=self.style.dh_axes_length_m,
                axes_radius=self.style.dh_axes_radius_m,
                visible=self._dh_visible,
            )
            for i in range(N_JOINTS + 1)
        ]

    # ---------------------------------------------------------------- state

    @property
    def arm_q(self) -> np.ndarray:
        """Last telemetered joint positions drawn (rad)."""
        with self._lock:
            return self._arm_q.copy()

    @property
    def ghost_q(self) -> np.ndarray:
        """Last commanded joint positions drawn as the ghost (rad)."""
        with self._lock:
            return self._ghost_q.copy()

    @property
    def ghost_visible(self) -> bool:
        """Whether the ghost arm is shown."""
        return self._ghost_visible

    @property
    def dh_frames_visible(self) -> bool:
        """Whether the D-H frames are shown."""
        return self._dh_visible

    # ---------------------------------------------------------------- updates

    def _pose_nodes(self, handles: dict, q: np.ndarray, tool_in_hand: str | None) -> None:
        positions, quats = self._poser.body_poses(q, tool_in_hand)
        for name, position, wxyz in zip(self._poser.body_names, positions, quats, strict=True):
            if name in handles:
                handles[name].position = position
                handles[name].wxyz = wxyz

    def _pose_dh_frames(self) -> None:
        for handle, world_T_i in zip(self.dh_frame_handles, self._poser.dh_frames(self._arm_q), strict=True):
            handle.position = world_T_i[:3, 3]
            handle.wxyz = matrix_to_wxyz(world_T_i[:3, :3])

    def set_arm(self, q) -> None:
        """Pose the telemetered arm (and its D-H frames, when shown) at joint positions ``q`` (rad)."""
        q = as_joint_angles(q)
        with self._lock, self.server.atomic():
            self._arm_q = q.copy()
            self._pose_nodes(self.arm_handles, q, self._tool_in_hand)
            if self._dh_visible:
                self._pose_dh_frames()

    def set_ghost(self, q) -> None:
        """Pose the translucent ghost arm at the commanded joint positions ``q`` (rad)."""
        q = as_joint_angles(q)
        with self._lock, self.server.atomic():
            self._ghost_q = q.copy()
            self._pose_nodes(self.ghost_handles, q, self.ghost_tool)

    def set_ghost_visible(self, visible: bool) -> None:
        """Show or hide the ghost arm (it keeps following ``set_ghost`` while hidden)."""
        with self._lock, self.server.atomic():
            self._ghost_visible = bool(visible)
            self._show_ghost_bodies()

    def _show_ghost_bodies(self) -> None:
        """The ghost's links and the tool in hand only (a stowed tool has no ghost: it does not move)."""
        for name, handle in self.ghost_handles.items():
            shown = self._ghost_visible and (name not in TOOL_NAMES or name == self.ghost_tool)
            if handle.visible != shown:
                handle.visible = shown

    @property
    def tool_in_hand(self) -> str | None:
        return self._tool_in_hand

    @property
    def ghost_tool(self) -> str | None:
        """The tool the ghost carries: the tool in hand, unless a preview put another on it."""
        return self._tool_in_hand if self._ghost_tool is IN_HAND else self._ghost_tool

    def set_ghost_tool(self, tool) -> None:
        """Draw ``tool`` (a tool's name, None: none) on the ghost's flange whatever the arm holds (a
        preview of a tool change); ``IN_HAND``: the ghost carries the arm's tool in hand again."""
        with self._lock, self.server.atomic():
            if tool is self._ghost_tool or tool == self._ghost_tool:
                return
            self._ghost_tool = tool
            self._pose_nodes(self.ghost_handles, self._ghost_q, self.ghost_tool)
            self._show_ghost_bodies()

    def set_tool_in_hand(self, tool: str | None) -> None:
        """Draw ``tool`` (a tool's name, None: none) on the flange of the arm and its ghost, the others in
        their slots (``P/tm/tool`` ``in_hand``)."""
        with self._lock, self.server.atomic():
            if tool == self._tool_in_hand:
                return
            self._tool_in_hand = tool
            self._pose_nodes(self.arm_handles, self._arm_q, self._tool_in_hand)
            self._pose_nodes(self.ghost_handles, self._ghost_q, self.ghost_tool)
            self._show_ghost_bodies()

    def set_dh_frames_visible(self, visible: bool) -> None:
        """Show or hide the D-H frames 0..n of the telemetered arm, as small axes (x red, y green, z blue)."""
        with self._lock, self.server.atomic():
            self._dh_visible = bool(visible)
            if visible:
                self._pose_dh_frames()
            for handle in self.dh_frame_handles:
                handle.visible = bool(visible)

    def _lift_onto_blanket(self, segments: np.ndarray) -> np.ndarray:
        """Move points onto the blanket's outer surface plus ``cut_lift_m`` (world frame)."""
        blanket = self.scene_model.blanket
        uvn = blanket.to_plane(segments)
        uvn[..., 2] = blanket.thickness / 2 + self.style.cut_lift_m
        return blanket.from_plane(uvn)

    def _draw_lines(self, handle, name: str, segments: np.ndarray, rgb, thickness_m: float):
        """Create, update or hide one line-segments node; returns its handle (or None if never drawn)."""
        if len(segments) == 0:
            if handle is not None:
                handle.visible = False
            return handle
        if handle is None:
            return self.server.scene.add_line_segments(name, segments, rgb, thickness=thickness_m)
        handle.points = segments.astype(np.float32)
        handle.visible = True
        return handle

    def set_client(self, world_T_client) -> None:
        """Pose the client satellite and its blanket (drawn at rest until then) at ``world_T_client`` (4x4,
        world: ``P/tm/joint_states.client``)."""
        moved = self.scene_model.client.moved_from_rest(world_T_client)
        with self._lock, self.server.atomic():
            for name, world_T_rest in self._client_rest.items():
                world_T_body = moved @ world_T_rest
                self.static_handles[name].position = world_T_body[:3, 3]
                self.static_handles[name].wxyz = matrix_to_wxyz(world_T_body[:3, :3])

    def set_cuts(self, polylines: Sequence[np.ndarray]) -> None:
        """Draw the blanket cuts: ``(k, 3)`` world-frame polylines, shown just outside the blanket surface.

        Each point is projected along the blanket normal onto the outer surface plus ``cut_lift_m``;
        an empty list hides the cuts. Segments with a point that is not finite or is more than
        ``MAX_DRAWN_DISTANCE_M`` away (odd telemetry) are left out.
        """
        segments = drawable_segments(polylines_to_segments(polylines))
        if len(segments):
            segments = drawable_segments(self._lift_onto_blanket(segments))
        with self._lock, self.server.atomic():
            self._cuts_handle = self._draw_lines(
                self._cuts_handle, CUTS_NODE, segments, self.style.cut_rgb, self.style.cut_thickness_m
            )

    @property
    def flaps(self) -> tuple[ShownFlap, ...]:
        """The telemetered flaps drawn (``set_flaps``)."""
        return self._flaps

    def _draw_box(self, name: str, box: FlapBox, opacity: float | None) -> None:
        """Create a box node, or move it; re-made when its size or colour changed (a new flap in the slot)."""
        shape = (box.dimensions, box.rgb, opacity)
        handle = self.flap_handles.get(name)
        if handle is None or self._flap_shapes.get(name) != shape:
            self.flap_handles[name] = self.server.scene.add_box(
                name,
                color=box.rgb,
                dimensions=box.dimensions,
                opacity=opacity,
                cast_shadow=False,
                receive_shadow=opacity is None,
                wxyz=box.wxyz,
                position=box.position,
            )
            self._flap_shapes[name] = shape
            return
        if not np.allclose(handle.position, box.position, atol=1e-5):
            handle.position = box.position
        if not np.allclose(handle.wxyz, box.wxyz, atol=1e-6):
            handle.wxyz = box.wxyz
        if not handle.visible:
            handle.visible = True

    def _hide_boxes(self, root: str, keep: set[str]) -> None:
        for name, handle in self.flap_handles.items():
            if name.startswith(root + "/") and name not in keep and handle.visible:
                handle.visible = False

    def set_flaps(self, flaps: Sequence[ShownFlap]) -> None:
        """Draw the telemetered flaps (``console.flaps.telemetered_flaps``: ids within the model's slots),
        each turned to its angle about its hinge, and the dark opening under each; the others hidden."""
        flaps = tuple(flaps)
        with self._lock, self.server.atomic():
            if flaps == self._flaps:
                return
            self._flaps = flaps
            keep = set()
            for flap_id, (flap_box, opening) in self._flap_poser.boxes(flaps).items():
                for name, box in ((f"flap{flap_id}", flap_box), (f"opening{flap_id}", opening)):
                    name = f"{FLAPS_ROOT}/{name}"
                    self._draw_box(name, box, None)
                    keep.add(name)
            self._hide_boxes(FLAPS_ROOT, keep)

    def set_ghost_flaps(self, flaps: Sequence[ShownFlap] | None) -> None:
        """Draw a preview's flaps in the ghost's colour where their angle differs from the telemetered
        flap's by more than a tenth of a degree (a fold played on the ghost); None or () hides them."""
        drawn = {f.flap.id: f.angle_deg for f in self._flaps}
        shown = [f for f in flaps or () if abs(f.angle_deg - drawn.get(f.flap.id, math.inf)) > 0.1]
        with self._lock, self.server.atomic():
            keep = set()
            for flap_id, (flap_box, _opening) in self._flap_poser.boxes(shown).items():
                name = f"{GHOST_FLAPS_ROOT}/flap{flap_id}"
                ghost = FlapBox(flap_box.dimensions, flap_box.position, flap_box.wxyz, self.style.ghost_rgb)
                self._draw_box(name, ghost, self.style.ghost_flap_opacity)
                keep.add(name)
            self._hide_boxes(GHOST_FLAPS_ROOT, keep)

    def set_tool_path(self, points: np.ndarray | None) -> None:
        """Draw the blade-tip path, a ``(k, 3)`` world-frame polyline, as is; ``None`` or ``k < 2`` hides it."""
        segments = drawable_segments(polylines_to_segments([] if points is None else [points]))
        with self._lock, self.server.atomic():
            self._tool_path_handle = self._draw_lines(
                self._tool_path_handle,
                TOOL_PATH_NODE,
                segments,
                self.style.tool_path_rgb,
                self.style.tool_path_thickness_m,
            )

    @property
    def cuts_handle(self) -> viser.LineSegmentsHandle | None:
        """The cut-lines node, once ``set_cuts`` drew something."""
        return self._cuts_handle

    @property
    def tool_path_handle(self) -> viser.LineSegmentsHandle | None:
        """The tool-path node, once ``set_tool_path`` drew something."""
        return self._tool_path_handle

    def set_command_marker(self, position_m: Sequence[float] | None, label: str = "") -> None:
        """Mark where the blade tip will be when a command in flight lands (world frame, m): a red
        sphere (``COMMAND_MARKER_NODE``) and ``label`` beside it; ``None`` removes both."""
        with self._lock, self.server.atomic():
            if position_m is None:
                for handle in (self._marker_label, self._marker_handle):  # the child first
                    if handle is not None:
                        handle.remove()
                self._marker_handle = self._marker_label = None
                self._marker_text = ""
                return
            position = np.round(np.asarray(position_m, dtype=float), 4)  # 0.1 mm: no update for noise
            if self._marker_handle is None:
                self._marker_handle = self.server.scene.add_icosphere(
                    COMMAND_MARKER_NODE,
                    radius=self.style.command_marker_radius_m,
                    color=self.style.command_marker_rgb,
                    opacity=0.75,
                    cast_shadow=False,
                    receive_shadow=False,
                    position=position,
                )
            elif not np.array_equal(self._marker_handle.position, position):
                self._marker_handle.position = position
            if self._marker_label is None or label != self._marker_text:
                if self._marker_label is not None:
                    self._marker_label.remove()
                self._marker_label = self.server.scene.add_label(
                    f"{COMMAND_MARKER_NODE}/label", label, position=(0.0, 0.0, 2 * self.style.command_marker_radius_m)
                )
                self._marker_text = label

    @property
    def command_marker(self) -> viser.IcosphereHandle | None:
        """The marker of where a command in flight lands, while there is one."""
        return self._marker_handle
