"""The wire contract (docs/protocol.md) in code: key names, telecommand parsing and validation.

Both sides import this module: the sim server validates every telecommand with it, the ground
client builds its keys from it. Telecommand payloads are UTF-8 JSON objects; units are SI
(rad, m, m/s, s); ``stamp`` is Unix wall-clock seconds.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_server.kinematics import N_JOINTS

PROTOCOL_VERSION = "1.0"
#: Largest telecommand payload accepted (bytes); larger ones are rejected unread.
MAX_TELECOMMAND_BYTES = 16 * 1024
CUT_ACTIONS = ("start", "abort")
AUTHORITY_ACTIONS = ("claim", "release")
MAX_OPERATOR_ID_CHARS = 64
LINK_FIELDS = ("up_delay_s", "down_delay_s", "jitter_s", "loss")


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
    seq: int | None
    stamp: float | None
    position_rad: np.ndarray
    operator: str | None = None


@dataclass(frozen=True)
class CutStartCommand:
    seq: int | None
    stamp: float | None
    start_m: np.ndarray
    end_m: np.ndarray
    speed_mps: float
    operator: str | None = None


@dataclass(frozen=True)
class CutAbortCommand:
    seq: int | None
    stamp: float | None
    operator: str | None = None


@dataclass(frozen=True)
class StopCommand:
    seq: int | None
    stamp: float | None
    operator: str | None = None


Telecommand = JointsCommand | CutStartCommand | CutAbortCommand | StopCommand


def _finite_vector(obj: dict, field: str, length: int) -> np.ndarray:
    if field not in obj:
        raise Rejected(f"missing field '{field}'")
    value = obj[field]
    if not isinstance(value, list) or len(value) != length:
        got = f"a list of {len(value)}" if isinstance(value, list) else type(value).__name__
        raise Rejected(f"'{field}' must be a list of {length} numbers, got {got}")
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        raise Rejected(f"'{field}' must hold only numbers")
    array = np.array(value, dtype=float)
    if not np.all(np.isfinite(array)):
        raise Rejected(f"'{field}' holds NaN or infinity")
    return array


def _optional_number(obj: dict, field: str) -> float | None:
    if field not in obj or obj[field] is None:
        return None
    value = obj[field]
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        raise Rejected(f"'{field}' must be a finite number")
    return float(value)


def _header(obj: dict) -> tuple[int | None, float | None, str | None]:
    seq = obj.get("seq")
    if seq is not None and (not isinstance(seq, int) or isinstance(seq, bool)):
        raise Rejected("'seq' must be an integer")
    return seq, _optional_number(obj, "stamp"), operator_id(obj.get("operator"))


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
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise Rejected(f"{what} is not valid UTF-8 JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise Rejected(f"{what} must be a JSON object, got {type(obj).__name__}")
    return obj


def parse_telecommand(
    name: str, payload: bytes, joint_lower_rad: np.ndarray, joint_upper_rad: np.ndarray
) -> Telecommand:
    """Validate one telecommand (``name`` = key after ``P/tc/``) and return it typed.

    Raises:
        Rejected: with the reason, for anything the contract says to reject. Cut lines are
            checked for geometry and reachability later, by the cut planner.
    """
    obj = decode_json_object(payload)
    seq = obj.get("seq") if isinstance(obj.get("seq"), int) and not isinstance(obj.get("seq"), bool) else None
    try:
        seq, stamp, operator = _header(obj)
        if name == "joints":
            q = _finite_vector(obj, "position", N_JOINTS)
            outside = [
                f"joint{i + 1}={q[i]:.4f} not in [{joint_lower_rad[i]:.4f}, {joint_upper_rad[i]:.4f}]"
                for i in range(N_JOINTS)
                if not joint_lower_rad[i] <= q[i] <= joint_upper_rad[i]
            ]
            if outside:
                raise Rejected("joint target outside the limits (rad): " + "; ".join(outside))
            return JointsCommand(seq, stamp, q, operator)
        if name == "cut":
            action = obj.get("action")
            if action not in CUT_ACTIONS:
                raise Rejected(f"unknown cut action {action!r}; valid: {', '.join(CUT_ACTIONS)}")
            if action == "abort":
                return CutAbortCommand(seq, stamp)
            speed = _optional_number(obj, "speed")
            return CutStartCommand(
                seq,
                stamp,
                _finite_vector(obj, "start", 3),
                _finite_vector(obj, "end", 3),
                0.1 if speed is None else speed,
            )
        if name == "stop":
            return StopCommand(seq, stamp)
        raise Rejected(f"unknown telecommand 'tc/{name}'; valid: tc/joints, tc/cut, tc/stop")
    except Rejected as exc:
        exc.seq = seq
        raise


def parse_authority_request(payload: bytes) -> tuple[str, str, bool]:
    """Validate a ``P/sim/authority`` request: ``{"action": "claim"|"release", "operator", "force"?}``."""
    obj = decode_json_object(payload, "authority request")
    action = obj.get("action")
    if action not in AUTHORITY_ACTIONS:
        raise Rejected(f"unknown authority action {action!r}; valid: {', '.join(AUTHORITY_ACTIONS)}")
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
        raise Rejected(f"unknown link field(s) {unknown}; valid: {', '.join(LINK_FIELDS)}")
    update = {}
    for field in LINK_FIELDS:
        value = _optional_number(obj, field)
        if value is None:
            continue
        if value < 0:
            raise Rejected(f"'{field}' must be >= 0")
        if field == "loss" and value > 1:
            raise Rejected("'loss' must be within 0..1")
        update[field] = value
    return update


def dumps(obj: dict) -> bytes:
    """Compact UTF-8 JSON for the wire (NaN is never written: it is not JSON)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")
