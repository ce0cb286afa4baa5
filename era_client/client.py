"""``TeleopClient``: the scripted ground client that tests, examples, users' scripts and the console share.

It speaks only the wire contract (docs/protocol.md): it subscribes to ``P/tm/**`` (and the other arms'
``P/arm/<arm>/tm/joint_states`` and ``…/tm/grapple``), queries ``P/sim/**`` and puts telecommands on ``P/tc/**``
(another arm's on ``P/arm/<arm>/tc/**``: ``arm=`` on ``move_joints``, ``stop``, the authority requests;
``grapple``). It keeps
the latest sample of every kind of telemetry with the wall time it arrived, tracks the commands it sent
until the sim answers them, and is thread safe: Zenoh callbacks write under a lock, readers get copies.

Every telemetry sample is checked first (``era_common.wire.telemetry``, the checks next to the
messages): a malformed one (not a JSON object, a wrong type or length, NaN, a huge list,
a payload that is no JPEG…) is dropped, never stored nor passed to listeners, and counted per key
with its last reason (``bad_samples()``).
Keys under ``P/tm/`` that the contract does not define are ignored: newer servers may add some.

Telemetry getters (``state()``, ``task()``, ``blanket()``, ``events()``, listeners) return the
checked JSON bodies as dicts, wire names and all, for scripts; the typed messages of
``era_common.wire`` read them (``Event.from_json(body)``, ``Frame.attachment``), and the
client reads the events it matches to its commands through them. Telecommands are built from the
typed classes of ``era_common.wire`` (``JointsCommand``…), so the payload is the contract's.

Control-plane queries come in two forms: ``info()``, ``link()``, ``authority()``,
``claim_authority()`` and ``release_authority()`` return the reply's JSON object as a dict, as
scripts have read it; ``sim_info()``, ``link_settings()``, ``authority_state()`` and
``request_authority()`` return the typed message (``SimInfo``, ``LinkSettings``,
``AuthorityState``, ``AuthorityReply``), checked first: a reply without the message's shape
raises ``BadReply``.

Example:
    >>> with TeleopClient() as client:
    ...     client.wait_for(lambda c: c.state() is not None, timeout=10)
    ...     seq = client.move_joints([0.1, 0, 0, 0, 0, 0])
    ...     client.wait_for_event(ref_seq=seq, timeout=10)
"""

from __future__ import annotations

import getpass
import json
import logging
import os
import random
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Literal, TypeVar

import numpy as np
import zenoh

from era_common.arms import ARM_NAMES, FIRST_ARM, HOLDER_ARM, arm_keys
from era_common.link_settings import LinkSettings
from era_common.wire import (
    AuthorityReply,
    AuthorityRequest,
    AuthorityState,
    BadReply,
    CameraAttachment,
    CutAbortCommand,
    CutResumeCommand,
    CutStartCommand,
    Event,
    FoldCommand,
    GrappleCommand,
    GrappleState,
    HeartbeatCommand,
    JointsCommand,
    Keys,
    ProcedureAbortCommand,
    ProcedureGoCommand,
    ProcedureLoadCommand,
    ProcedureSkipCommand,
    ProcedureStartCommand,
    SimInfo,
    StopCommand,
    TelecommandMessage,
    ToolChangeCommand,
    ToolPoseCommand,
    dumps,
    read_reply,
    telemetry,
)
from era_common.zenoh_session import DEFAULT_ENDPOINT, ZenohOptions

__all__ = [
    "EVENT_HISTORY",
    "LOG_EVERY_S",
    "MAX_BAD_KEYS",
    "MAX_CAMERAS",
    "OTHER_KEYS",
    "BadReply",
    "BadSamples",
    "Frame",
    "SentCommand",
    "TeleopClient",
    "default_operator_id",
]

Reply = TypeVar("Reply")

# The name it logged under inside console/, kept: users' logging configurations name it.
log = logging.getLogger("era.console.client")

EVENT_HISTORY = 1000
#: The other arms' telemetry kinds kept (``P/arm/<arm>/tm/<kind>``): their joint states and grapple state.
ARM_KINDS = ("joint_states", GrappleState.kind)
#: While it holds command authority a client sends a heartbeat this often (s): ``P/tc/heartbeat``.
HEARTBEAT_PERIOD_S = 1.0
#: Distinct camera names kept (frames of further names are bad samples: a stranger could invent many).
MAX_CAMERAS = 16
#: Distinct keys counted in ``bad_samples()``; bad samples on further keys count under ``OTHER_KEYS``.
MAX_BAD_KEYS = 32
OTHER_KEYS = "(other keys)"
#: A key's bad samples, and a failing listener, are logged at most once per this many seconds.
LOG_EVERY_S = 60.0


@dataclass(frozen=True)
class Frame:
    """The latest JPEG of one camera, its attachment metadata and its arrival time (wall s)."""

    camera: str
    jpeg: bytes
    meta: dict
    received_s: float

    @property
    def attachment(self) -> CameraAttachment:
        """The attachment as a typed message (``meta`` is the same as a dict)."""
        return CameraAttachment.from_json(self.meta)

    @property
    def age_s(self) -> float:
        """Telemetry age of the frame now: ``time.time() - stamp``."""
        return time.time() - float(self.attachment.stamp)


@dataclass(frozen=True)
class BadSamples:
    """The telemetry samples dropped on one key: how many, the last one's reason, when (wall s)."""

    count: int
    last_reason: str
    last_s: float


@dataclass
class SentCommand:
    """A telecommand this client sent, with what the link lets it expect (wall s)."""

    key: str
    seq: int
    stamp: float
    payload: dict
    reaches_arm_s: float | None = None  # stamp + up delay, when the link settings were known
    confirmable_s: float | None = None  # reaches_arm_s + down delay: earliest confirming telemetry
    answer: dict | None = None  # the accepted/rejected event, once it came down

    @property
    def in_flight(self) -> bool:
        return self.answer is None


@dataclass
class _Rate:
    """Arrival rate estimate over a sliding window of arrival times."""

    window_s: float = 2.0
    arrivals: deque = field(default_factory=lambda: deque(maxlen=256))

    def add(self, t: float) -> None:
        self.arrivals.append(t)

    def hz(self, now: float) -> float:
        recent = [t for t in self.arrivals if now - t <= self.window_s]
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-9)


def default_operator_id() -> str:
    """``user@host:pid/xxxx``: readable in the console, unique per client (xxxx is random)."""
    return f"{getpass.getuser()}@{socket.gethostname()}:{os.getpid()}/{random.randrange(16**4):04x}"[-64:]


class TeleopClient:
    """A Zenoh client of one arm's sim server.

    Args:
        options: how to open the session (default: peer, connect to ``tcp/127.0.0.1:7447``).
        prefix: key prefix ``P``.
        session: an already open session to use instead (it is then not closed by ``close()``).
        operator: the operator id sent with every telecommand (command authority); default
            ``user@host:pid/xxxx``.
    """

    def __init__(
        self,
        options: ZenohOptions | None = None,
        prefix: str = "era",
        session: zenoh.Session | None = None,
        operator: str | None = None,
    ):
        self.keys = Keys(prefix)
        self.operator = operator or default_operator_id()
        self._own_session = session is None
        opts = options or ZenohOptions(mode="peer", connect=[DEFAULT_ENDPOINT])
        self._session = session if session is not None else opts.open()
        self._cond = threading.Condition()
        self._latest: dict[str, tuple[dict, float]] = {}
        self._frames: dict[str, Frame] = {}
        self._rates: dict[str, _Rate] = {}
        self._events: deque[dict] = deque(maxlen=EVENT_HISTORY)
        self._event_count = 0
        self._sent: dict[tuple[str, int], SentCommand] = {}
        self._sent_order: deque[tuple[str, int]] = deque(maxlen=500)
        self._listeners: list[Callable[[str, dict], None]] = []
        self._bad: dict[str, BadSamples] = {}
        self._logged_s: dict[object, tuple[float, int]] = {}  # what -> (last logged at, count then)
        self._seq = random.randrange(1 << 30)
        self._link_cache: dict | None = None
        self._subscriber = self._session.declare_subscriber(self.keys.telemetry, self._on_sample)
        #: The other arms' telemetry (``P/arm/<arm>/tm/<kind>`` of ``ARM_KINDS``), kept as kind ``arm/<arm>/<kind>``.
        self._arm_subscriber = self._session.declare_subscriber(f"{self.keys.prefix}/arm/*/tm/*", self._on_arm_sample)
        self._closed = False
        self._heartbeat: threading.Thread | None = None  # while this client holds command authority
        self._heartbeat_stop = threading.Event()

    # -- lifecycle ---------------------------------------------------------------------------
    @property
    def session(self) -> zenoh.Session:
        """The Zenoh session the client uses (its own, or the one it was given): for scripts and tools
        that put or get raw payloads beside the client (a recorder tap, a malformed sample in a test).

        Do not close it: ``close()`` does, when the client opened it.
        """
        return self._session

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop_heartbeat()
        self._subscriber.undeclare()
        self._arm_subscriber.undeclare()
        if self._own_session:
            self._session.close()

    def __enter__(self) -> TeleopClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- telemetry in ------------------------------------------------------------------------
    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Zenoh's callback thread: nothing may escape from here.
        try:
            self._take_sample(sample)
        except Exception:
            if self._log_due("take_sample") is not None:
                log.exception("telemetry sample on %s not handled", telemetry.shown_key(str(sample.key_expr)))

    def _on_arm_sample(self, sample: zenoh.Sample) -> None:
        """Another arm's telemetry (Zenoh's callback thread): its joint states and its grapple state (``ARM_KINDS``),
        checked as the first arm's kinds, kept under ``arm/<arm>/<kind>`` (``state(arm=...)``,
        ``grapple_state(arm=...)``); other kinds and arms not in the registry (``era_common.arms``) are ignored."""
        key = str(sample.key_expr)
        try:
            arm, _tm, name = key[len(self.keys.prefix) + len("/arm/") :].split("/", 2)
            if name not in ARM_KINDS or arm not in ARM_NAMES or arm == FIRST_ARM:
                return  # only the registry's other arms: a made-up name must not grow what is kept
            kind = f"arm/{arm}/{name}"
            try:
                if len(sample.payload) > telemetry.JSON_KINDS[name].max_bytes:
                    raise telemetry.BadSample(f"payload of {len(sample.payload)} bytes exceeds the limit")
                body = telemetry.parse_json_sample(name, sample.payload.to_bytes())
            except telemetry.BadSample as exc:
                self._count_bad(key, str(exc), time.time())
                return
            with self._cond:
                self._latest[kind] = (body, time.time())
                self._rates.setdefault(kind, _Rate()).add(time.time())
                self._cond.notify_all()
            self._notify(kind, body)
        except Exception:
            if self._log_due("take_arm_sample") is not None:
                log.exception("telemetry sample on %s not handled", telemetry.shown_key(key))

    def _take_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        now = time.time()
        kind = key[len(self.keys.prefix) + len("/tm/") :]
        try:
            if kind.startswith("camera/"):
                camera = kind[len("camera/") :]
                if len(sample.payload) > telemetry.MAX_JPEG_BYTES:  # refused before it is copied
                    raise telemetry.BadSample(f"JPEG of {len(sample.payload)} bytes exceeds the limit")
                attachment = None if sample.attachment is None else sample.attachment.to_bytes()
                jpeg = sample.payload.to_bytes()
                meta = telemetry.check_camera_frame(camera, jpeg, attachment)
            elif kind in telemetry.JSON_KINDS:
                if len(sample.payload) > telemetry.JSON_KINDS[kind].max_bytes:
                    raise telemetry.BadSample(f"payload of {len(sample.payload)} bytes exceeds the limit")
                body = telemetry.parse_json_sample(kind, sample.payload.to_bytes())
            else:
                return  # not in the contract (perhaps a newer server's): ignored, see the module docstring
        except telemetry.BadSample as exc:
            self._count_bad(key, str(exc), now)
            return
        if kind.startswith("camera/"):
            with self._cond:
                full = camera not in self._frames and len(self._frames) >= MAX_CAMERAS
                if not full:
                    self._frames[camera] = Frame(camera, jpeg, meta, now)
                    self._rates.setdefault(kind, _Rate()).add(now)
                    self._cond.notify_all()
            if full:
                self._count_bad(key, f"more than {MAX_CAMERAS} cameras", now)
            else:
                self._notify(kind, meta)
            return
        with self._cond:
            self._latest[kind] = (body, now)
            self._rates.setdefault(kind, _Rate()).add(now)
            if kind == "events":
                self._events.append(body)
                self._event_count += 1
                event = Event.from_json(body)
                sent = None if event.ref is None else self._sent.get((event.ref.key, event.ref.seq))
                if sent is not None and event.code in ("accepted", "rejected"):
                    sent.answer = body
            self._cond.notify_all()
        self._notify(kind, body)

    def _count_bad(self, key: str, reason: str, now: float) -> None:
        """Count a dropped sample on ``key``; log the first, then at most once per ``LOG_EVERY_S``."""
        with self._cond:
            if key not in self._bad and len(self._bad) >= MAX_BAD_KEYS:
                key = OTHER_KEYS
            previous = self._bad.get(key)
            count = 1 if previous is None else previous.count + 1
            self._bad[key] = BadSamples(count, reason, now)
            due = self._log_due(("bad", key), count)
            self._cond.notify_all()
        if due is None:
            return
        if count == 1:
            log.warning(
                "dropped a bad telemetry sample on %s: %s (more on this key are logged once a minute)",
                telemetry.shown_key(key),
                reason,
            )
        else:
            log.warning(
                "dropped %d more bad telemetry samples on %s (%d in all), the last: %s",
                due,
                telemetry.shown_key(key),
                count,
                reason,
            )

    def _log_due(self, what: object, count: int = 0) -> int | None:
        """Rate limit: the count since ``what`` was last logged, when it is due again; else None."""
        now = time.monotonic()
        with self._cond:
            last = self._logged_s.get(what)
            if last is not None and now - last[0] < LOG_EVERY_S:
                return None
            if len(self._logged_s) > 4 * MAX_BAD_KEYS:  # listeners come and go: bound the table
                self._logged_s.clear()
            self._logged_s[what] = (now, count)
            return count - (0 if last is None else last[1])

    def bad_samples(self) -> dict[str, BadSamples]:
        """The telemetry dropped so far, per key (``P/tm/...``): ``{key: BadSamples(count, last_reason, last_s)}``.

        At most ``MAX_BAD_KEYS`` keys; bad samples on further keys count under ``OTHER_KEYS``.
        """
        with self._cond:
            return dict(self._bad)

    def _notify(self, kind: str, body: dict) -> None:
        for listener in list(self._listeners):
            try:
                listener(kind, body)
            except Exception:  # a script's bug must not stop the client from taking telemetry
                if self._log_due(("listener", id(listener))) is not None:
                    log.exception("telemetry listener %r failed on %s (logged once a minute)", listener, kind)

    def add_listener(self, callback: Callable[[str, dict], None]) -> None:
        """Call ``callback(kind, body)`` from Zenoh's thread for every stored sample (kind:
        ``joint_states``, ``camera/tool`` (body = attachment), ``task``, ``blanket``, ``events``, …, and another
        arm's as ``arm/<arm>/joint_states`` and ``arm/<arm>/grapple``).

        Keep it quick, and do not change ``body``: it is the stored sample. An exception it raises is
        logged (once a minute) and does not stop the others or the client."""
        self._listeners.append(callback)

    def remove_listener(self, callback: Callable[[str, dict], None]) -> None:
        self._listeners.remove(callback)

    def latest(self, kind: str) -> dict | None:
        """The latest telemetry body of a kind (``joint_states``, ``task``, ``blanket``, ``events``)."""
        with self._cond:
            item = self._latest.get(kind)
            return None if item is None else item[0]

    def state(self, arm: str = FIRST_ARM) -> dict | None:
        """The latest ``P/tm/joint_states`` body (another arm's: ``P/arm/<arm>/tm/joint_states``, same shape)."""
        return self.latest("joint_states" if arm == FIRST_ARM else f"arm/{arm}/joint_states")

    def grapple_state(self, arm: str = HOLDER_ARM) -> dict | None:
        """The latest ``P/arm/<arm>/tm/grapple`` body of an arm with a grapple (``holding``, ``misalignment``,
        ``last``, ``approach``); None before any (an older server sends none)."""
        return self.latest(f"arm/{arm}/{GrappleState.kind}")

    def task(self) -> dict | None:
        return self.latest("task")

    def blanket(self) -> dict | None:
        return self.latest("blanket")

    def latest_frame(self, camera: str) -> Frame | None:
        with self._cond:
            return self._frames.get(camera)

    def telemetry_age(self, kind: str = "joint_states") -> float | None:
        """``time.time() - stamp`` of the latest sample of ``kind`` (s), or None before any."""
        if kind.startswith("camera/"):
            frame = self.latest_frame(kind[len("camera/") :])
            return None if frame is None else frame.age_s
        body = self.latest(kind)
        return None if body is None else time.time() - float(body["stamp"])

    def since_last(self, kind: str = "joint_states") -> float | None:
        """Wall seconds since the latest sample of ``kind`` arrived (None before any)."""
        with self._cond:
            if kind.startswith("camera/"):
                frame = self._frames.get(kind[len("camera/") :])
                return None if frame is None else time.time() - frame.received_s
            item = self._latest.get(kind)
            return None if item is None else time.time() - item[1]

    def rate_hz(self, kind: str) -> float:
        """Arrival rate of a kind over the last 2 s (Hz)."""
        with self._cond:
            rate = self._rates.get(kind)
            return 0.0 if rate is None else rate.hz(time.time())

    def events(self, last: int | None = None) -> list[dict]:
        """The latest events (oldest first), at most ``last`` of them."""
        with self._cond:
            items = list(self._events)
        return items if last is None else items[-last:]

    def wait_for(self, predicate: Callable[[TeleopClient], bool], timeout: float) -> None:
        """Wait until ``predicate(self)`` is true, re-checked on every sample; raise ``TimeoutError``."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                # The predicate calls back into locked getters: Condition's RLock makes that safe.
                if predicate(self):
                    return
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"condition not met within {timeout} s")
                self._cond.wait(min(remaining, 0.1))

    def wait_for_event(
        self,
        code: str | Iterable[str] | None = None,
        ref_seq: int | None = None,
        timeout: float = 10.0,
        after: int | None = None,
    ) -> dict:
        """Wait for an event matching ``code`` and/or ``ref.seq`` that arrives after ``after``
        (an ``event_count`` value; default: look at the whole history). Return it."""
        codes = {code} if isinstance(code, str) else (set(code) if code is not None else None)
        start = 0 if after is None else after

        def match(e: dict) -> bool:
            if codes is not None and e.get("code") not in codes:
                return False
            return ref_seq is None or (e.get("ref") or {}).get("seq") == ref_seq

        found: list[dict] = []

        def predicate(c: TeleopClient) -> bool:
            history = list(c._events)
            skip = max(0, len(history) - (c._event_count - start))
            found[:] = [e for e in history[skip:] if match(e)]
            return bool(found)

        self.wait_for(predicate, timeout)
        return found[0]

    @property
    def event_count(self) -> int:
        with self._cond:
            return self._event_count

    # -- control plane -----------------------------------------------------------------------
    def _query(self, key: str, timeout: float, body: dict | None = None) -> bytes:
        payload = None if body is None else dumps(body)
        for reply in self._session.get(key, timeout=timeout, payload=payload):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        raise TimeoutError(f"no reply to {key} within {timeout} s (is the sim server running?)")

    def _checked_query(
        self, cls: type[Reply], key: str, timeout: float, body: dict | None = None
    ) -> tuple[dict, Reply]:
        """A control-plane reply checked by the wire's validator (``read_reply``): its JSON object and
        its typed message; ``BadReply`` (naming the message and the field) when it does not fit."""
        raw = self._query(key, timeout, body)
        try:
            obj = json.loads(raw)
        except ValueError as exc:  # JSONDecodeError, invalid UTF-8, integers beyond the digit limit
            raise BadReply(f"{cls.__name__}: the reply is not UTF-8 JSON: {str(exc)[:120]}") from None
        try:
            return obj, read_reply(cls, obj)
        except BadReply as exc:
            raise BadReply(f"{cls.__name__}: {exc}") from None

    def info(self, timeout: float = 5.0) -> dict:
        """The ``P/sim/info`` reply (joints, D-H table, cameras, blanket, link, rates)."""
        return self._sim_info(timeout)[0]

    def _sim_info(self, timeout: float) -> tuple[dict, SimInfo]:
        info, typed = self._checked_query(SimInfo, self.keys.sim_info, timeout)
        with self._cond:
            self._link_cache = info.get("link")
        return info, typed

    def link(self, timeout: float = 5.0) -> dict:
        """Current link settings ``{"up_delay_s", "down_delay_s", "jitter_s", "loss"}``."""
        return self._link(timeout)[0]

    def _link(self, timeout: float) -> tuple[dict, LinkSettings]:
        link, typed = self._checked_query(LinkSettings, self.keys.sim_link, timeout)
        with self._cond:
            self._link_cache = link
        return link, typed

    def sim_info(self, timeout: float = 5.0) -> SimInfo:
        """The ``P/sim/info`` reply as a checked ``SimInfo`` (``info()`` is the same as a dict)."""
        return self._sim_info(timeout)[1]

    def link_settings(self, timeout: float = 5.0) -> LinkSettings:
        """The ``P/sim/link`` reply as a checked ``LinkSettings`` (``link()`` is the same as a dict)."""
        return self._link(timeout)[1]

    def set_link(self, **fields: float) -> None:
        """Change the link (any of ``up_delay_s``, ``down_delay_s``, ``jitter_s``, ``loss``); immediate."""
        self._session.put(self.keys.sim_link, dumps(fields))
        with self._cond:
            if self._link_cache is not None:
                self._link_cache = self._link_cache | fields

    def reset(self) -> None:
        """Arm home, blanket uncut, link queues emptied (immediate)."""
        self._session.put(self.keys.sim_reset, b"{}")

    def authority(self, timeout: float = 5.0) -> dict:
        """Who holds command authority: ``{"holder": id or None, "since": stamp or None}``."""
        return self._checked_query(AuthorityState, self.keys.sim_authority, timeout)[0]

    def authority_state(self, timeout: float = 5.0) -> AuthorityState:
        """Who holds command authority, as a checked ``AuthorityState`` (``authority()`` as a dict)."""
        return self._checked_query(AuthorityState, self.keys.sim_authority, timeout)[1]

    def claim_authority(self, force: bool = False, timeout: float = 5.0, arm: str = FIRST_ARM) -> dict:
        """Claim command authority over ``arm`` for ``self.operator`` (``force``: take it from its holder).

        Returns the reply ``{"holder", "since", "granted", "message", "arms"}`` (``holder``: the first arm's;
        ``arms``: every arm's).
        """
        return self._authority_request("claim", force, timeout, arm)[0]

    def release_authority(self, timeout: float = 5.0, arm: str = FIRST_ARM) -> dict:
        """Release command authority over ``arm`` (``self.operator``'s); returns the reply as ``claim_authority``."""
        return self._authority_request("release", False, timeout, arm)[0]

    def request_authority(
        self, action: Literal["claim", "release"], force: bool = False, timeout: float = 5.0, arm: str = FIRST_ARM
    ) -> AuthorityReply:
        """Claim (``force``: from its holder) or release command authority over ``arm`` for ``self.operator``;
        the reply as a checked ``AuthorityReply`` (``granted``, ``message``, the holder after it)."""
        return self._authority_request(action, force, timeout, arm)[1]

    def arm_holder(self, arm: str, timeout: float = 5.0) -> str | None:
        """Who holds command authority over ``arm`` (None: nobody, or a server without per-arm authority)."""
        state = self.authority_state(timeout)
        return next((a.holder for a in state.arms or () if a.arm == arm), None)

    def _authority_request(
        self, action: Literal["claim", "release"], force: bool, timeout: float, arm: str = FIRST_ARM
    ) -> tuple[dict, AuthorityReply]:
        request = AuthorityRequest(
            action=action,
            operator=self.operator,
            force=force if action == "claim" else None,
            arm=None if arm == FIRST_ARM else arm,  # the first arm's request as before there were two
        )
        body, reply = self._checked_query(AuthorityReply, self.keys.sim_authority, timeout, request.to_json())
        if arm != FIRST_ARM:
            return body, reply  # the heartbeat is the first arm's (its procedure's ground)
        if reply.holder == self.operator:
            self._start_heartbeat()
        else:
            self._stop_heartbeat()
        return body, reply

    # -- the holder's heartbeat (P/tc/heartbeat: a running procedure holds when it stops) ---------
    def _start_heartbeat(self) -> None:
        if self._heartbeat is not None and self._heartbeat.is_alive():
            return
        self._heartbeat_stop.clear()
        self._heartbeat = threading.Thread(target=self._beat, name="era-heartbeat", daemon=True)
        self._heartbeat.start()

    def _stop_heartbeat(self) -> None:
        self._heartbeat_stop.set()
        if self._heartbeat is not None and self._heartbeat is not threading.current_thread():
            self._heartbeat.join(timeout=2.0)
        self._heartbeat = None

    def _beat(self) -> None:
        """One ``P/tc/heartbeat`` every ``HEARTBEAT_PERIOD_S`` while this client holds authority (not
        tracked as a sent command: nobody answers it)."""
        key = self.keys.tc(HeartbeatCommand)
        while not self._heartbeat_stop.is_set():
            with self._cond:
                self._seq += 1
                seq = self._seq
            payload = HeartbeatCommand(seq=seq, stamp=time.time(), operator=self.operator).to_json()
            try:
                self._session.put(key, dumps(payload))
            except Exception as exc:  # a closing session: the heartbeat ends with it
                log.debug("heartbeat not sent: %s", exc)
                return
            self._heartbeat_stop.wait(HEARTBEAT_PERIOD_S)

    # -- a replay's controls (era-replay, under its own prefix) ----------------------------------
    def replay_status(self, timeout: float = 2.0) -> dict:
        """A replay's ``R/replay/status``: ``state`` (playing, paused, finished), ``position_s``,
        ``start_s``, ``end_s``, ``duration_s``, ``speed``, ``loop``, ``file``, ``messages``.

        Raises:
            TimeoutError: nothing answers (no replay under this prefix).
            BadReply: the answer is not a JSON object with a ``state`` and a numeric ``position_s``.
        """
        raw = self._query(self.keys.replay_status, timeout)
        try:
            status = json.loads(raw)
        except ValueError as exc:
            raise BadReply(f"replay status: the reply is not UTF-8 JSON: {str(exc)[:120]}") from None
        if not isinstance(status, dict) or not isinstance(status.get("state"), str):
            raise BadReply("replay status: not an object with a state")
        for name in ("position_s", "duration_s", "speed"):
            value = status.get(name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise BadReply(f"replay status: {name} is not a number")
        return status

    def _replay_control(self, body: dict) -> None:
        self._session.put(self.keys.replay_control, dumps(body))

    def pause_replay(self) -> None:
        """Pause a replay (``R/replay/control``; nothing goes out until resumed)."""
        self._replay_control({"action": "pause"})

    def resume_replay(self) -> None:
        """Resume a paused replay."""
        self._replay_control({"action": "resume"})

    def set_replay_speed(self, speed: float) -> None:
        """Play a replay at ``speed`` (× recorded time, above 0); the replay logs and ignores others."""
        self._replay_control({"action": "speed", "speed": float(speed)})

    def seek_replay(self, position_s: float) -> None:
        """Move a replay's playhead to ``position_s`` (s from the recording's first message)."""
        self._replay_control({"action": "seek", "position_s": float(position_s)})

    # -- telecommands ------------------------------------------------------------------------
    def _send(self, command: type[TelecommandMessage], arm: str = FIRST_ARM, **fields) -> int:
        """Send one telecommand of class ``command`` to ``arm`` (its own fields given; seq, stamp and operator
        added): on ``P/tc/<name>`` for the first arm, ``P/arm/<arm>/tc/<name>`` for another."""
        with self._cond:
            self._seq += 1
            seq = self._seq
            link = self._link_cache
        stamp = time.time()
        key = (self.keys if arm == FIRST_ARM else arm_keys(arm, self.keys.prefix)).tc(command)
        payload = command(seq=seq, stamp=stamp, operator=self.operator, **fields).to_json()
        sent = SentCommand(key, seq, stamp, payload)
        if link is not None:
            sent.reaches_arm_s = stamp + float(link["up_delay_s"])
            sent.confirmable_s = sent.reaches_arm_s + float(link["down_delay_s"])
        with self._cond:
            if len(self._sent_order) == self._sent_order.maxlen:
                self._sent.pop(self._sent_order[0], None)
            self._sent_order.append((key, seq))
            self._sent[(key, seq)] = sent
        self._session.put(key, dumps(payload))
        return seq

    def send_raw(self, name: str, payload: bytes) -> None:
        """Put raw bytes on ``P/tc/<name>`` (for tests of the server's validation)."""
        self._session.put(f"{self.keys.prefix}/tc/{name}", payload)

    def move_joints(self, q_rad: Iterable[float], arm: str = FIRST_ARM) -> int:
        """Send new joint targets (rad) to ``arm``; return the command's ``seq``."""
        return self._send(JointsCommand, arm, position_rad=np.array([float(v) for v in q_rad]))

    def move_tool(
        self,
        position: Iterable[float],
        wxyz: Iterable[float],
        path: Literal["joint", "line"] = "joint",
        speed: float | None = None,
        angular_speed_dps: float | None = None,
        joints: Iterable[float] | None = None,
    ) -> int:
        """Move the blade tip to a pose (``P/tc/tool_pose``): ``position`` (world = arm base frame, m),
        ``wxyz`` (unit quaternion, scalar first); ``path`` ``joint`` (optionally to your own IK solution
        ``joints``, rad) or ``line`` (from rest, at ``speed`` m/s, required, and ``angular_speed_dps``).
        Return the command's ``seq``; its answer names the joints, or the line's length and duration."""
        return self._send(
            ToolPoseCommand,
            world_p_tool_m=np.array([float(v) for v in position]),
            world_q_tool_wxyz=tuple(float(v) for v in wxyz),
            path=path,
            speed_mps=None if speed is None else float(speed),
            angular_speed_dps=None if angular_speed_dps is None else float(angular_speed_dps),
            joints_rad=None if joints is None else np.array([float(v) for v in joints]),
        )

    def stop(self, arm: str = FIRST_ARM) -> int:
        """Hold the current position and cancel any task; return the ``seq``. ``P/tc/stop`` (the first arm's,
        the default) stops every arm; ``arm="holder"`` stops the holder alone."""
        return self._send(StopCommand, arm)

    def grapple(self, action: Literal["capture", "approach", "release"], arm: str = HOLDER_ARM) -> int:
        """The holder's grapple (``P/arm/holder/tc/grapple``): ``capture`` the client's fixture (the probe inside
        the envelope, at rest: it then holds on its brakes), ``approach`` it onboard and capture (the end is a
        ``grappled`` or ``grapple_failed`` event), or ``release`` it; return the ``seq``."""
        return self._send(GrappleCommand, arm, grapple_action=action)

    def start_cut(self, start_m: Iterable[float], end_m: Iterable[float], speed_mps: float = 0.1) -> int:
        """Start the onboard autonomous cut along start -> end (world frame, m); return the ``seq``."""
        return self._send(
            CutStartCommand,
            start_m=np.array([float(v) for v in start_m]),
            end_m=np.array([float(v) for v in end_m]),
            speed_mps=float(speed_mps),
        )

    def abort_cut(self) -> int:
        """Abort the running cut (retract and hold; also the answer to a hold); return the ``seq``."""
        return self._send(CutAbortCommand)

    def resume_cut(self, hold: int) -> int:
        """Go on with the cut held by the hold ``hold`` (its id, ``task()["hold"]["hold"]``); return the ``seq``."""
        return self._send(CutResumeCommand, hold=int(hold))

    # -- the servicing procedure (P/tc/procedure; its state: ``procedure()``) -----------------------
    def load_procedure(self, name: str, steps: Iterable[dict], autonomy: str = "anomaly") -> int:
        """Upload a procedure; return the ``seq``. ``steps`` as docs/protocol.md writes them (``{"kind":
        "cut", "start": [..], "end": [..]}``, ``{"kind": "wait"}``, …); ``autonomy``: step, contact or anomaly."""
        return self._send(ProcedureLoadCommand, name=name, steps_json=[dict(s) for s in steps], autonomy=autonomy)

    def start_procedure(self) -> int:
        """Run the loaded procedure from its first step; return the ``seq``."""
        return self._send(ProcedureStartCommand)

    def go(self, hold: int) -> int:
        """Answer the procedure's hold ``hold`` with go (past a gate, on, or the step again); return the ``seq``."""
        return self._send(ProcedureGoCommand, hold=int(hold))

    def skip(self, hold: int) -> int:
        """Answer the procedure's hold ``hold`` by leaving its step out; return the ``seq``."""
        return self._send(ProcedureSkipCommand, hold=int(hold))

    def abort_procedure(self) -> int:
        """Abort the running step and drop the rest of the procedure; return the ``seq``."""
        return self._send(ProcedureAbortCommand)

    def procedure(self) -> dict | None:
        """The latest ``P/tm/procedure`` (None before the first)."""
        return self.latest("procedure")

    def change_tool(self, tool: str) -> int:
        """Change tools onboard (``P/tc/tool`` change): stow the tool in hand, take ``tool``; the ``seq``.
        Progress on ``P/tm/task`` (``task`` ``tool_change``; ``abort_cut`` backs it out), the result on
        ``P/tm/tool``."""
        return self._send(ToolChangeCommand, tool=tool)

    def fold(self, angle_deg: float, flap: int | None = None, edge=None) -> int:
        """Fold a flap back onboard (``P/tc/fold``) to ``angle_deg`` (deg, 0 = lying in the blanket), the blanket
        tool in hand: name it by its id ``flap`` (``flaps()[i]["id"]``) or its free ``edge`` ``[[u, v], [u, v]]``
        (blanket coordinates, m); the ``seq``. Progress on ``P/tm/task`` (``task`` ``fold``; ``abort_cut``
        lets go and backs out), the flap's angle on ``P/tm/blanket`` (``flaps()``)."""
        if (flap is None) == (edge is None):
            raise ValueError("fold: give flap (an id) or edge ([[u, v], [u, v]]), one of them")
        edge = None if edge is None else [[float(u), float(v)] for u, v in edge]
        return self._send(FoldCommand, flap=flap, edge=edge, angle_deg=float(angle_deg))

    def flaps(self) -> list[dict]:
        """The flaps of the latest ``P/tm/blanket`` (``id``, ``outline``, ``hinge``, ``edge``, ``angle_deg``)."""
        blanket = self.blanket()
        return [] if blanket is None else list(blanket.get("flaps", []))

    def sent_commands(self, in_flight_only: bool = False) -> list[SentCommand]:
        """Commands sent by this client (oldest first); ``in_flight_only``: not yet answered."""
        with self._cond:
            items = [self._sent[k] for k in self._sent_order if k in self._sent]
        return [c for c in items if c.in_flight] if in_flight_only else items
