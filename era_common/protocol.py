"""The wire contract (docs/protocol.md) in code: key names, telecommand parsing and validation.

Both sides import this module: the sim server validates every telecommand with it, the ground
client builds its keys from it. Telecommand payloads are UTF-8 JSON objects; units are SI
(rad, m, m/s, s); ``stamp`` is Unix wall-clock seconds.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from era_common.kinematics import MAX_TIP_SPEED_MPS, N_JOINTS
from era_common.link_settings import LinkSettings

PROTOCOL_VERSION = "1.0"
#: Largest telecommand payload accepted (bytes); larger ones are rejected unread.
MAX_TELECOMMAND_BYTES = 16 * 1024
CUT_ACTIONS = ("start", "abort")
AUTHORITY_ACTIONS = ("claim", "release")
MAX_OPERATOR_ID_CHARS = 64
LINK_FIELDS = tuple(f.name for f in fields(LinkSettings))
#: Largest ``seq`` accepted: what a signed 64-bit counter holds.
MAX_SEQ = 2**63 - 1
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

    @property
    def tc_joints(self) -> str:
        return f"{self.prefix}/tc/joints"

    @property
    def tc_cut(self) -> str:
        return f"{self.prefix}/tc/cut"

    @property
    def tc_stop(self) -> str:
        return f"{self.prefix}/tc/stop"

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


@dataclass(frozen=True)
class JointsCommand:
    name: ClassVar[str] = "tc/joints"
    needs_authority: ClassVar[bool] = True

    seq: int | None
    stamp: float | None
    operator: str | None
    position_rad: np.ndarray


@dataclass(frozen=True)
class CutStartCommand:
    name: ClassVar[str] = "tc/cut start"
    needs_authority: ClassVar[bool] = True

    seq: int | None
    stamp: float | None
    operator: str | None
    start_m: np.ndarray
    end_m: np.ndarray
    speed_mps: float


@dataclass(frozen=True)
class CutAbortCommand:
    name: ClassVar[str] = "tc/cut abort"
    needs_authority: ClassVar[bool] = True

    seq: int | None
    stamp: float | None
    operator: str | None


@dataclass(frozen=True)
class StopCommand:
    """Brake to a hold. Accepted from anyone at any time: a stop only makes the arm safer."""

    name: ClassVar[str] = "tc/stop"
    needs_authority: ClassVar[bool] = False

    seq: int | None
    stamp: float | None
    operator: str | None


Telecommand = JointsCommand | CutStartCommand | CutAbortCommand | StopCommand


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


def _parse_joints(obj: dict, header: tuple, joint_lower_rad: np.ndarray, joint_upper_rad: np.ndarray) -> JointsCommand:
    q = _finite_vector(obj, "position", N_JOINTS)
    outside = [
        f"joint{i + 1}={fmt(q[i])} not in [{fmt(joint_lower_rad[i])}, {fmt(joint_upper_rad[i])}]"
        for i in range(N_JOINTS)
        if not joint_lower_rad[i] <= q[i] <= joint_upper_rad[i]
    ]
    if outside:
        raise Rejected("joint target outside the limits (rad): " + "; ".join(outside))
    return JointsCommand(*header, q)


def _parse_cut(obj: dict, header: tuple) -> CutStartCommand | CutAbortCommand:
    action = obj.get("action")
    if not isinstance(action, str) or action not in CUT_ACTIONS:
        what = f"'{shown(action, 40)}'" if isinstance(action, str) else type(action).__name__
        raise Rejected(f"unknown cut action {what}; valid: {', '.join(CUT_ACTIONS)}")
    if action == "abort":
        return CutAbortCommand(*header)
    speed = _optional_number(obj, "speed")
    return CutStartCommand(
        *header,
        _finite_vector(obj, "start", 3),
        _finite_vector(obj, "end", 3),
        DEFAULT_CUT_SPEED_MPS if speed is None else speed,
    )


def parse_telecommand(
    name: str | None, payload: bytes, joint_lower_rad: np.ndarray, joint_upper_rad: np.ndarray
) -> Telecommand:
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
        header = (seq, _optional_number(obj, "stamp"), operator_id(obj.get("operator")))
        if name == "joints":
            return _parse_joints(obj, header, joint_lower_rad, joint_upper_rad)
        if name == "cut":
            return _parse_cut(obj, header)
        if name == "stop":
            return StopCommand(*header)
        what = "not a telecommand key" if name is None else f"unknown telecommand 'tc/{shown(name)}'"
        raise Rejected(f"{what}; valid: tc/joints, tc/cut, tc/stop")
    except Rejected as exc:
        exc.seq = seq
        raise


def parse_authority_request(payload: bytes) -> tuple[str, str, bool]:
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
    return action, operator, force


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
