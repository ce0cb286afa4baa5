"""The wire contract (docs/protocol.md) in code: key names, the telecommands, their parsing and validation.

Both sides import this module: the sim server validates every telecommand with it, the ground
client builds its keys and its telecommands from it. Telecommand payloads are UTF-8 JSON
objects; units are SI (rad, m, m/s, s); ``stamp`` is Unix wall-clock seconds.

Each telecommand is a typed message (``era_common.codec``) that carries its key name after
``P/tc/`` (``key``), its ``action`` when several share a key (``cut``) and its ``parse``; the
registry ``TELECOMMANDS`` holds them all, and everything that lists telecommands reads it:
``parse_telecommand``, the "valid: ..." of an unknown one, ``Keys.tc``, the schemas.
"""

from __future__ import annotations

import json
import math
import typing
from collections.abc import Iterable
from dataclasses import dataclass, fields
from typing import Annotated, Any, ClassVar, Literal

import numpy as np

from era_common.codec import Bounds, Message, wire
from era_common.kinematics import MAX_TIP_SPEED_MPS, N_JOINTS
from era_common.link_settings import LinkSettings
from era_common.messages import MAX_SEQ, AuthorityRequest, Name, Seq, Stamp

PROTOCOL_VERSION = "1.0"
#: Largest telecommand payload accepted (bytes); larger ones are rejected unread.
MAX_TELECOMMAND_BYTES = 16 * 1024
AUTHORITY_ACTIONS = typing.get_args(typing.get_type_hints(AuthorityRequest)["action"])
MAX_OPERATOR_ID_CHARS = 64
LINK_FIELDS = tuple(f.name for f in fields(LinkSettings))
#: Blade-tip speed of a cut that names none (m/s).
DEFAULT_CUT_SPEED_MPS = MAX_TIP_SPEED_MPS


@dataclass(frozen=True)
class Keys:
    """Every key of the contract under one prefix ``P``."""

    prefix: str = "era"

    def __post_init__(self):
        if not self.prefix or any(c in self.prefix for c in "*$?#") or self.prefix.endswith("/"):
            raise ValueError(f"invalid key prefix {self.prefix!r}: use a plain key like 'era' or 'fleet/arm1'")

    @property
    def joint_states(self) -> str:
        return f"{self.prefix}/tm/joint_states"

    def camera(self, name: str) -> str:
        return f"{self.prefix}/tm/camera/{name}"

    @property
    def cameras(self) -> str:
        return f"{self.prefix}/tm/camera/*"

    @property
    def task(self) -> str:
        return f"{self.prefix}/tm/task"

    @property
    def blanket(self) -> str:
        return f"{self.prefix}/tm/blanket"

    @property
    def events(self) -> str:
        return f"{self.prefix}/tm/events"

    @property
    def telemetry(self) -> str:
        return f"{self.prefix}/tm/**"

    def tc(self, command: str | type[TelecommandMessage]) -> str:
        """``P/tc/<key>`` of a registered telecommand (its class or its key name, ``"joints"``)."""
        name = command if isinstance(command, str) else command.key
        if name not in TELECOMMANDS.names:
            raise ValueError(f"unknown telecommand {name!r}; valid: {', '.join(TELECOMMANDS.names)}")
        return f"{self.prefix}/tc/{name}"

    @property
    def telecommands(self) -> str:
        return f"{self.prefix}/tc/**"

    @property
    def sim_info(self) -> str:
        return f"{self.prefix}/sim/info"

    @property
    def sim_link(self) -> str:
        return f"{self.prefix}/sim/link"

    @property
    def sim_reset(self) -> str:
        return f"{self.prefix}/sim/reset"

    @property
    def sim_authority(self) -> str:
        return f"{self.prefix}/sim/authority"

    def tc_name(self, key: str) -> str:
        """``joints`` for ``P/tc/joints``; raises ``ValueError`` for keys outside ``P/tc/``."""
        head = f"{self.prefix}/tc/"
        if not key.startswith(head):
            raise ValueError(f"{key!r} is not a telecommand key under {head}")
        return key[len(head) :]


class Rejected(ValueError):  # noqa: N818 - it is the contract's word for the outcome
    """A telecommand that must be rejected; ``str(exc)`` is the reason sent in the event."""

    def __init__(self, reason: str, seq: int | None = None):
        super().__init__(reason)
        self.seq = seq


def shown(text: str, limit: int = 64) -> str:
    """A sender's string as a message may quote it: non-printable characters escaped, cut at ``limit``."""
    head = text[:limit]
    head = head if head.isprintable() else repr(head)[1:-1]
    return head + ("..." if len(text) > limit else "")


def fmt(value: float) -> str:
    """A number for an event message: 4 significant digits (``1e+308``, not 309 of them)."""
    return f"{value:.4g}"


def _as_float(value: Any, field: str) -> float:
    """A JSON number as a finite float; ``Rejected`` for anything else (bools, huge ints, NaN, inf)."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise Rejected(f"'{field}' must be a number, got {type(value).__name__}")
    try:
        number = float(value)
    except OverflowError:
        raise Rejected(f"'{field}' holds an integer of {len(str(abs(value)))} digits: no float holds it") from None
    if not math.isfinite(number):
        raise Rejected(f"'{field}' holds NaN or infinity")
    return number


def _finite_vector(obj: dict, field: str, length: int) -> np.ndarray:
    if field not in obj:
        raise Rejected(f"missing field '{field}'")
    value = obj[field]
    if not isinstance(value, list) or len(value) != length:
        got = f"a list of {len(value)}" if isinstance(value, list) else type(value).__name__
        raise Rejected(f"'{field}' must be a list of {length} numbers, got {got}")
    return np.array([_as_float(v, f"{field}[{i}]") for i, v in enumerate(value)])


def _optional_number(obj: dict, field: str) -> float | None:
    if field not in obj or obj[field] is None:
        return None
    return _as_float(obj[field], field)


def _seq(obj: dict) -> int | None:
    """The optional ``seq``: an integer in 0..2^63-1 (what any client language counts in)."""
    seq = obj.get("seq")
    if seq is None:
        return None
    if not isinstance(seq, int) or isinstance(seq, bool) or not 0 <= seq <= MAX_SEQ:
        raise Rejected(f"'seq' must be an integer in 0..{MAX_SEQ}")
    return seq


def operator_id(value) -> str | None:
    """Validate an optional operator id: a non-empty string of at most 64 printable characters."""
    if value is None:
        return None
    if not isinstance(value, str) or not value or len(value) > MAX_OPERATOR_ID_CHARS or not value.isprintable():
        raise Rejected(f"'operator' must be a printable string of 1..{MAX_OPERATOR_ID_CHARS} characters")
    return value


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

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        cls.label = f"tc/{cls.key}" + (f" {cls.action}" if cls.action else "")

    seq: Seq | None = wire(doc="counted up by the sender: events refer to it", required=False)
    stamp: Stamp | None = wire(doc="when the ground sent it (Unix s)", required=False)
    operator: Name | None = wire(doc="the sender's id (command authority)", required=False)

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> TelecommandMessage:
        """The command from its JSON object (``header``: the checked ``seq``, ``stamp``, ``operator``);
        raises ``Rejected`` with the reason."""
        return cls(**header)


@dataclass(frozen=True, kw_only=True)
class JointsCommand(TelecommandMessage):
    """``P/tc/joints``: move the joints to these targets (rad); cancels a running task."""

    key: ClassVar[str] = "joints"

    position_rad: JointTargets = wire("position", "the 6 joint targets (rad), within the joint limits")

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> JointsCommand:
        q = _finite_vector(obj, "position", N_JOINTS)
        lower, upper = limits.lower_rad, limits.upper_rad
        outside = [
            f"joint{i + 1}={fmt(q[i])} not in [{fmt(lower[i])}, {fmt(upper[i])}]"
            for i in range(N_JOINTS)
            if not lower[i] <= q[i] <= upper[i]
        ]
        if outside:
            raise Rejected("joint target outside the limits (rad): " + "; ".join(outside))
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
        speed = _optional_number(obj, "speed")
        return cls(
            **header,
            start_m=_finite_vector(obj, "start", 3),
            end_m=_finite_vector(obj, "end", 3),
            speed_mps=DEFAULT_CUT_SPEED_MPS if speed is None else speed,
        )


@dataclass(frozen=True, kw_only=True)
class CutAbortCommand(TelecommandMessage):
    """``P/tc/cut`` abort: abort the running cut (brake, or retract to the stand-off, and hold)."""

    key: ClassVar[str] = "cut"
    action: ClassVar[str] = "abort"

    action_name: Literal["abort"] = wire("action", default="abort")


@dataclass(frozen=True, kw_only=True)
class StopCommand(TelecommandMessage):
    """``P/tc/stop``: brake to a hold. Accepted from anyone at any time: a stop only makes the arm safer."""

    key: ClassVar[str] = "stop"
    needs_authority: ClassVar[bool] = False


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
TELECOMMANDS = TelecommandRegistry([JointsCommand, CutStartCommand, CutAbortCommand, StopCommand])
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
    """
    obj = decode_json_object(payload)
    seq = None
    try:
        seq = _seq(obj)
        header = {"seq": seq, "stamp": _optional_number(obj, "stamp"), "operator": operator_id(obj.get("operator"))}
        command = registry.command_for(name, obj)
        return command.parse(obj, header, JointLimits(joint_lower_rad, joint_upper_rad))
    except Rejected as exc:
        exc.seq = seq
        raise


def parse_authority_request(payload: bytes) -> AuthorityRequest:
    """Validate a ``P/sim/authority`` request: ``{"action": "claim"|"release", "operator", "force"?}``."""
    obj = decode_json_object(payload, "authority request")
    action = obj.get("action")
    if not isinstance(action, str) or action not in AUTHORITY_ACTIONS:
        what = f"'{shown(action, 40)}'" if isinstance(action, str) else type(action).__name__
        raise Rejected(f"unknown authority action {what}; valid: {', '.join(AUTHORITY_ACTIONS)}")
    operator = operator_id(obj.get("operator"))
    if operator is None:
        raise Rejected("an authority request needs 'operator'")
    force = obj.get("force", False)
    if not isinstance(force, bool):
        raise Rejected("'force' must be true or false")
    return AuthorityRequest(action=action, operator=operator, force=force)


def parse_link_update(payload: bytes) -> dict[str, float]:
    """Validate a ``P/sim/link`` put: any subset of the link fields, each in its range."""
    obj = decode_json_object(payload, "link update")
    unknown = sorted(set(obj) - set(LINK_FIELDS))
    if unknown:
        names = ", ".join(f"'{shown(name, 40)}'" for name in unknown[:5])
        raise Rejected(f"unknown link field(s) {names}; valid: {', '.join(LINK_FIELDS)}")
    update = {field: value for field in LINK_FIELDS if (value := _optional_number(obj, field)) is not None}
    try:
        LinkSettings(**update)  # the ranges live there
    except ValueError as exc:
        raise Rejected(str(exc)) from None
    return update


def dumps(obj: dict) -> bytes:
    """Compact UTF-8 JSON for the wire (NaN is never written: it is not JSON)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")
