"""One Zenoh sample under ``P`` into the records of the channel layout (``recorder.channels``).

Wire samples are recorded as their bytes came; a telemetry sample the ground client would drop
(``era_common.wire.telemetry``'s checks) is recorded raw with the reason, and no Foxglove view is derived
from it. A ``reset`` or ``authority`` event and a put on ``P/sim/link`` or ``P/sim/reset`` ask for a
fresh ``P/sim/info`` (``Translation.wants_info``).

**The other arms' keys** (the holder's ``P/arm/holder/tm/joint_states``, ``…/tm/grapple``,
``P/arm/holder/tc/joints``, ``…/stop``, ``…/grapple``) are the ones the latest ``P/sim/info`` lists in
``arms[].keys``, not a pattern of the recorder's: each is recorded on its own key as topic with its kind's
schema (the first arm's ``P/tm/<kind>`` or ``P/tc/<name>``: the same message on another arm's key). Its joint
states also give Foxglove ``P/foxglove/arm/<arm>/joint_states`` and ``P/foxglove/arm/<arm>/tf``
(``<arm>/dh_0`` … ``<arm>/dh_6`` at its base pose from the same ``P/sim/info``: ``recorder.views``). A sample
under ``P/arm/`` that comes before the first ``P/sim/info`` (the tap asks it at start) is held, up to
``MAX_HELD_SAMPLES``, and translated when the info comes (its records then follow the info's in the file, with
their own receive times); what is held when the recording ends, or past the bound, is recorded raw.
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
from dataclasses import dataclass, field

import numpy as np

from era_common.arms import world_T_from
from era_common.model import Blanket
from era_common.tools import TOOL_NAMES
from era_common.wire import telemetry
from era_common.wire.codec import dumps
from era_common.wire.common import MAX_SEQ, MAX_STAMP_S
from era_common.wire.telecommands import TELECOMMANDS
from recorder.channels import ChannelLayout, Record
from recorder.views import FoxgloveViews

#: Events after which the sim's info is queried again (and puts on P/sim/link, P/sim/reset).
INFO_EVENTS = ("reset", "authority")
#: Samples under ``P/arm/`` held until the first ``P/sim/info`` says whose keys they are (module docstring).
MAX_HELD_SAMPLES = 2000


@dataclass
class Translation:
    """The records of one sample, whether it asks for a fresh ``P/sim/info``, and how many samples (or replies)
    they write: 1, 0 for a sample held, 1 + those held for a ``P/sim/info`` reply."""

    records: list[Record] = field(default_factory=list)
    wants_info: bool = False
    written: int = 1


def ns(stamp_s: float) -> int:
    """Unix seconds to Unix ns."""
    return round(stamp_s * 1e9)


def _stamp_ns(value, fallback_ns: int) -> int:
    """A ``stamp`` field as ns, or ``fallback_ns`` when it is not a usable stamp."""
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if number and math.isfinite(value) and 0 <= value <= MAX_STAMP_S:
        return ns(value)
    return fallback_ns


def _sequence(value) -> int:
    """A ``seq`` as MCAP's 32-bit sequence (0 when there is none)."""
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_SEQ:
        return value % 2**32
    return 0


def _json_object(payload: bytes) -> dict | None:
    try:
        obj = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    return obj if isinstance(obj, dict) else None


class SampleTranslator:
    """Turns samples under one prefix into records.

    Args:
        prefix: the key prefix ``P`` recorded.
        views: the Foxglove view builder (default: on the packaged scene model).
    """

    def __init__(self, prefix: str, views: FoxgloveViews | None = None):
        self.layout = ChannelLayout(prefix)
        self.keys = self.layout.keys
        self.views = views or FoxgloveViews()
        self.blanket: Blanket | None = None  # from the latest P/sim/info
        #: The other arms' keys from the latest ``P/sim/info`` (``arm_channels``): key -> ("tm" | "tc", kind or name).
        self.arm_keys: dict[str, tuple[str, str]] | None = None
        #: Their bases and tips from it (``arm_poses``): key of their joint states -> (arm, world_T_base, tip (m)).
        self.arm_poses: dict[str, tuple[str, np.ndarray, float]] = {}
        self._held: list[tuple] = []

    # -- entry points ------------------------------------------------------------------------
    def sample(
        self, key: str, payload: bytes, attachment: bytes | None, encoding: str, received_ns: int
    ) -> Translation:
        """The records of a sample received on ``key`` at ``received_ns`` (Unix ns)."""
        head = self.keys.prefix + "/"
        rest = key[len(head) :] if key.startswith(head) else None
        out = Translation()
        try:
            if rest is None:
                raise telemetry.BadSample(f"not under {head}")
            if rest.startswith("arm/") and key not in (self.arm_keys or {}):
                if self.arm_keys is None and len(self._held) < MAX_HELD_SAMPLES:
                    self._held.append((key, payload, attachment, encoding, received_ns))
                    out.written = 0
                    return out
                raise telemetry.BadSample("not a key of an arm P/sim/info lists")
            if key in (self.arm_keys or {}):
                self._arm_sample(key, payload, received_ns, out)
            elif rest.startswith("tm/camera/"):
                self._camera(rest[len("tm/camera/") :], payload, attachment, received_ns, out)
            elif rest.startswith("tm/") and rest[3:] in telemetry.JSON_KINDS:
                self._telemetry(rest[3:], payload, received_ns, out)
            elif rest.startswith("tc/") and rest[3:] in TELECOMMANDS.names:
                self._telecommand(rest[3:], payload, received_ns, out)
            elif key in (self.keys.sim_link, self.keys.sim_reset):
                self._control(key, payload, received_ns, out)
            else:
                raise telemetry.BadSample("a key outside the contract")
        except telemetry.BadSample as exc:
            self._raw(key, str(exc), payload, attachment, encoding, received_ns, out)
        return out

    def sim_info(self, payload: bytes, received_ns: int) -> Translation:
        """A ``P/sim/info`` reply (received at ``received_ns``): recorded, and its blanket kept for the scene."""
        info = _json_object(payload)
        out = Translation()
        if info is None:
            self._raw(self.keys.sim_info, "reply is not a JSON object", payload, None, "", received_ns, out)
            return out
        with contextlib.suppress(KeyError, TypeError, ValueError):  # no scene box then; the info is recorded
            self.blanket = Blanket.from_json(info["blanket"])
        self.arm_keys = arm_channels(info, self.keys.prefix)
        self.arm_poses = arm_poses(info, self.keys.prefix)
        out.records.append(Record(self.layout.sim_info(), payload, received_ns, received_ns))
        held, self._held = self._held, []
        for sample in held:
            out.records.extend(self.sample(*sample).records)
        out.written += len(held)
        return out

    def flush(self) -> Translation:
        """The samples still held (no ``P/sim/info`` came), recorded raw: at the end of a recording."""
        held, self._held = self._held, []
        out = Translation(written=len(held))
        for key, payload, attachment, encoding, received_ns in held:
            self._raw(key, "no P/sim/info named its arm", payload, attachment, encoding, received_ns, out)
        return out

    # -- kinds -------------------------------------------------------------------------------
    def _arm_sample(self, key: str, payload: bytes, received_ns: int, out: Translation) -> None:
        """A sample on another arm's key: its kind's checks and schema, on its own key; no Foxglove view."""
        direction, name = self.arm_keys[key]
        if direction == "tc":
            self._telecommand(name, payload, received_ns, out, self.layout.arm_telecommand(key, name))
            return
        body = telemetry.parse_json_sample(name, payload)  # BadSample: recorded raw
        publish_ns, seq = _stamp_ns(body["stamp"], received_ns), _sequence(body["seq"])
        out.records.append(Record(self.layout.arm_telemetry(key, name), payload, received_ns, publish_ns, seq))
        if name == "joint_states" and key in self.arm_poses:
            arm, world_T_base, tip_m = self.arm_poses[key]
            for view, message in (
                ("joint_states", self.views.joint_states(body)),
                ("tf", self.views.arm_frame_transforms(arm, body, world_T_base, tip_m)),
            ):
                spec = self.layout.foxglove(f"arm/{arm}/{view}", type(message))
                out.records.append(Record(spec, message.encode(), received_ns, publish_ns, seq))

    def _telemetry(self, kind: str, payload: bytes, received_ns: int, out: Translation) -> None:
        body = telemetry.parse_json_sample(kind, payload)  # BadSample: recorded raw
        publish_ns, seq = _stamp_ns(body["stamp"], received_ns), _sequence(body["seq"])
        out.records.append(Record(self.layout.telemetry(kind), payload, received_ns, publish_ns, seq))

        def view(name: str, message) -> None:
            spec = self.layout.foxglove(name, type(message))
            out.records.append(Record(spec, message.encode(), received_ns, publish_ns, seq))

        if kind == "joint_states":
            view("joint_states", self.views.joint_states(body))
            view("tf", self.views.frame_transforms(body))
        elif kind == "blanket":
            view("scene", self.views.scene_update(body["cuts"], body["stamp"], self.blanket))
        elif kind == "tool" and (body["in_hand"] is None or body["in_hand"] in TOOL_NAMES):
            self.views.tool_in_hand = body["in_hand"]  # dh_6 is its tip from the next joint state on
        elif kind == "events":
            view("log", self.views.log(body))
            out.wants_info = body["code"] in INFO_EVENTS

    def _camera(self, name: str, jpeg: bytes, attachment: bytes | None, received_ns: int, out: Translation) -> None:
        meta = telemetry.check_camera_frame(name, jpeg, attachment)  # BadSample: recorded raw
        publish_ns, seq = _stamp_ns(meta["stamp"], received_ns), _sequence(meta["seq"])
        image = self.views.compressed_image(name, jpeg, meta["stamp"])
        out.records.append(Record(self.layout.camera_attachment(name), attachment, received_ns, publish_ns, seq))
        out.records.append(Record(self.layout.camera(name), image.encode(), received_ns, publish_ns, seq))

    def _telecommand(self, name: str, payload: bytes, received_ns: int, out: Translation, spec=None) -> None:
        body = _json_object(payload)
        if body is None:
            raise telemetry.BadSample("telecommand payload is not a JSON object")
        publish_ns = _stamp_ns(body.get("stamp"), received_ns)
        spec = spec or self.layout.telecommand(name)
        out.records.append(Record(spec, payload, received_ns, publish_ns, _sequence(body.get("seq"))))

    def _control(self, key: str, payload: bytes, received_ns: int, out: Translation) -> None:
        out.wants_info = True
        if key == self.keys.sim_reset:
            body = dumps({"payload_bytes": len(payload)})
            out.records.append(Record(self.layout.sim_reset(), body, received_ns, received_ns))
            return
        if _json_object(payload) is None:
            raise telemetry.BadSample("link update is not a JSON object")
        out.records.append(Record(self.layout.sim_link(), payload, received_ns, received_ns))

    def _raw(
        self,
        key: str,
        reason: str,
        payload: bytes,
        attachment: bytes | None,
        encoding: str,
        received_ns: int,
        out: Translation,
    ) -> None:
        body = {
            "key": key,
            "reason": reason,
            "encoding": encoding,
            "payload_base64": base64.b64encode(payload).decode("ascii"),
            "attachment_base64": None if attachment is None else base64.b64encode(attachment).decode("ascii"),
        }
        out.records.append(Record(self.layout.raw(), dumps(body), received_ns, received_ns))


def arm_channels(info: dict, prefix: str) -> dict[str, tuple[str, str]]:
    """The other arms' keys in a ``P/sim/info`` reply (``arms[].keys``, full keys), each as ``("tm", kind)`` for
    ``…/tm/<kind>`` of a JSON telemetry kind or ``("tc", name)`` for ``…/tc/<name>`` of a registered telecommand;
    the first arm's (under ``P/tm/``, ``P/tc/``: recorded as ever) and anything else left out."""
    found: dict[str, tuple[str, str]] = {}
    arms = info.get("arms")
    for arm in arms if isinstance(arms, list) else []:
        keys = arm.get("keys") if isinstance(arm, dict) else None
        for key in keys.values() if isinstance(keys, dict) else []:
            if not isinstance(key, str) or not key.startswith(f"{prefix}/arm/"):
                continue
            head, _, name = key.rpartition("/")
            if head.endswith("/tm") and name in telemetry.JSON_KINDS:
                found[key] = ("tm", name)
            elif head.endswith("/tc") and name in TELECOMMANDS.names:
                found[key] = ("tc", name)
    return found


def arm_poses(info: dict, prefix: str) -> dict[str, tuple[str, np.ndarray, float]]:
    """The other arms' bases and tips in a ``P/sim/info`` reply, by the key of their joint states: ``(name,
    world_T_base (4x4), tip beyond the flange (m): the grapple's length, 0 without one)``; an entry that does not
    say them is left out (its joint states are recorded all the same, without a Foxglove view)."""
    found = {}
    for arm in info["arms"] if arm_channels(info, prefix) else []:
        with contextlib.suppress(AttributeError, KeyError, TypeError, ValueError):
            key = arm["keys"]["joint_states"]
            if arm_channels({"arms": [arm]}, prefix).get(key) == ("tm", "joint_states"):
                length = float((arm.get("grapple") or {}).get("length_m", 0.0))
                found[key] = (str(arm["name"]), world_T_from(arm["base"]["position"], arm["base"]["wxyz"]), length)
    return found
