"""The telemetry (``P/tm/**``): typed messages, and the checks a receiver runs before it stores a sample.

One frozen dataclass per payload of docs/protocol.md (``era_common.wire.codec`` turns each into
JSON and a JSON Schema): the sim server builds what it sends from these. Attribute names say frame
and unit (``world_p_tool_m``); the wire keeps the contract's names (``position``).

The sim server is not the only program that may put on ``P/tm/**``: anyone on the Zenoh network
can. Receivers (the ground client, the recorder, through the client the ROS bridge) therefore store
a sample only when it fits its message: ``parse_json_sample`` decodes a UTF-8 JSON object (NaN and
Infinity literals are not JSON and are refused, a payload over its kind's cap is refused unread)
and checks it with the one validator (``era_common.wire.validate``) against the message's types:
each field of the right type and length, numbers finite, strings and lists within their caps.
Anything else raises ``BadSample`` with a short reason that quotes none of the sender's data
unescaped (it is shown in the console). What a type cannot say is checked beside the message
(``wire_checks``: a unit quaternion, a total of points, an authority event's holder), and for
camera frames in ``check_camera_frame`` (the camera name, the JPEG's markers). Odd values otherwise
pass (a joint far beyond its limits, a cut far off the blanket, a progress of 1e300): the console
copes with them.

Units are SI (rad, rad/s, N·m, m, s); positions in the world frame (= D-H frame 0); quaternions
``wxyz``, scalar first; ``stamp`` Unix wall-clock seconds.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Annotated, Any, ClassVar, Literal

from era_common.kinematics import N_JOINTS
from era_common.wire.codec import Bounds, Message, Noun, wire, wire_fields
from era_common.wire.common import (
    UNIT_QUATERNION_TOL,
    HoldId,
    JointVector,
    Name,
    Pixels,
    QuaternionWxyz,
    Seq,
    Stamp,
    Text,
    Vector3,
)
from era_common.wire.control import AuthorityState
from era_common.wire.validate import Invalid, Reasons, check, shown
from era_common.wire.validate import decode_json_object as json_object

#: Blanket cuts: at most this many polylines and points in all. One 1 m cut is about 500 points
#: (a point every 2 mm), so 20 000 points is 40 m of cut in a blanket about 1 m wide.
MAX_CUTS = 1000
MAX_CUT_POINTS = 20_000
#: Longest JSON payload accepted per kind (bytes); longer ones are refused unparsed.
MAX_JOINT_STATES_BYTES = 16 * 1024
MAX_TASK_BYTES = 16 * 1024
MAX_EVENT_BYTES = 64 * 1024
MAX_BLANKET_BYTES = 2 * 1024 * 1024
MAX_WRENCH_BYTES = 4 * 1024
MAX_TOOL_BYTES = 4 * 1024
MAX_GRAPPLE_BYTES = 4 * 1024
#: Camera frames: the JPEG bytes and the attachment (the image sides' cap is the message's).
MAX_JPEG_BYTES = 8 * 1024 * 1024
MAX_ATTACHMENT_BYTES = 1024
#: Camera names: what a key chunk and the console's labels hold safely.
CAMERA_NAME = re.compile(r"[A-Za-z0-9_.-]{1,32}")

JPEG_SOI = b"\xff\xd8\xff"  # start of image, then the first marker's 0xFF
JPEG_EOI = b"\xff\xd9"  # end of image


# --------------------------------------------------------------------------------------------
# The messages
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Telemetry(Message):
    """What every telemetry sample has: ``seq`` and ``stamp`` (the sim server sets both when it queues it)."""

    #: The key after ``P/tm/``.
    kind: ClassVar[str]
    #: Longest JSON payload a receiver accepts (bytes); longer ones are refused unparsed.
    max_bytes: ClassVar[int] = 16 * 1024

    seq: Seq = wire(doc="counts up from 0 per key and per server run", default=0)
    stamp: Stamp = wire(doc="when the sample was taken onboard (Unix s)", default=0.0)


@dataclass(frozen=True, kw_only=True)
class ToolPose(Message):
    """The blade tip's pose in the world frame."""

    world_p_tool_m: Vector3 = wire("position", "blade tip position, world frame (m)")
    world_q_tool_wxyz: QuaternionWxyz = wire("wxyz", "blade tip orientation: unit quaternion, scalar first")

    @staticmethod
    def wire_checks(obj: dict, path: str) -> str | None:
        """What the type cannot say: ``wxyz`` is a unit quaternion (to ``UNIT_QUATERNION_TOL``)."""
        norm = math.hypot(*(float(v) for v in obj["wxyz"]))  # no overflow: 1e200 is not a unit norm either
        if abs(norm - 1.0) > UNIT_QUATERNION_TOL:
            return f"'{path}.wxyz' must be a unit quaternion, its norm is {norm:.4g}"
        return None


@dataclass(frozen=True, kw_only=True)
class ClientPose(Message):
    """The client satellite's body frame in the world frame (``era_common.client``): it moves on its docking
    latch, and its blanket with it. ``P/sim/info``'s ``client`` is the same frame at rest."""

    world_p_client_m: Vector3 = wire("position", "client body frame origin, world frame (m)")
    world_q_client_wxyz: QuaternionWxyz = wire("wxyz", "client body orientation: unit quaternion, scalar first")

    wire_checks = ToolPose.wire_checks


@dataclass(frozen=True, kw_only=True)
class JointStates(Telemetry):
    """``P/tm/joint_states``: the arm's state when it was sampled onboard (joints in D-H order)."""

    kind: ClassVar[str] = "joint_states"
    max_bytes: ClassVar[int] = MAX_JOINT_STATES_BYTES

    sim_time_s: float = wire("sim_time", "simulation time (s)")
    joint_names: Annotated[tuple[Name, ...], Bounds(length=N_JOINTS), Noun("joint names")] = wire(
        "name", "joint1..joint6, D-H order"
    )
    position_rad: JointVector = wire("position", "joint angles (rad)")
    velocity_rad_s: JointVector = wire("velocity", "joint rates (rad/s)")
    effort_nm: JointVector = wire("effort", "joint torques (N·m)")
    target_rad: JointVector = wire("target", "where the arm is going (rad)")
    tool: ToolPose = wire(doc="the tip of the tool in hand (the blade tip: the cutter) in the world frame")
    client: ClientPose | None = wire(
        doc="the client satellite's pose in the world frame, sampled with the joints: the blanket is where this "
        "pose puts P/sim/info's blanket (given at the client's rest pose, P/sim/info.client); absent from "
        "servers before the client moved",
        required=False,
    )


@dataclass(frozen=True, kw_only=True)
class CameraAttachment(Telemetry):
    """The Zenoh attachment of a ``P/tm/camera/<name>`` frame (the payload is the JPEG itself)."""

    kind: ClassVar[str] = "camera/<name>"
    max_bytes: ClassVar[int] = MAX_ATTACHMENT_BYTES  # the JPEG's cap is MAX_JPEG_BYTES

    sim_time_s: float = wire("sim_time", "simulation time of the rendered state (s)", optional_on_read=True)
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
class WrenchReading(Message):
    """A wrench measured at one instant (an event's ``wrench``): as ``P/tm/wrench``'s fields, same convention."""

    frame: Name = wire(doc="the frame force and torque are given in")
    force_n: Vector3 = wire("force", "force the arm side exerts on the tool, in frame (N)")
    torque_nm: Vector3 = wire("torque", "torque the arm side exerts on the tool about frame's origin, in frame (N·m)")


#: The band of the cut's force (N): [low, high]; low 0 when the band has no low side.
ForceBand2 = Annotated[tuple[float, ...], Bounds(length=2)]


@dataclass(frozen=True, kw_only=True)
class Hold(Message):
    """A hold: the arm waits for the ground (the ``cut_hold`` and ``procedure_hold`` events' ``hold``,
    ``P/tm/task``'s and ``P/tm/procedure``'s). A cut's force hold adds where and what was felt."""

    hold: HoldId = wire(doc="the hold's id: the answer (resume, go, skip) names it")
    reason: Name = wire(
        doc="force_high (a hard point, a seam much tougher than expected), force_low (no material under the blade), "
        "gate, step_failed, stop, …"
    )
    message: Text = wire(doc="what happened, where, and what the arm proposes")
    proposal: Name = wire(doc="what the arm proposes: abort, resume (a cut); go, skip, abort (a procedure)")
    since: Stamp = wire(doc="onboard Unix time when the hold began (s)")
    along_m: float | None = wire("along", "a cut's: the blade tip's distance along the line (m)", required=False)
    force_n: float | None = wire("force", "a cut's: the measured force in the blanket plane (N)", required=False)
    expected_n: float | None = wire("expected", "a cut's: the force the detector expected (N)", required=False)
    band_n: ForceBand2 | None = wire("band", "a cut's: the band it left [low, high] (N)", required=False)
    wrench: WrenchReading | None = wire(doc="a cut's: the measured wrench on the tick it held", required=False)


@dataclass(frozen=True, kw_only=True)
class TaskStatus(Telemetry):
    """``P/tm/task``: the autonomous task's state (the extra fields come while a cut exists)."""

    kind: ClassVar[str] = "task"
    max_bytes: ClassVar[int] = MAX_TASK_BYTES

    task: Name = wire(doc='the task: "cut" or "tool_change"')
    state: Name = wire(doc="idle, approach, cutting, retract, held, done, aborted, failed (a tool change: changing, …)")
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
    hold: Hold | None = wire(doc="state held: the hold the task waits on", required=False)
    cut_force_n: float | None = wire(
        "cut_force", "cutting: the measured cutting force in the blanket plane (N)", required=False
    )
    cut_force_expected_n: float | None = wire(
        "cut_force_expected", "cutting: the detector's expected force (N)", required=False
    )
    cut_force_band_n: ForceBand2 | None = wire(
        "cut_force_band", "cutting: the detector's band [low, high] (N); widest while it learns", required=False
    )

    @classmethod
    def idle(cls) -> TaskStatus:
        """No task yet (or since a reset)."""
        zero = {"progress": 0.0, "cut_length_m": 0.0, "deviation_rms_m": 0.0, "deviation_max_m": 0.0}
        return cls(task="cut", state="idle", message="", **zero)


#: A procedure's steps on the wire: at most this many (``era_common.wire.procedure.MAX_STEPS``).
MAX_PROCEDURE_STEPS = 32
MAX_PROCEDURE_BYTES = 32 * 1024


@dataclass(frozen=True, kw_only=True)
class StepStatus(Message):
    """One step of ``P/tm/procedure``: its kind, a few words, its state and times."""

    kind: Name = wire(doc="cut, move, wait, tool_change, fold")
    what: Text = wire(doc="a few words: 'cut 0.350 m at 0.1 m/s', 'move (line)'")
    state: Name = wire(doc="pending, held, planning, running, done, skipped, failed, aborted")
    gated: bool = wire(doc="the arm holds before it (the sender's gate, a wait, or the autonomy level)")
    planned_s: float = wire(doc="its planned duration from the check at load or start (s)")
    actual_s: float | None = wire(doc="how long it has run (s); null before it starts", required=False)


@dataclass(frozen=True, kw_only=True)
class ProcedureStatus(Telemetry):
    """``P/tm/procedure``: the servicing procedure loaded or running (on change and at 1 Hz)."""

    kind: ClassVar[str] = "procedure"
    max_bytes: ClassVar[int] = MAX_PROCEDURE_BYTES

    name: Name | None = wire(doc="the procedure's name; null when none is loaded")
    state: Name = wire(doc="none, loaded, running, held, done, aborted, failed")
    autonomy: Name | None = wire(doc="step, contact or anomaly; null when none is loaded")
    step: int | None = wire(doc="the index of the step running or held before (from 0); null when none")
    steps: Annotated[list[StepStatus], Bounds(max_items=MAX_PROCEDURE_STEPS)] = wire(doc="every step, in order")
    hold: Hold | None = wire(doc="state held: what it waits for", required=False)
    message: Text = wire(doc="what happened last")

    @classmethod
    def none(cls) -> ProcedureStatus:
        """No procedure loaded (at start and after a reset)."""
        return cls(name=None, state="none", autonomy=None, step=None, steps=[], message="")


Point2 = Annotated[tuple[float, ...], Bounds(length=2)]
#: Flaps listed at most (the sim's slots are fewer: ``era_common.flap_slots.FLAP_SLOTS``).
MAX_FLAPS = 16


@dataclass(frozen=True, kw_only=True)
class FlapState(Message):
    """A flap the cuts freed (``era_common.flaps``), in blanket coordinates (m, ``(u, v)`` from its centre)."""

    id: Annotated[int, Bounds(minimum=0, maximum=MAX_FLAPS)] = wire(doc="its id (P/tc/fold flap), from 0")
    outline: Annotated[list[Point2], Bounds(length=4), Noun("corners")] = wire(
        doc="its corners [[u, v] x 4] (m): the hinge's two, then the free edge's"
    )
    hinge: Annotated[list[Point2], Bounds(length=2), Noun("ends")] = wire(
        doc="the uncut side it folds about [[u, v], [u, v]] (m); a positive angle turns the free edge out "
        "about the direction from the first to the second"
    )
    edge: Annotated[list[Point2], Bounds(length=2), Noun("ends")] = wire(
        doc="its free edge [[u, v], [u, v]] (m): what P/tc/fold edge names", optional_on_read=True
    )
    angle_deg: float = wire(doc="its angle about the hinge (deg): 0 lying in the blanket, 180 flat on it beside")


@dataclass(frozen=True, kw_only=True)
class BlanketState(Telemetry):
    """``P/tm/blanket``: every cut so far as polylines, world frame (m), and the flaps they freed."""

    kind: ClassVar[str] = "blanket"
    max_bytes: ClassVar[int] = MAX_BLANKET_BYTES

    cuts_world_m: Annotated[
        list[Annotated[list[Vector3], Noun("points")]], Bounds(max_items=MAX_CUTS), Noun("polylines")
    ] = wire("cuts", f"polylines [[[x, y, z], …], …]; at most {MAX_CUT_POINTS} points in all")
    flaps: Annotated[list[FlapState], Bounds(max_items=MAX_FLAPS)] = wire(
        doc="the flaps the cuts freed (three sides of a rectangle cut through), in blanket coordinates",
        default=(),
        optional_on_read=True,
    )

    @staticmethod
    def wire_checks(obj: dict, path: str) -> str | None:
        """What the type cannot say: at most ``MAX_CUT_POINTS`` points in all the polylines."""
        if sum(len(line) for line in obj["cuts"]) > MAX_CUT_POINTS:
            return f"'cuts' holds more than {MAX_CUT_POINTS} points"
        return None


@dataclass(frozen=True, kw_only=True)
class Wrench(Telemetry):
    """``P/tm/wrench``: the wrist force/torque sensor's reading, in its frame ``frame`` (``--wrench-rate``).

    The convention is MuJoCo's: the wrench the arm side (link 6) exerts on the tool side (the
    cutter and everything it touches), expressed in the sensor frame (origin on the tool flange,
    axes those of D-H frame n: the blade tip 0.260 m along -x), the torque about the frame's origin.
    At rest it reads the tool's weight held up; a force f pushing on the tool reads -f. Noise
    included (``P/sim/info`` ``wrench``: its σ).
    """

    kind: ClassVar[str] = "wrench"
    max_bytes: ClassVar[int] = MAX_WRENCH_BYTES

    sim_time_s: float = wire("sim_time", "simulation time (s)")
    frame: Name = wire(doc="the frame force and torque are given in: the wrist sensor's, wrist_ft")
    force_n: Vector3 = wire("force", "force the arm side exerts on the tool, in frame (N)")
    torque_nm: Vector3 = wire("torque", "torque the arm side exerts on the tool about frame's origin, in frame (N·m)")


@dataclass(frozen=True, kw_only=True)
class EventRef(Message):
    """The telecommand (or control-plane put) an event answers."""

    # A receiver takes a reference without its fields: an older or other sender may not fill them.
    key: str = wire(doc="the key it came on, as received", optional_on_read=True)
    seq: Seq | None = wire(
        doc="its seq; null when it had none or it could not be read", default=None, optional_on_read=True
    )
    operator: Name | None = wire(
        doc="its sender; null when it had none or it could not be read", default=None, optional_on_read=True
    )


EventLevel = Literal["info", "warning", "error"]


@dataclass(frozen=True, kw_only=True)
class Event(Telemetry):
    """``P/tm/events``: one event (codes: accepted, rejected, safety_stop, cut_started, cut_done, …)."""

    kind: ClassVar[str] = "events"
    max_bytes: ClassVar[int] = MAX_EVENT_BYTES

    level: EventLevel = wire(reads_as=Name)  # a receiver takes any name: a newer server may add levels
    code: Name = wire(doc="accepted, rejected, safety_stop, cut_started, cut_done, authority, reset, …")
    message: Text = wire()
    ref: EventRef | None = wire(doc="the telecommand answered, or null", default=None, optional_on_read=True)
    authority: AuthorityState | None = wire(doc="authority events: the new holder", required=False)
    result: dict[str, Any] | None = wire(doc="cut_done: the cut quality figures", required=False)
    wrench: WrenchReading | None = wire(
        doc="safety_stop: the wrist sensor's measured wrench on the tick it stopped", required=False
    )
    hold: Hold | None = wire(doc="cut_hold, procedure_hold: the hold", required=False)

    @staticmethod
    def wire_checks(obj: dict, path: str) -> str | None:
        """What the type cannot say: an ``authority`` event carries ``authority`` (the new holder)."""
        if obj["code"] == "authority":
            if "authority" not in obj:
                return "missing field 'authority'"
            if obj["authority"] is None:
                return "'authority' must be an object, got null"
        return None


@dataclass(frozen=True, kw_only=True)
class ToolMisalignment(Message):
    """The last capture or stow the tool interface tried: how far apart its two frames were (the flange
    and the tool's mount for a capture; the tool's mount and its slot for a stow) and whether that was
    inside the capture envelope (then the weld took the tool; otherwise nothing moved)."""

    tool: Name = wire(doc="the tool it concerned")
    action: Literal["capture", "stow"] = wire(reads_as=Name, doc="capture: onto the flange; stow: into its slot")
    position_m: float = wire(doc="distance between the two frames' origins (m)")
    angle_deg: float = wire(doc="angle of the rotation between the two frames (deg)")
    within: bool = wire(doc="inside the capture envelope: the weld took the tool")


@dataclass(frozen=True, kw_only=True)
class ToolState(Telemetry):
    """``P/tm/tool``: the tool in hand and the tool box's slots (on every change and at 1 Hz)."""

    kind: ClassVar[str] = "tool"
    max_bytes: ClassVar[int] = MAX_TOOL_BYTES

    in_hand: Name | None = wire(doc="the tool on the flange, or null (none: during a change)")
    slots: dict[str, Any] = wire(doc="each slot of the tool box: the tool stowed in it, or null (its tool is in hand)")
    misalignment: ToolMisalignment | None = wire(
        doc="the last capture or stow tried since the start or the last reset, or null"
    )

    @staticmethod
    def wire_checks(obj: dict, path: str) -> str | None:
        """What the type cannot say: every slot holds a tool's name or null."""
        for slot, tool in obj["slots"].items():
            if tool is not None and not (isinstance(tool, str) and 0 < len(tool) <= 64 and tool.isprintable()):
                return f"'slots.{shown(slot, 40)}' must be a tool name or null"
        return None


@dataclass(frozen=True, kw_only=True)
class GrappleMisalignmentState(Message):
    """How far a grapple probe's tip frame is from the client's fixture frame (``sim_server.holder``): the distance
    of the two origins and the angle between the frames, and whether that is inside the capture envelope
    (``P/sim/info`` ``arms[].grapple``: ``envelope_m``, ``envelope_deg``)."""

    position_m: float = wire(doc="distance between the probe tip's origin and the fixture's (m)")
    angle_deg: float = wire(doc="angle of the rotation between the probe tip's frame and the fixture's (deg)")
    within: bool = wire(doc="inside the capture envelope: a capture would take the fixture")


@dataclass(frozen=True, kw_only=True)
class GrappleState(Telemetry):
    """``P/arm/<arm>/tm/grapple`` of an arm with a grapple (the holder's: ``P/sim/info`` ``arms[].keys``
    ``grapple_state``): holding or free, its probe's tip against the fixture as onboard, the last capture's
    outcome and the onboard approach's phase (on every change and at 1 Hz)."""

    kind: ClassVar[str] = "grapple"
    max_bytes: ClassVar[int] = MAX_GRAPPLE_BYTES

    holding: bool = wire(doc="the grapple holds the client's fixture (the arm on its brakes)")
    misalignment: GrappleMisalignmentState = wire(
        doc="the probe tip's frame against the fixture's now, onboard (the client where it really is)"
    )
    last: GrappleMisalignmentState | None = wire(
        doc="the last capture's or refused capture's misalignment since the start or the last reset, or null"
    )
    approach: Name | None = wire(
        doc="the onboard approach's phase while it runs (pregrasp, then approach; its capture ends it), else null"
    )


#: Every telemetry message, by its key after ``P/tm/``.
TELEMETRY: dict[str, type[Telemetry]] = {
    cls.kind: cls
    for cls in (
        JointStates,
        CameraAttachment,
        TaskStatus,
        BlanketState,
        Event,
        Wrench,
        ProcedureStatus,
        ToolState,
        GrappleState,
    )
}


#: ``P/tm/joint_states`` fields of one number per joint (``JointStates``'s ``JointVector`` fields).
JOINT_VECTORS = tuple(f.name for f in wire_fields(JointStates) if f.type == JointVector)
#: Camera attachment fields of a whole number of pixels (``CameraAttachment``'s ``Pixels`` fields).
IMAGE_SIDES = tuple(f.name for f in wire_fields(CameraAttachment) if f.type == Pixels)
#: ``P/tm/task`` numbers the contract always sends, and the extra ones checked when present.
TASK_NUMBERS = tuple(f.name for f in wire_fields(TaskStatus) if f.type is float and f.required)
TASK_EXTRA_NUMBERS = tuple(f.name for f in wire_fields(TaskStatus) if f.type == float | None and not f.required)


# --------------------------------------------------------------------------------------------
# Receiving: decode, check
# --------------------------------------------------------------------------------------------


class BadSample(Invalid):
    """A telemetry sample that is not stored; ``str(exc)`` is the reason (short, safe to show)."""


#: The ground's words for a sample it drops.
SAMPLES = Reasons(BadSample)


def shown_key(key: str) -> str:
    """A key as logs and the console may show it: non-printable characters escaped, at most 120."""
    return shown(key, 120)


def decode_json_object(payload: bytes, max_bytes: int) -> dict[str, Any]:
    """A UTF-8 JSON object of at most ``max_bytes`` bytes, else ``BadSample``."""
    return json_object(payload, max_bytes, SAMPLES, "payload")


def check_sample(message: type[Telemetry], body: dict) -> dict:
    """Check a decoded sample against its message (``BadSample`` with the reason); returns it."""
    return check(message, body, SAMPLES)


def check_joint_states(body: dict) -> None:
    """``P/tm/joint_states`` (``JointStates``; its tool quaternion is a unit one)."""
    check_sample(JointStates, body)


def check_task(body: dict) -> None:
    """``P/tm/task`` (``TaskStatus``: any state name passes, so new states do)."""
    check_sample(TaskStatus, body)


def check_blanket(body: dict) -> None:
    """``P/tm/blanket`` (``BlanketState``: at most ``MAX_CUTS`` polylines, ``MAX_CUT_POINTS`` points)."""
    check_sample(BlanketState, body)


def check_event(body: dict) -> None:
    """``P/tm/events`` (``Event``: any level name passes, the console colours the three it knows)."""
    check_sample(Event, body)


def check_camera_frame(camera: str, jpeg: bytes, attachment: bytes | None) -> dict[str, Any]:
    """``P/tm/camera/<camera>``: one JPEG and its attachment; returns the attachment (metadata).

    ``camera``: ``CAMERA_NAME``; ``jpeg``: the bytes of one JPEG file (starts with SOI, ends with
    EOI), at most ``MAX_JPEG_BYTES``; the attachment: a JSON object of at most
    ``MAX_ATTACHMENT_BYTES`` that fits ``CameraAttachment`` (``sim_time`` may be missing).
    """
    if not CAMERA_NAME.fullmatch(camera):
        raise BadSample("camera name must be 1..32 of A-Z a-z 0-9 _ . -")
    if len(jpeg) > MAX_JPEG_BYTES:
        raise BadSample(f"JPEG of {len(jpeg)} bytes exceeds the {MAX_JPEG_BYTES}-byte limit")
    if not (jpeg.startswith(JPEG_SOI) and jpeg.endswith(JPEG_EOI)):
        raise BadSample("payload is not a JPEG (no start-of-image or end-of-image marker)")
    if attachment is None:
        raise BadSample("camera frame without its attachment")
    return check_sample(CameraAttachment, decode_json_object(attachment, MAX_ATTACHMENT_BYTES))


#: The named checks of the contract's first kinds (a new kind is checked by ``check_sample`` alone).
CHECKS: dict[type[Telemetry], Callable[[dict], None]] = {
    JointStates: check_joint_states,
    TaskStatus: check_task,
    BlanketState: check_blanket,
    Event: check_event,
}


@dataclass(frozen=True)
class JsonKind:
    """How to check one JSON kind of telemetry: its size cap (bytes) and its check."""

    max_bytes: int
    check: Callable[[dict], None]
    message: type[Telemetry]  # the typed message a checked body reads into (``message.from_json``)


#: The JSON kinds of telemetry (key after ``P/tm/``), from ``TELEMETRY``. Camera frames are ``camera/<name>``.
JSON_KINDS: dict[str, JsonKind] = {
    message.kind: JsonKind(message.max_bytes, CHECKS.get(message, partial(check_sample, message)), message)
    for message in TELEMETRY.values()
    if message is not CameraAttachment
}


def parse_json_sample(kind: str, payload: bytes) -> dict[str, Any]:
    """Decode and check one JSON sample of a kind in ``JSON_KINDS``; ``BadSample`` otherwise."""
    spec = JSON_KINDS[kind]
    return check(spec.message, decode_json_object(payload, spec.max_bytes), SAMPLES)


def read_sample(kind: str, payload: bytes) -> Telemetry:
    """The typed, checked message of one JSON sample (``parse_json_sample``, then ``from_json``)."""
    return JSON_KINDS[kind].message.from_json(parse_json_sample(kind, payload))
