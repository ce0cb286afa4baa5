"""The arm's cameras, in one table: wire name, MJCF name, label, field of view, mount and pose, default size.

Two mounts: a camera fixed on the end-effector (``tool=None``: body ``link6``, rendered in every frame)
or a camera carried by a tool (``tool="inspector"``: on that tool's body, ``era_common.tools``, rendered
and published only while that tool is in hand). The MJCF builder (``era_common.assets.build``) places
each camera on its mount from this table; the model (``era_common.model``) looks them up by it; the sim
renders and publishes the ones mounted now (``sim_server.cameras``), ``P/sim/info`` lists every one with
its ``tool``, and the console shows a pane per entry (a tool's pane says when its tool is not in hand).
A camera added here (and the model rebuilt) shows up everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

from era_common.kinematics import DH_TABLE

#: Image size every camera renders at unless ``--camera-size`` says otherwise (px).
DEFAULT_WIDTH_PX = 640
DEFAULT_HEIGHT_PX = 480


@dataclass(frozen=True)
class CameraSpec:
    """One camera, on the end-effector (body ``link6``) or on a tool.

    Args:
        name: the wire name (``P/tm/camera/<name>``, ``P/sim/info``).
        mjcf_name: the MJCF ``<camera>`` it renders.
        label: what the console calls it.
        fovy_deg: vertical field of view (deg, as MJCF).
        position_m: where it sits in its mount's frame (m): the link-6 frame, or the tool's mount frame
            (``era_common.tools``: origin on the interface plate, the axes of D-H frame n).
        look_at_m: the point it looks at, in the same frame (m).
        up_hint: a direction (same frame) the image's up leans towards.
        tool: None for a camera fixed on link 6; else the tool (``era_common.tools``) that carries it,
            whose camera is rendered only while that tool is in hand.
    """

    name: str
    mjcf_name: str
    label: str
    fovy_deg: float
    position_m: tuple[float, float, float]
    look_at_m: tuple[float, float, float]
    up_hint: tuple[float, float, float]
    tool: str | None = None

    def mounted(self, in_hand: str | None) -> bool:
        """Whether it is on the arm with ``in_hand`` (a tool's name, None: none) on the flange."""
        return self.tool is None or self.tool == in_hand


#: The cameras, in the order the sim renders them and the console shows them. Placement of the fixed
#: two after the seed's Fig. 5.2 (exact poses not given there): on opposite sides of the end-effector,
#: 0.2 m off its axis; ``tool`` looks at the blade, ``base`` back at the servicing satellite. The
#: inspection camera tool's (after RRM's VIPIR borescope) sits in its camera head, 0.22 m beyond the
#: flange (the tool's tip, ``era_common.tools``), looking straight along the tool axis (image up z_n),
#: at 50 degrees: held square to the blanket 0.25 m off it (as near as the seed's limits let the
#: flange come), it frames about 0.31 m x 0.23 m, a cut flap's outline and its opening close up.
CAMERAS: tuple[CameraSpec, ...] = (
    CameraSpec(
        "tool", "tool_cam", "tool camera", 60.0, (-0.66, 0.09, 0.19), (DH_TABLE[5].a_m - 0.05, 0.0, 0.0), (1, 0, 0)
    ),
    CameraSpec("base", "base_cam", "base camera", 70.0, (-0.42, -0.09, -0.19), (2.0, 0.0, -0.6), (0, 0, -1)),
    CameraSpec(
        "inspector", "inspector_cam", "inspection camera", 50.0, (-0.22, 0.0, 0.0), (-0.52, 0.0, 0.0), (0, 0, 1),
        tool="inspector",
    ),
)

#: Wire names of the cameras, in order.
CAMERA_NAMES: tuple[str, ...] = tuple(c.name for c in CAMERAS)
#: Wire names of the cameras fixed on link 6 (rendered in every frame), in order.
FIXED_CAMERA_NAMES: tuple[str, ...] = tuple(c.name for c in CAMERAS if c.tool is None)


def mounted_names(cameras, in_hand: str | None) -> tuple[str, ...]:
    """The wire names of those of ``cameras`` (``CameraSpec``s) on the arm with ``in_hand`` held, in order."""
    return tuple(c.name for c in cameras if c.mounted(in_hand))


def not_in_hand_words(camera: CameraSpec) -> str:
    """What a pane of a tool's camera says while that tool is not in hand."""
    return f"the {camera.label} is on the {camera.tool} tool: not in hand"
