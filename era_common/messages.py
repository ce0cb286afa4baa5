"""The telemetry and control-plane payloads of docs/protocol.md as typed messages.

One frozen dataclass per payload (``era_common.codec`` turns each into JSON and a JSON Schema):
the sim server builds what it sends from these, the ground client reads events and camera
attachments into them. Attribute names say frame and unit (``world_p_tool_m``); the wire keeps
the contract's names (``position``). Telecommands are in ``era_common.protocol``, the link
settings in ``era_common.link_settings``; ``python -m era_common.schemas`` writes all schemas.

Units are SI (rad, rad/s, N·m, m, s); positions in the world frame (= D-H frame 0);
quaternions ``wxyz``, scalar first; ``stamp`` Unix wall-clock seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal

from era_common.codec import Bounds, Message, wire
from era_common.kinematics import N_JOINTS
from era_common.link_settings import LinkSettings

#: Largest ``seq``: what a signed 64-bit counter holds.
MAX_SEQ = 2**63 - 1
#: ``stamp`` range (Unix s): 0 up to 10000-01-01, the end of what clocks and ``strftime`` show.
MAX_STAMP_S = 253_402_300_800.0
#: Strings (characters): names (codes, states, levels, operator ids) and free text (messages: long
#: enough for any reason the server gives, a failed thread's exception included).
MAX_NAME_CHARS = 64
MAX_TEXT_CHARS = 16 * 1024
#: Blanket cuts: at most this many polylines and points in all. One 1 m cut is about 500 points
#: (a point every 2 mm), so 20 000 points is 40 m of cut in a blanket about 1 m wide.
MAX_CUTS = 1000
MAX_CUT_POINTS = 20_000
#: The image sides a camera attachment may claim (px).
MAX_IMAGE_SIDE_PX = 8192

Seq = Annotated[int, Bounds(minimum=0, maximum=MAX_SEQ)]
Stamp = Annotated[float, Bounds(minimum=0.0, maximum=MAX_STAMP_S)]
Name = Annotated[str, Bounds(min_length=1, max_length=MAX_NAME_CHARS)]
Text = Annotated[str, Bounds(max_length=MAX_TEXT_CHARS)]
Vector3 = Annotated[tuple[float, ...], Bounds(length=3)]
QuaternionWxyz = Annotated[tuple[float, ...], Bounds(length=4)]
JointVector = Annotated[tuple[float, ...], Bounds(length=N_JOINTS)]
Pixels = Annotated[int, Bounds(minimum=1, maximum=MAX_IMAGE_SIDE_PX)]


@dataclass(frozen=True, kw_only=True)
class Telemetry(Message):
    """What every telemetry sample has: ``seq`` and ``stamp`` (the sim server sets both when it queues it)."""

    #: The key after ``P/tm/``.
    kind: ClassVar[str]

    seq: Seq = wire(doc="counts up from 0 per key and per server run", default=0)
    stamp: Stamp = wire(doc="when the sample was taken onboard (Unix s)", default=0.0)


@dataclass(frozen=True, kw_only=True)
class ToolPose(Message):
    """The blade tip's pose in the world frame."""

    world_p_tool_m: Vector3 = wire("position", "blade tip position, world frame (m)")
    world_q_tool_wxyz: QuaternionWxyz = wire("wxyz", "blade tip orientation: unit quaternion, scalar first")


@dataclass(frozen=True, kw_only=True)
class JointStates(Telemetry):
    """``P/tm/joint_states``: the arm's state when it was sampled onboard (joints in D-H order)."""

    kind: ClassVar[str] = "joint_states"

    sim_time_s: float = wire("sim_time", "simulation time (s)")
    joint_names: Annotated[tuple[Name, ...], Bounds(length=N_JOINTS)] = wire("name", "joint1..joint6, D-H order")
    position_rad: JointVector = wire("position", "joint angles (rad)")
    velocity_rad_s: JointVector = wire("velocity", "joint rates (rad/s)")
    effort_nm: JointVector = wire("effort", "joint torques (N·m)")
    target_rad: JointVector = wire("target", "where the arm is going (rad)")
    tool: ToolPose = wire(doc="blade tip in the world frame")


@dataclass(frozen=True, kw_only=True)
class CameraAttachment(Telemetry):
    """The Zenoh attachment of a ``P/tm/camera/<name>`` frame (the payload is the JPEG itself)."""

    kind: ClassVar[str] = "camera/<name>"

    sim_time_s: float = wire("sim_time", "simulation time of the rendered state (s)")
    width_px: Pixels = wire("width", "image width (px)")
    height_px: Pixels = wire("height", "image height (px)")
    unchanged: bool = wire(
        doc="the same JPEG bytes as this camera's previous frame: nothing it shows changed (stamp is fresh)",
        required=False,
        default=False,
    )
    world_p_camera_m: Vector3 | None = wire(
        "position", "camera position for the state rendered, world frame (m)", required=False
    )
    world_q_camera_wxyz: QuaternionWxyz | None = wire(
        "wxyz",
        "camera orientation, world frame: unit quaternion, scalar first; MuJoCo's camera frame "
        "(it looks along its -z axis, image up is +y, image right +x)",
        required=False,
    )
    fovy_deg: Annotated[float, Bounds(minimum=0.0, maximum=180.0)] | None = wire(
        "fovy_deg", "vertical field of view (deg); the horizontal one follows from width / height", required=False
    )


@dataclass(frozen=True, kw_only=True)
class TaskStatus(Telemetry):
    """``P/tm/task``: the autonomous task's state (the extra fields come while a cut exists)."""

    kind: ClassVar[str] = "task"

    task: Name = wire(doc='the task: "cut"')
    state: Name = wire(doc="idle, approach, cutting, retract, done, aborted, failed")
    progress: float = wire(doc="planned time of the task passed, 0..1")
    cut_length_m: float = wire(doc="cut so far (m)")
    deviation_rms_m: float = wire(doc="lateral deviation from the line in the blanket plane, RMS (m)")
    deviation_max_m: float = wire(doc="lateral deviation from the line in the blanket plane, max (m)")
    message: Text = wire(doc="what happened last, may be empty")
    phase: Name | None = wire(doc="depart, approach, descend, plunge, cutting, retract, abort_stop, …", required=False)
    completion: float | None = wire(doc="fraction of the line cut", required=False)
    line_length_m: float | None = wire(doc="length of the planned line (m)", required=False)
    depth_error_max_m: float | None = wire(doc="largest blade depth error (m)", required=False)
    duration_s: float | None = wire(doc="time since the task started (s)", required=False)
    planned_duration_s: float | None = wire(doc="planned duration of the task (s)", required=False)

    @classmethod
    def idle(cls) -> TaskStatus:
        """No task yet (or since a reset)."""
        zero = {"progress": 0.0, "cut_length_m": 0.0, "deviation_rms_m": 0.0, "deviation_max_m": 0.0}
        return cls(task="cut", state="idle", message="", **zero)


@dataclass(frozen=True, kw_only=True)
class BlanketState(Telemetry):
    """``P/tm/blanket``: every cut so far as polylines, world frame (m)."""

    kind: ClassVar[str] = "blanket"

    cuts_world_m: Annotated[list[list[Vector3]], Bounds(max_items=MAX_CUTS)] = wire(
        "cuts", f"polylines [[[x, y, z], …], …]; at most {MAX_CUT_POINTS} points in all"
    )


@dataclass(frozen=True, kw_only=True)
class EventRef(Message):
    """The telecommand (or control-plane put) an event answers."""

    key: str = wire(doc="the key it came on, as received")
    seq: Seq | None = wire(doc="its seq; null when it had none or it could not be read", default=None)
    operator: Name | None = wire(doc="its sender; null when it had none or it could not be read", default=None)


@dataclass(frozen=True, kw_only=True)
class AuthorityState(Message):
    """Who holds command authority (``P/sim/authority`` get without payload)."""

    holder: Name | None = wire(doc="the operator id, or null when nobody holds it")
    since: Stamp | None = wire(doc="when they took it (Unix s), or null")


@dataclass(frozen=True, kw_only=True)
class AuthorityRequest(Message):
    """A ``P/sim/authority`` get with payload: claim or release command authority."""

    action: Literal["claim", "release"] = wire()
    operator: Name = wire(doc="who claims or releases")
    force: bool | None = wire(doc="claim: take it from its holder (default false)", required=False)


@dataclass(frozen=True, kw_only=True)
class AuthorityReply(AuthorityState):
    """The ``P/sim/authority`` reply to a request: the holder after it, and whether it was granted."""

    granted: bool = wire()
    message: Text = wire(doc="why, or what changed")


EventLevel = Literal["info", "warning", "error"]


@dataclass(frozen=True, kw_only=True)
class Event(Telemetry):
    """``P/tm/events``: one event (codes: accepted, rejected, safety_stop, cut_started, cut_done, …)."""

    kind: ClassVar[str] = "events"

    level: EventLevel = wire()
    code: Name = wire(doc="accepted, rejected, safety_stop, cut_started, cut_done, authority, reset, …")
    message: Text = wire()
    ref: EventRef | None = wire(doc="the telecommand answered, or null", default=None)
    authority: AuthorityState | None = wire(doc="authority events: the new holder", required=False)
    result: dict[str, Any] | None = wire(doc="cut_done: the cut quality figures", required=False)


@dataclass(frozen=True, kw_only=True)
class JointInfo(Message):
    """One joint of ``P/sim/info``: its name and the limits the sim enforces (the model's ranges)."""

    name: Name = wire()
    lower_rad: float = wire("lower", "lower limit (rad)")
    upper_rad: float = wire("upper", "upper limit (rad)")


@dataclass(frozen=True, kw_only=True)
class DHRow(Message):
    """One row of the arm's standard Denavit-Hartenberg table (``era_common.kinematics.DH_TABLE``)."""

    theta_offset_rad: float = wire("theta_offset", "joint angle offset: theta = q + theta_offset (rad)")
    d_m: float = wire("d", "offset along the previous z (m)")
    a_m: float = wire("a", "length along the new x (m)")
    alpha_rad: float = wire("alpha", "twist about the new x (rad)")


@dataclass(frozen=True, kw_only=True)
class CameraInfo(Message):
    """One camera of ``P/sim/info``: what its frames on ``P/tm/camera/<name>`` are."""

    name: Name = wire(doc="the wire name (P/tm/camera/<name>)")
    fovy_deg: Annotated[float, Bounds(minimum=0.0, maximum=180.0)] = wire("fovy", "vertical field of view (deg)")
    width_px: Pixels = wire("width", "image width (px)")
    height_px: Pixels = wire("height", "image height (px)")
    fps: float = wire(doc="the most frames per second it sends")


@dataclass(frozen=True, kw_only=True)
class SimInfo(Message):
    """``P/sim/info``: what the sim server runs (a get's reply).

    A replay (``R/sim/info``) adds ``replay``: ``{"file", "original_prefix"}``.
    """

    version: str = wire(doc="the protocol version (docs/protocol.md)")
    prefix: Name = wire(doc="the key prefix P of every key")
    joints: Annotated[tuple[JointInfo, ...], Bounds(length=N_JOINTS)] = wire(doc="joint1..joint6, D-H order")
    dh: Annotated[tuple[DHRow, ...], Bounds(length=N_JOINTS)] = wire(doc="the D-H table, joint1..joint6")
    cameras: tuple[CameraInfo, ...] = wire(doc="the cameras it publishes; empty when they are off")
    blanket: dict[str, Any] = wire(
        doc="the MLI blanket: center, normal, u, v (world frame; m, unit vectors), size [u, v] (m), thickness (m)"
    )
    link: LinkSettings = wire(doc="the link settings (as P/sim/link)")
    authority: AuthorityState = wire(doc="who holds command authority (as P/sim/authority)")
    state_rate_hz: float = wire("state_rate", "joint states per second it sends (Hz)")
    speed: float = wire(doc="sim time per wall time it is asked to keep (1: real time)")
    real_time_factor: float = wire(doc="sim time per wall time it kept, measured (0 until measured)")
    link_stats: dict[str, Any] = wire(
        doc="per queue (uplink, downlink, camera_downlink): queued, queued_bytes, pushed, dropped_loss, "
        "dropped_overflow"
    )


#: Every telemetry message, by its key after ``P/tm/``.
TELEMETRY: dict[str, type[Telemetry]] = {
    cls.kind: cls for cls in (JointStates, CameraAttachment, TaskStatus, BlanketState, Event)
}
