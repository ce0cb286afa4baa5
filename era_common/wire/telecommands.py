"""The telecommands (``P/tc/**``): typed messages, their registry and their parsing on the sim.

Each telecommand is a typed message (``era_common.wire.codec``) that carries its key name after
``P/tc/`` (``key``), its ``action`` when several share a key (``cut``) and its ``parse``; the
registry ``TELECOMMANDS`` holds them all, and everything that lists telecommands reads it:
``parse_telecommand``, the "valid: ..." of an unknown one, ``Keys.tc``, the schemas.

``parse_telecommand`` checks a payload with the one validator (``era_common.wire.validate``) in the
sim's words (``UPLINK``): the types of the class say what is valid; ``parse`` adds what no type says
(the joint limits). Telecommand payloads are UTF-8 JSON objects; units are SI (rad, m, m/s, s);
``stamp`` is Unix wall-clock seconds.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal

import numpy as np

from era_common.kinematics import MAX_TIP_SPEED_MPS, N_JOINTS
from era_common.tip_speed import MAX_SPEED_MPS, MIN_SPEED_MPS
from era_common.wire.codec import Bounds, Message, Noun, wire, wire_fields
from era_common.wire.common import MAX_NAME_CHARS, UNIT_QUATERNION_TOL, HoldId, Name, QuaternionWxyz, Seq, Stamp
from era_common.wire.validate import Invalid, UplinkReasons, check, check_value, shown

#: Largest telecommand payload accepted (bytes); larger ones are rejected unread.
MAX_TELECOMMAND_BYTES = 16 * 1024
MAX_OPERATOR_ID_CHARS = MAX_NAME_CHARS
#: Blade-tip speed of a cut that names none (m/s).
DEFAULT_CUT_SPEED_MPS = MAX_TIP_SPEED_MPS


class Rejected(Invalid):
    """A telecommand that must be rejected; ``str(exc)`` is the reason sent in the event."""

    def __init__(self, reason: str, seq: int | None = None):
        super().__init__(reason)
        self.seq = seq


#: The sim's words for what it rejects (docs/protocol.md quotes them).
UPLINK = UplinkReasons(Rejected)


def fmt(value: float) -> str:
    """A number for an event message: 4 significant digits (``1e+308``, not 309 of them)."""
    return f"{value:.4g}"


def operator_id(value) -> str | None:
    """Validate an optional operator id: a non-empty string of at most 64 printable characters."""
    return check_value(Name | None, value, "operator", UPLINK)


def decode_json_object(payload: bytes, what: str = "payload") -> dict[str, Any]:
    """Parse a UTF-8 JSON object; raise ``Rejected`` with the reason otherwise."""
    if len(payload) > MAX_TELECOMMAND_BYTES:
        raise Rejected(f"{what} of {len(payload)} bytes exceeds the {MAX_TELECOMMAND_BYTES}-byte limit")
    try:
        # NaN and Infinity parse here and are rejected by the field checks, once 'seq' is known.
        obj = json.loads(payload.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise Rejected(f"{what} is not valid UTF-8 JSON: {exc.reason} at byte {exc.start}") from None
    except RecursionError:
        raise Rejected(f"{what} is not valid UTF-8 JSON: nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError, and integers beyond Python's digit limit
        raise Rejected(f"{what} is not valid UTF-8 JSON: {str(exc)[:200]}") from None
    if not isinstance(obj, dict):
        raise Rejected(f"{what} must be a JSON object, got {type(obj).__name__}")
    return obj


# --------------------------------------------------------------------------------------------
# The telecommands and their registry
# --------------------------------------------------------------------------------------------

JointTargets = Annotated[np.ndarray, Bounds(length=N_JOINTS)]
Point3 = Annotated[np.ndarray, Bounds(length=3)]


@dataclass(frozen=True)
class JointLimits:
    """What a telecommand's values are checked against: the joint limits (rad, D-H order)."""

    lower_rad: np.ndarray
    upper_rad: np.ndarray

    def outside(self, q_rad: np.ndarray) -> str | None:
        """The joints of ``q_rad`` outside the limits, as a reason (``joint1=2 not in [-1.571, 1.571]``); None."""
        lower, upper = self.lower_rad, self.upper_rad
        found = [
            f"joint{i + 1}={fmt(q_rad[i])} not in [{fmt(lower[i])}, {fmt(upper[i])}]"
            for i in range(N_JOINTS)
            if not lower[i] <= q_rad[i] <= upper[i]
        ]
        return "; ".join(found) or None


@dataclass(frozen=True, kw_only=True)
class TelecommandMessage(Message):
    """What every telecommand carries (all optional): ``seq``, ``stamp`` (sent at) and ``operator``.

    A subclass sets ``key`` (its name after ``P/tc/``), ``action`` (when several share the key:
    the value of its ``action`` field) and ``needs_authority``, and implements ``parse``; its
    ``label``, how events name it, follows (``tc/cut start``).
    """

    key: ClassVar[str]
    action: ClassVar[str | None] = None
    label: ClassVar[str]
    needs_authority: ClassVar[bool] = True
    #: False: accepted silently (only a rejection is an event): a heartbeat, sent every second.
    answered: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        cls.label = f"tc/{cls.key}" + (f" {cls.action}" if cls.action else "")

    seq: Seq | None = wire(doc="counted up by the sender: events refer to it", required=False)
    # The sim takes any finite stamp (it only logs it): a sender's clock is not the command's business.
    stamp: Stamp | None = wire(doc="when the ground sent it (Unix s)", required=False, reads_as=float | None)
    operator: Name | None = wire(doc="the sender's id (command authority)", required=False)

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> TelecommandMessage:
        """The command from its JSON object, already checked against the class's field types
        (``header``: its ``seq``, ``stamp``, ``operator``); raises ``Rejected`` with the reason for
        what no type says (``JointsCommand``: the joint limits)."""
        return cls(**header)


@dataclass(frozen=True, kw_only=True)
class JointsCommand(TelecommandMessage):
    """``P/tc/joints``: move the joints to these targets (rad); cancels a running task."""

    key: ClassVar[str] = "joints"

    position_rad: JointTargets = wire("position", "the 6 joint targets (rad), within the joint limits")

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> JointsCommand:
        q = np.array(obj["position"], dtype=float)
        outside = limits.outside(q)
        if outside:
            raise Rejected("joint target outside the limits (rad): " + outside)
        return cls(**header, position_rad=q)


@dataclass(frozen=True, kw_only=True)
class CutStartCommand(TelecommandMessage):
    """``P/tc/cut`` start: plan and run the autonomous cut along start -> end (world frame, m)."""

    key: ClassVar[str] = "cut"
    action: ClassVar[str] = "start"

    action_name: Literal["start"] = wire("action", default="start")
    start_m: Point3 = wire("start", "where the cut starts, world frame (m)")
    end_m: Point3 = wire("end", "where it ends, world frame (m)")
    speed_mps: float = wire(
        "speed",
        f"blade-tip speed (m/s, 0.005..0.1; default {DEFAULT_CUT_SPEED_MPS:g})",
        required=False,
        default=DEFAULT_CUT_SPEED_MPS,
    )

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> CutStartCommand:
        speed = obj.get("speed")
        return cls(
            **header,
            start_m=np.array(obj["start"], dtype=float),
            end_m=np.array(obj["end"], dtype=float),
            speed_mps=DEFAULT_CUT_SPEED_MPS if speed is None else float(speed),
        )


@dataclass(frozen=True, kw_only=True)
class CutAbortCommand(TelecommandMessage):
    """``P/tc/cut`` abort: abort the running cut (brake, or retract to the stand-off, and hold)."""

    key: ClassVar[str] = "cut"
    action: ClassVar[str] = "abort"

    action_name: Literal["abort"] = wire("action", default="abort")


@dataclass(frozen=True, kw_only=True)
class CutResumeCommand(TelecommandMessage):
    """``P/tc/cut`` resume: go on with the cut held by the hold ``hold`` (``P/tm/task`` ``hold``)."""

    key: ClassVar[str] = "cut"
    action: ClassVar[str] = "resume"

    action_name: Literal["resume"] = wire("action", default="resume")
    hold: HoldId = wire(doc="the id of the hold it answers (the cut_hold event's, P/tm/task's)")

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> CutResumeCommand:
        return cls(**header, hold=int(obj["hold"]))


#: Rotation rate of a ``tool_pose`` line (deg/s): its range, and what a line that names none turns at.
#: Chosen here: 0.1 deg/s lets a 1-degree trim take 10 s at most; 5 deg/s is what the slowest joints
#: (joints 1-3, 0.15-0.2 rad/s, the arm's velocity limits) can give the tool about its tip with room left.
MIN_ANGULAR_SPEED_DPS = 0.1
MAX_ANGULAR_SPEED_DPS = 5.0
DEFAULT_ANGULAR_SPEED_DPS = 2.0
ToolPath = Literal["joint", "line"]
LineSpeed = Annotated[float, Bounds(minimum=MIN_SPEED_MPS, maximum=MAX_SPEED_MPS)]
AngularSpeed = Annotated[float, Bounds(minimum=MIN_ANGULAR_SPEED_DPS, maximum=MAX_ANGULAR_SPEED_DPS)]


@dataclass(frozen=True, kw_only=True)
class ToolPoseCommand(TelecommandMessage):
    """``P/tc/tool_pose``: move the blade tip to a pose (world frame = arm base D-H frame 0).

    ``path`` ``joint``: to the joint solution ``joints`` when given (checked onboard against the pose
    by forward kinematics), else one the arm solves from its current target, in joint space as
    ``P/tc/joints``; ``line``: from rest, the blade tip on the straight line at ``speed`` with the
    orientation turned about one axis at ``angular_speed_dps`` at most. Cancels a running task.
    """

    key: ClassVar[str] = "tool_pose"

    world_p_tool_m: Point3 = wire("position", "blade tip position, world frame (m)")
    world_q_tool_wxyz: QuaternionWxyz = wire("wxyz", "blade tip orientation, world frame: unit quaternion, w first")
    path: ToolPath = wire(doc="joint: in joint space; line: the blade tip on a straight line, from rest")
    speed_mps: LineSpeed | None = wire(
        "speed",
        f"line only, and required there: blade-tip speed (m/s, {MIN_SPEED_MPS:g}..{MAX_SPEED_MPS:g})",
        required=False,
    )
    angular_speed_dps: AngularSpeed | None = wire(
        doc=f"line only: the orientation's turn rate (deg/s, {MIN_ANGULAR_SPEED_DPS:g}..{MAX_ANGULAR_SPEED_DPS:g}; "
        f"default {DEFAULT_ANGULAR_SPEED_DPS:g})",
        required=False,
    )
    joints_rad: JointTargets | None = wire(
        "joints",
        "joint path only: an IK solution of the pose the sender computed (6 rad, within the limits)",
        required=False,
    )

    @staticmethod
    def wire_checks(obj: dict, path: str) -> str | None:
        """What the types cannot say: ``wxyz`` is a unit quaternion (to ``UNIT_QUATERNION_TOL``)."""
        norm = math.hypot(*(float(v) for v in obj["wxyz"]))
        if abs(norm - 1.0) > UNIT_QUATERNION_TOL:
            tol = UNIT_QUATERNION_TOL
            return f"'wxyz' must be a unit quaternion (norm within {tol:g} of 1), its norm is {norm:.4g}"
        return None

    @property
    def line_angular_speed_dps(self) -> float:
        """The turn rate a line moves at (deg/s): the one asked for, or ``DEFAULT_ANGULAR_SPEED_DPS``."""
        return DEFAULT_ANGULAR_SPEED_DPS if self.angular_speed_dps is None else self.angular_speed_dps

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> ToolPoseCommand:
        path = obj["path"]
        if path == "line":
            if obj.get("speed") is None:
                raise Rejected(f"'speed' is required for path 'line' (m/s, {MIN_SPEED_MPS:g}..{MAX_SPEED_MPS:g})")
            if obj.get("joints") is not None:
                raise Rejected("'joints' is for path 'joint' only: a line's joints follow from the line")
        else:
            for name in ("speed", "angular_speed_dps"):
                if obj.get(name) is not None:
                    raise Rejected(f"'{name}' is for path 'line' only: a joint path moves at the joint limits")
        joints = obj.get("joints")
        q = None if joints is None else np.array(joints, dtype=float)
        if q is not None:
            outside = limits.outside(q)
            if outside:
                raise Rejected("'joints' outside the limits (rad): " + outside)
        wxyz = np.array(obj["wxyz"], dtype=float)
        speed, angular = obj.get("speed"), obj.get("angular_speed_dps")
        return cls(
            **header,
            world_p_tool_m=np.array(obj["position"], dtype=float),
            world_q_tool_wxyz=tuple((wxyz / np.linalg.norm(wxyz)).tolist()),
            path=path,
            speed_mps=None if speed is None else float(speed),
            angular_speed_dps=None if angular is None else float(angular),
            joints_rad=q,
        )


@dataclass(frozen=True, kw_only=True)
class ToolChangeCommand(TelecommandMessage):
    """``P/tc/tool`` change: put the tool in hand into its slot and take ``tool`` from its own, onboard
    (``era_common.tool_change``); checked first (a known tool, not the one in hand, its slot reachable)."""

    key: ClassVar[str] = "tool"
    action: ClassVar[str] = "change"

    action_name: Literal["change"] = wire("action", default="change")
    tool: Name = wire(doc="the tool to take (P/sim/info tools[].name)")

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> ToolChangeCommand:
        return cls(**header, tool=obj["tool"])


#: Fold angles (deg): a flap folds back up to flat against the blanket beside it.
MAX_FOLD_DEG = 180.0
FoldAngle = Annotated[float, Bounds(minimum=0.0, maximum=MAX_FOLD_DEG)]
BlanketPoint = Annotated[tuple[float, ...], Bounds(length=2)]


@dataclass(frozen=True, kw_only=True)
class FoldCommand(TelecommandMessage):
    """``P/tc/fold``: with the blanket tool in hand, grasp a flap's free edge and fold it about its hinge to
    ``angle_deg``, onboard (``era_common.fold``). The flap is named by its id (``P/tm/blanket`` flaps) or by
    its free edge in blanket coordinates (so a procedure can name it before the cuts free it)."""

    key: ClassVar[str] = "fold"

    flap: Annotated[int, Bounds(minimum=0, maximum=2**31 - 1)] | None = wire(
        doc="the flap's id (P/tm/blanket flaps[].id); or give edge", required=False
    )
    edge: Annotated[list[BlanketPoint], Bounds(length=2), Noun("ends")] | None = wire(
        doc="the flap's free edge [[u, v], [u, v]] in blanket coordinates (m), within 10 mm; or give flap",
        required=False,
    )
    angle_deg: FoldAngle = wire(doc=f"the angle to fold it to (deg, (0, {MAX_FOLD_DEG:g}]; 0 = lying in the blanket)")

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> FoldCommand:
        flap, edge = obj.get("flap"), obj.get("edge")
        if (flap is None) == (edge is None):
            raise Rejected("a fold names its 'flap' (an id) or its free 'edge' [[u, v], [u, v]], one of them")
        angle = float(obj["angle_deg"])
        if not 0.0 < angle <= MAX_FOLD_DEG:
            raise Rejected(f"'angle_deg' must be a number of degrees in (0, {MAX_FOLD_DEG:g}], got {fmt(angle)}")
        return cls(
            **header,
            flap=None if flap is None else int(flap),
            edge=None if edge is None else [(float(p[0]), float(p[1])) for p in edge],
            angle_deg=angle,
        )


@dataclass(frozen=True, kw_only=True)
class StopCommand(TelecommandMessage):
    """``P/tc/stop``: brake to a hold. Accepted from anyone at any time: a stop only makes the arm safer."""

    key: ClassVar[str] = "stop"
    needs_authority: ClassVar[bool] = False


@dataclass(frozen=True, kw_only=True)
class GrappleCommand(TelecommandMessage):
    """``P/arm/holder/tc/grapple``: the holder's grapple (``era_common.arms``). ``capture``: weld the probe to the
    client's fixture where it stands, and hold on the brakes, if the probe's tip is inside the capture envelope
    of the fixture; ``approach``: go there by itself (a joint move to a pre-grasp, a straight line in) and
    capture; ``release``: let go (refused while the first arm runs a task)."""

    key: ClassVar[str] = "grapple"

    grapple_action: Literal["capture", "approach", "release"] = wire(
        "action",
        "capture: grapple the fixture (inside the envelope); approach: go to it onboard and capture; release: let go",
    )

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> GrappleCommand:
        return cls(**header, grapple_action=obj["action"])


@dataclass(frozen=True, kw_only=True)
class HeartbeatCommand(TelecommandMessage):
    """``P/tc/heartbeat``: the authority holder's ground is there (``TeleopClient`` sends one a second
    while it holds authority). A running procedure holds when the holder's stop for ``--lost-ground``
    seconds. Accepted silently from anyone (only the holder's count); a malformed one is rejected."""

    key: ClassVar[str] = "heartbeat"
    needs_authority: ClassVar[bool] = False
    answered: ClassVar[bool] = False


class TelecommandRegistry:
    """The telecommands a server understands, by key name (and action, for keys shared by several)."""

    def __init__(self, commands: Iterable[type[TelecommandMessage]] = ()):
        self._by_key: dict[str, dict[str | None, type[TelecommandMessage]]] = {}
        for command in commands:
            self.register(command)

    def register(self, command: type[TelecommandMessage]) -> type[TelecommandMessage]:
        """Add a telecommand class (usable as a class decorator); its key and action must be new."""
        actions = self._by_key.setdefault(command.key, {})
        if command.action in actions or (None in actions) or (actions and command.action is None):
            raise ValueError(f"telecommand tc/{command.key} {command.action or ''} is registered already")
        actions[command.action] = command
        return command

    def copy(self) -> TelecommandRegistry:
        return TelecommandRegistry(self.commands)

    @property
    def names(self) -> tuple[str, ...]:
        """The key names after ``P/tc/``, in registration order."""
        return tuple(self._by_key)

    @property
    def commands(self) -> tuple[type[TelecommandMessage], ...]:
        return tuple(c for actions in self._by_key.values() for c in actions.values())

    def actions(self, name: str) -> tuple[str, ...]:
        """The actions of a key several commands share (``cut``: start, abort); () for the others."""
        return tuple(a for a in self._by_key.get(name, {}) if a is not None)

    def command_for(self, name: str | None, obj: dict) -> type[TelecommandMessage]:
        """The class a payload on ``P/tc/<name>`` is; ``Rejected`` for an unknown key or action."""
        actions = self._by_key.get(name) if name is not None else None
        if actions is None:
            what = "not a telecommand key" if name is None else f"unknown telecommand 'tc/{shown(name)}'"
            raise Rejected(f"{what}; valid: {', '.join(f'tc/{n}' for n in self.names)}")
        if None in actions:
            return actions[None]
        action = obj.get("action")
        if not isinstance(action, str) or action not in actions:
            what = f"'{shown(action, 40)}'" if isinstance(action, str) else type(action).__name__
            raise Rejected(f"unknown {name} action {what}; valid: {', '.join(self.actions(name))}")
        return actions[action]


#: The contract's telecommands (docs/protocol.md).
TELECOMMANDS = TelecommandRegistry(
    [
        JointsCommand,
        CutStartCommand,
        CutAbortCommand,
        CutResumeCommand,
        StopCommand,
        ToolPoseCommand,
        HeartbeatCommand,
        ToolChangeCommand,
        FoldCommand,
        GrappleCommand,
    ]
)
CUT_ACTIONS = TELECOMMANDS.actions("cut")

Telecommand = TelecommandMessage


def parse_telecommand(
    name: str | None,
    payload: bytes,
    joint_lower_rad: np.ndarray,
    joint_upper_rad: np.ndarray,
    registry: TelecommandRegistry = TELECOMMANDS,
) -> TelecommandMessage:
    """Validate one telecommand (``name`` = key after ``P/tc/``; None for a key ``P/tc/**`` matched
    that is not under ``P/tc/``: the bare ``P/tc``, a wildcard put) and return it typed.

    Raises:
        Rejected: with the reason, for anything the contract says to reject; its ``seq`` is the
            command's when that much could be read. Cut lines are checked for geometry,
            speed and reachability later, by the cut planner.

    Every field a command's type names is checked against it (``era_common.wire.validate``), and
    the fields it does not name for NaN and infinity.
    """
    obj = decode_json_object(payload)
    seq = None
    try:
        check_value(Seq | None, obj.get("seq"), "seq", UPLINK)
        seq = obj.get("seq")
        for field in wire_fields(TelecommandMessage):  # the header first: its reasons come before the key's
            if field.name in obj:
                check_value(field.reads_as or field.type, obj[field.name], field.name, UPLINK)
        command = registry.command_for(name, obj)
        check(command, obj, UPLINK)  # every field, and no NaN or infinity in the fields it does not name
        stamp = obj.get("stamp")
        header = {"seq": seq, "stamp": None if stamp is None else float(stamp), "operator": obj.get("operator")}
        return command.parse(obj, header, JointLimits(joint_lower_rad, joint_upper_rad))
    except Rejected as exc:
        exc.seq = seq
        raise
