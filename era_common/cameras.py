"""The arm's cameras, in one table: wire name, MJCF name, label, field of view and pose, default size.

The MJCF builder (``era_common.assets.build``) places each camera on the end-effector from this
table; the model (``era_common.model``) looks them up by it; the sim renders and publishes every
one (``sim_server.cameras``, ``P/sim/info``) and the console shows a pane per entry. A camera
added here (and the model rebuilt) shows up everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

from era_common.kinematics import DH_TABLE

#: Image size every camera renders at unless ``--camera-size`` says otherwise (px).
DEFAULT_WIDTH_PX = 640
DEFAULT_HEIGHT_PX = 480


@dataclass(frozen=True)
class CameraSpec:
    """One camera on the end-effector (body ``link6``).

    Args:
        name: the wire name (``P/tm/camera/<name>``, ``P/sim/info``).
        mjcf_name: the MJCF ``<camera>`` it renders.
        label: what the console calls it.
        fovy_deg: vertical field of view (deg, as MJCF).
        position_m: where it sits in the link-6 frame (m).
        look_at_m: the point it looks at, link-6 frame (m).
        up_hint: a direction (link-6 frame) the image's up leans towards.
    """

    name: str
    mjcf_name: str
    label: str
    fovy_deg: float
    position_m: tuple[float, float, float]
    look_at_m: tuple[float, float, float]
    up_hint: tuple[float, float, float]


#: The cameras, in the order the sim renders them and the console shows them. Placement after the
#: seed's Fig. 5.2 (exact poses not given there): on opposite sides of the end-effector, 0.2 m off
#: its axis; ``tool`` looks at the blade, ``base`` back at the servicing satellite.
CAMERAS: tuple[CameraSpec, ...] = (
    CameraSpec(
        "tool", "tool_cam", "tool camera", 60.0, (-0.66, 0.09, 0.19), (DH_TABLE[5].a_m - 0.05, 0.0, 0.0), (1, 0, 0)
    ),
    CameraSpec("base", "base_cam", "base camera", 70.0, (-0.42, -0.09, -0.19), (2.0, 0.0, -0.6), (0, 0, -1)),
)

#: Not here: the inspection camera tool's own camera (``inspector_cam``, ``era_common.tools``). This table
#: is of cameras fixed on link 6 (the builder writes each there) that the sim renders and publishes in
#: every frame; the inspector's rides on a tool that is in hand only some of the time. Adding it means a
#: mount field in ``CameraSpec`` (the builder, the model), a camera the sim renders and ``P/sim/info``
#: lists only while the inspector is held, and a console pane that comes and goes: not cheap, left for
#: the issue that uses the inspector (a third 640x480 render costs 9-14 ms a frame here).

#: Wire names of the cameras, in order.
CAMERA_NAMES: tuple[str, ...] = tuple(c.name for c in CAMERAS)
