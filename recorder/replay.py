"""Play a recording back onto Zenoh under another prefix ``R``, so the console shows the session again.

What goes out, with the original timing (log times) at ``speed``:

- telemetry (``P/tm/**``) on ``R/tm/**``: JSON with every ``stamp`` shifted to replay time (the
  original kept beside it as ``original_stamp``), so ages read as they did live; camera frames with
  their JPEG bytes as recorded and their attachment shifted alike; samples recorded raw (ones the
  console dropped live) as their bytes, so the console counts them again;
- telecommands (``P/tc/<name>``) on ``R/replay/tc/<name>``, for display: never on ``R/tc/**``, never
  executed. A telecommand someone sends on ``R/tc/**`` is answered with a ``rejected`` event.
- the other arms' (issue 26's holder): their telemetry ``P/arm/<arm>/tm/<kind>`` on ``R/arm/<arm>/tm/<kind>``,
  stamps shifted as the first arm's; their telecommands ``P/arm/<arm>/tc/<name>`` on
  ``R/replay/arm/<arm>/tc/<name>``, for display only; ``R/sim/info``'s ``arms[].keys`` name them under ``R``.

Answered from the recording at the playhead: ``R/sim/info`` (the latest reply recorded, its
``prefix`` set to ``R`` and a ``replay`` object added), ``R/sim/link`` (its link, updated by the
link puts recorded), ``R/sim/authority`` (its holder; claims are refused). The replay's own keys:
``R/replay/control`` (put ``{"action": "pause"}``, ``{"action": "resume"}``, ``{"action": "speed",
"speed": X}`` (0 < X <= ``MAX_SPEED``) or ``{"action": "seek", "position_s": S}`` (within the window
played, from the recording's first message); anything else is logged and ignored) and ``R/replay/status``
(get: ``state``, ``position_s``, ``duration_s``, ``speed``, ``loop``, ``file``, ``messages``).

A seek moves the playhead and goes on from there (paused stays paused). A seek backwards replays
older messages: their ``stamp`` is shifted to the replay's clock as always, so stamps keep
increasing on the wire, but the ``seq`` of joint states and events goes back (to the recording's).
``R/sim/info`` answers from the new playhead at once.
"""

from __future__ import annotations

import base64
import json
import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from era_common.wire import AuthorityReply, Event, EventRef, Keys, dumps
from recorder.channels import RAW_SCHEMA_NAME, RECORDING_METADATA

log = logging.getLogger("era.replay")

#: How long a camera frame's image waits for its attachment (or the other way round), in frames.
MAX_UNPAIRED = 64
#: The longest single wait between checks of stop and pause (s).
WAIT_SLICE_S = 0.05
#: A seek while paused shows the recording there: the telemetry of this many seconds before the playhead.
STILL_LOOKBACK_S = 2.0
STILL_FRAMES = 4  # messages kept per camera topic for a still (a frame and its attachment pair up)
MAX_SPEED = 1000.0
ReplayState = Literal["playing", "paused", "finished"]


class ReplayError(ValueError):
    """A recording that cannot be replayed as asked (``str(exc)`` says why, naming the flag)."""


def check_speed(speed: object, what: str = "--speed") -> float:
    """``speed`` as a float within 0..``MAX_SPEED`` (above 0); ``ReplayError`` naming ``what`` otherwise."""
    if isinstance(speed, bool) or not isinstance(speed, int | float) or not 0 < speed <= MAX_SPEED:
        raise ReplayError(f"{what} must be a number within 0..{MAX_SPEED:g} and above 0, got {speed!r}")
    return float(speed)


@dataclass(frozen=True)
class ReplayOptions:
    """How to play: ``speed`` (×), ``start_s``/``end_s`` (from the recording's first message; None =
    its ends), ``loop``, and ``paused``: hold at ``start_s`` until resumed (so a console or a script can
    attach before the first message goes out)."""

    speed: float = 1.0
    start_s: float = 0.0
    end_s: float | None = None
    loop: bool = False
    paused: bool = False

    def __post_init__(self):
        check_speed(self.speed)


def shift_stamp(body: dict[str, Any], offset_s: float) -> dict[str, Any]:
    """``body`` with ``stamp`` moved by ``offset_s`` and the original kept as ``original_stamp``."""
    stamp = body.get("stamp")
    if isinstance(stamp, int | float) and not isinstance(stamp, bool):
        return body | {"stamp": stamp + offset_s, "original_stamp": stamp}
    return body


class Recording:
    """An MCAP file made by the recorder: its prefix, time span, channels and the ``P/sim/info`` replies."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        with open(self.path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise ReplayError(f"{self.path}: no MCAP summary (was the recording closed cleanly?)")
            metadata = {m.name: m.metadata for m in reader.iter_metadata()}
            self.channels = summary.channels
            self.schemas = summary.schemas
            self.start_ns = summary.statistics.message_start_time
            self.end_ns = summary.statistics.message_end_time
            self.message_count = summary.statistics.message_count
        meta = metadata.get(RECORDING_METADATA)
        if meta is None or "prefix" not in meta:
            raise ReplayError(f"{self.path}: not a recording of era-record (no {RECORDING_METADATA} metadata)")
        self.keys = Keys(meta["prefix"])
        self.metadata = meta

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def window_ns(self, options: ReplayOptions) -> tuple[int, int]:
        """The log-time window ``[start, end]`` (ns) that ``options`` asks for; ``ReplayError`` if none."""
        if options.start_s < 0 or options.start_s > self.duration_s:
            raise ReplayError(f"--start {options.start_s:g} is outside the recording's 0..{self.duration_s:.3f} s")
        end_s = self.duration_s if options.end_s is None else options.end_s
        if end_s <= options.start_s:
            raise ReplayError(f"--end {end_s:g} must be after --start {options.start_s:g}")
        end_s = min(end_s, self.duration_s)
        return self.start_ns + round(options.start_s * 1e9), self.start_ns + round(end_s * 1e9)

    def info_before(self, log_ns: int) -> dict | None:
        """The latest ``P/sim/info`` reply recorded at or before ``log_ns`` (else the first one)."""
        latest = None
        with open(self.path, "rb") as f:
            for _schema, _channel, message in make_reader(f).iter_messages(topics=[self.keys.sim_info]):
                if latest is not None and message.log_time > log_ns:
                    break
                latest = json.loads(message.data)
        return latest


class Replayer:
    """Plays ``recording`` under ``prefix``: ``run(session, stop)`` blocks until the end or ``stop``.

    Args:
        recording: the file.
        prefix: the replay's key prefix ``R`` (not the recording's own).
        options: speed, window, loop.

    Raises:
        ReplayError: for a prefix or window that cannot be played (the message names the flag).
    """

    def __init__(self, recording: Recording, prefix: str, options: ReplayOptions):
        self.recording = recording
        self.session: zenoh.Session | None = None
        self.keys = Keys(prefix)
        if self.keys.prefix == recording.keys.prefix:
            raise ReplayError(
                f"--prefix {prefix!r} is the recording's own: replay under another (default: replay), "
                "so it never mixes with a live arm"
            )
        self.options = options
        self.window_ns = recording.window_ns(options)
        self._cond = threading.Condition()
        self._state: ReplayState = "paused" if options.paused else "playing"
        self._position_ns = self.window_ns[0]
        self._speed = options.speed
        # The clock: log time ``_anchor_log_ns`` is due at monotonic ``_anchor_mono_s``; moved on every
        # resume, speed change and seek, so the next message's due time follows from them.
        self._anchor_mono_s = time.monotonic()
        self._anchor_log_ns = self.window_ns[0]
        self._seek_ns: int | None = None  # a seek asked for, not taken by the playing loop yet
        self._published = 0
        self._info = self._replay_info(recording.info_before(self.window_ns[0]))
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._decoders: dict[int, Any] = {}
        self._unpaired: OrderedDict[tuple[str, int], dict] = OrderedDict()
        self._event_seq = 0
        self._declared: list = []

    # -- what the replay answers ------------------------------------------------------------
    def _replay_info(self, info: dict | None) -> dict | None:
        if info is None:
            return None
        replay = {"file": str(self.recording.path), "original_prefix": self.recording.keys.prefix}
        out = info | {"prefix": self.keys.prefix, "replay": replay}
        if isinstance(info.get("arms"), list):  # each arm's full keys, under R as the replay publishes them
            out["arms"] = [self._replay_arm(arm) for arm in info["arms"]]
        return out

    def _replay_arm(self, arm):
        """One ``arms[]`` entry of a recorded ``P/sim/info`` with its keys under the replay's prefix."""
        keys = arm.get("keys") if isinstance(arm, dict) else None
        if not isinstance(keys, dict):
            return arm
        head = f"{self.recording.keys.prefix}/"
        moved = {
            name: f"{self.keys.prefix}/{key[len(head) :]}" if isinstance(key, str) and key.startswith(head) else key
            for name, key in keys.items()
        }
        return arm | {"keys": moved}

    def status(self) -> dict:
        with self._cond:
            return {
                "state": self._state,
                "position_s": (self._position_ns - self.recording.start_ns) / 1e9,
                "duration_s": self.recording.duration_s,
                "start_s": (self.window_ns[0] - self.recording.start_ns) / 1e9,
                "end_s": (self.window_ns[1] - self.recording.start_ns) / 1e9,
                "speed": self._speed,
                "loop": self.options.loop,
                "file": str(self.recording.path),
                "messages": self._published,
            }

    def pause(self) -> None:
        with self._cond:
            if self._state == "playing":
                self._state = "paused"
                self._cond.notify_all()

    def resume(self) -> None:
        with self._cond:
            if self._state == "paused":
                self._state = "playing"
                self._rebase()
                self._cond.notify_all()

    def _rebase(self) -> None:
        """The clock restarts at the playhead, now (under ``_cond``)."""
        self._anchor_mono_s = time.monotonic()
        self._anchor_log_ns = self._position_ns

    def set_speed(self, speed: object) -> None:
        """Play at ``speed`` (×) from now on; ``ReplayError`` outside 0..``MAX_SPEED``."""
        speed = check_speed(speed, "speed")
        with self._cond:
            self._speed = speed
            self._rebase()
            self._cond.notify_all()

    def seek(self, position_s: object) -> None:
        """Move the playhead to ``position_s`` (s from the recording's first message, within the
        window played); ``ReplayError`` outside it. Playing or paused stays so."""
        lo_s, hi_s = ((t - self.recording.start_ns) / 1e9 for t in self.window_ns)
        if isinstance(position_s, bool) or not isinstance(position_s, int | float) or not lo_s <= position_s <= hi_s:
            raise ReplayError(f"position_s must be a number within {lo_s:.3f}..{hi_s:.3f} s, got {position_s!r}")
        target_ns = self.recording.start_ns + round(position_s * 1e9)
        info = self._replay_info(self.recording.info_before(target_ns))
        with self._cond:
            self._seek_ns = target_ns
            self._position_ns = target_ns
            if info is not None:
                self._info = info
            self._rebase()
            self._cond.notify_all()

    def _declare(self) -> None:
        s, k = self.session, self.keys

        def reply_json(key: str, body) -> None:
            def answer(query: zenoh.Query) -> None:
                value = body()
                if value is not None:
                    query.reply(key, dumps(value))

            self._declared.append(s.declare_queryable(key, answer))

        reply_json(k.sim_info, lambda: self._info)
        reply_json(k.sim_link, lambda: None if self._info is None else self._info.get("link"))
        reply_json(k.replay_status, self.status)
        self._declared += [
            s.declare_queryable(k.sim_authority, self._on_authority),
            s.declare_subscriber(k.replay_control, self._on_control),
            s.declare_subscriber(k.telecommands, self._on_telecommand),
        ]

    def _on_control(self, sample: zenoh.Sample) -> None:
        key = self.keys.replay_control
        try:
            body = json.loads(sample.payload.to_bytes())
        except ValueError:
            body = None
        action = body.get("action") if isinstance(body, dict) else None
        try:
            if action == "pause":
                self.pause()
            elif action == "resume":
                self.resume()
            elif action == "speed":
                self.set_speed(body.get("speed"))
            elif action == "seek":
                self.seek(body.get("position_s"))
            else:
                log.warning(
                    'ignored a put on %s: put {"action": "pause"}, {"action": "resume"}, '
                    '{"action": "speed", "speed": X} or {"action": "seek", "position_s": S}; got %.200r',
                    key,
                    body,
                )
                return
        except ReplayError as exc:
            log.warning("ignored %s on %s: %s", action, key, exc)
            return
        status = self.status()
        log.info("replay %s at %.2f s, %g×", status["state"], status["position_s"], status["speed"])

    def _on_authority(self, query: zenoh.Query) -> None:
        info = self._info or {}
        authority = info.get("authority") or {"holder": None, "since": None}
        if query.payload is None:
            query.reply(self.keys.sim_authority, dumps(authority))
            return
        message = f"this is a replay of {self.recording.path.name}: nobody can take command here"
        reply = AuthorityReply.from_json(authority | {"granted": False, "message": message})
        query.reply(self.keys.sim_authority, dumps(reply.to_json()))

    def _on_telecommand(self, sample: zenoh.Sample) -> None:
        """A telecommand sent to the replay: answered ``rejected``, executed never."""
        key = str(sample.key_expr)
        try:
            body = json.loads(sample.payload.to_bytes())
        except ValueError:
            body = {}
        body = body if isinstance(body, dict) else {}
        seq, operator = body.get("seq"), body.get("operator")
        ref = EventRef(
            key=key,
            seq=seq if isinstance(seq, int) and not isinstance(seq, bool) else None,
            operator=operator if isinstance(operator, str) else None,
        )
        with self._cond:
            self._event_seq += 1
            seq_out = self._event_seq
        message = f"this is a replay of {self.recording.path.name}: telecommands are not executed"
        event = Event(seq=seq_out, stamp=time.time(), level="warning", code="rejected", message=message, ref=ref)
        self._put(self.keys.events, dumps(event.to_json() | {"replay": True}), "application/json")

    # -- publishing ------------------------------------------------------------------------
    def _put(self, key: str, payload: bytes, encoding: str, attachment: bytes | None = None) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            congestion = zenoh.CongestionControl.DROP if encoding == "image/jpeg" else zenoh.CongestionControl.BLOCK
            pub = self._publishers[key] = self.session.declare_publisher(
                key, encoding=zenoh.Encoding(encoding), congestion_control=congestion
            )
        pub.put(payload, attachment=attachment)

    def _mapped(self, topic: str, head: str) -> str | None:
        """The rest of ``topic`` after ``<recorded prefix>/<head>``, or None."""
        full = f"{self.recording.keys.prefix}/{head}"
        return topic[len(full) :] if topic.startswith(full) else None

    def _play(self, schema, channel, message) -> None:
        """Publish one recorded message (at its due time)."""
        topic = channel.topic
        offset_s = time.time() - message.log_time / 1e9
        original = self.recording.keys
        if schema is not None and schema.name == RAW_SCHEMA_NAME:
            self._play_raw(json.loads(message.data))
            return
        if topic == original.sim_info:
            with self._cond:
                self._info = self._replay_info(json.loads(message.data))
            return
        if topic == original.sim_link:
            update = json.loads(message.data)
            with self._cond:
                if self._info is not None:
                    self._info = self._info | {"link": (self._info.get("link") or {}) | update}
            return
        rest = self._mapped(topic, "tm/")
        if rest is not None:
            if rest.startswith("camera/"):
                self._play_camera(rest, schema, channel, message, offset_s)
            else:
                body = json.loads(message.data)
                if rest == "events" and body.get("code") == "authority" and self._info is not None:
                    with self._cond:
                        self._info = self._info | {"authority": body.get("authority")}
                self._put(f"{self.keys.prefix}/tm/{rest}", dumps(shift_stamp(body, offset_s)), "application/json")
            return
        rest = self._mapped(topic, "tc/")
        if rest is not None:
            body = shift_stamp(json.loads(message.data), offset_s)
            self._put(f"{self.keys.prefix}/replay/tc/{rest}", dumps(body), "application/json")
            return
        rest = self._mapped(topic, "arm/")
        if rest is not None:  # another arm's: its telemetry under R/arm/, its telecommands for display
            arm, _, sub = rest.partition("/")
            body = shift_stamp(json.loads(message.data), offset_s)
            if sub.startswith("tm/"):
                self._put(f"{self.keys.prefix}/arm/{rest}", dumps(body), "application/json")
            elif sub.startswith("tc/"):
                self._put(f"{self.keys.prefix}/replay/arm/{arm}/{sub}", dumps(body), "application/json")
        # P/sim/reset and the P/foxglove/ views: nothing to publish (the reset event shows the reset).

    def _play_camera(self, rest: str, schema, channel, message, offset_s: float) -> None:
        if rest.endswith("/attachment"):
            name, part = rest[len("camera/") : -len("/attachment")], "attachment"
            value: Any = shift_stamp(json.loads(message.data), offset_s)
        else:
            name, part = rest[len("camera/") :], "jpeg"
            decoder = self._decoders.get(channel.id)
            if decoder is None:
                decoder = self._decoders[channel.id] = DecoderFactory().decoder_for(channel.message_encoding, schema)
            value = decoder(message.data).data
        pair = self._unpaired.setdefault((name, message.sequence), {})
        pair[part] = value
        if len(pair) == 2:
            del self._unpaired[(name, message.sequence)]
            self._put(self.keys.camera(name), pair["jpeg"], "image/jpeg", dumps(pair["attachment"]))
        while len(self._unpaired) > MAX_UNPAIRED:
            self._unpaired.popitem(last=False)

    def _play_raw(self, raw: dict) -> None:
        rest = self._mapped(raw["key"], "tm/")
        if rest is None:
            return
        attachment = raw.get("attachment_base64")
        self._put(
            f"{self.keys.prefix}/tm/{rest}",
            base64.b64decode(raw["payload_base64"]),
            raw.get("encoding") or "application/octet-stream",
            None if attachment is None else base64.b64decode(attachment),
        )

    # -- timing ----------------------------------------------------------------------------
    def _wait_until_due(self, log_ns: int, stop: threading.Event) -> Literal["play", "seek", "stop"]:
        """Wait until the message at log time ``log_ns`` is due on the replay's clock (holding while
        paused, following speed changes); ``"seek"`` as soon as a seek is asked for."""
        while not stop.is_set():
            with self._cond:
                if self._seek_ns is not None:
                    return "seek"
                if self._state == "paused":
                    self._cond.wait(WAIT_SLICE_S)
                    continue
                due_s = self._anchor_mono_s + (log_ns - self._anchor_log_ns) / 1e9 / self._speed
                remaining = due_s - time.monotonic()
                if remaining <= 0:
                    return "play"
                self._cond.wait(min(remaining, WAIT_SLICE_S))  # a control put wakes it
        return "stop"

    def run(self, session: zenoh.Session, stop: threading.Event, on_progress=None) -> bool:
        """Play onto ``session`` (left open), looping if asked, until the end or ``stop``; True at the end."""
        self.session = session
        self._declare()
        try:
            while True:
                finished = self._play_window(stop, on_progress)
                if not finished:
                    return False
                if not self.options.loop:
                    with self._cond:
                        self._state = "finished"
                    return True
        finally:
            for handle in self._declared:
                handle.undeclare()
            for pub in self._publishers.values():
                pub.undeclare()

    def _play_window(self, stop: threading.Event, on_progress) -> bool:
        """Play the window once from ``start_s`` (or from where a seek puts the playhead); True at its end."""
        start_ns, end_ns = self.window_ns
        with self._cond:
            if self._seek_ns is None:
                self._position_ns = start_ns
                self._rebase()
        while True:
            with self._cond:
                if self._seek_ns is not None:
                    start_ns, self._seek_ns = self._seek_ns, None
                    self._unpaired.clear()
                    if self._state == "paused":
                        self._show_still(start_ns)
            outcome = self._play_from(start_ns, end_ns, stop, on_progress)
            if outcome != "seek":
                return outcome == "end"

    def _show_still(self, at_ns: int) -> None:
        """A seek while paused: publish what a console needs to draw the recording at ``at_ns`` (under
        ``_cond``): the last message of each telemetry topic in the ``STILL_LOOKBACK_S`` before it
        (joint states, task, camera frames: a few per camera, so a frame and its attachment pair up),
        and the blanket as it was then (it is sent only when it changes). Events are news, not state:
        none is sent again. Not counted in the status's ``messages``."""
        original = self.recording.keys
        lookback_ns = round(STILL_LOOKBACK_S * 1e9)
        latest: dict[str, list] = {}
        with open(self.recording.path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(
                topics=[original.blanket], ending_at=at_ns, reverse=True
            ):  # the latest before the playhead, however long before
                latest[channel.topic] = [(schema, channel, message)]
                break
            for schema, channel, message in reader.iter_messages(
                log_time_order=True, starting_at=max(0, at_ns - lookback_ns), ending_at=at_ns
            ):
                rest = self._mapped(channel.topic, "tm/") or _arm_telemetry(self._mapped(channel.topic, "arm/"))
                if rest is None or rest in ("events", "blanket"):
                    continue
                kept = latest.setdefault(channel.topic, [])
                kept.append((schema, channel, message))
                del kept[: -STILL_FRAMES if rest.startswith("camera/") else -1]
        for schema, channel, message in sorted((m for ms in latest.values() for m in ms), key=lambda m: m[2].log_time):
            try:
                self._play(schema, channel, message)
            except (ValueError, KeyError, TypeError) as exc:
                log.warning("skipped a message on %s: %s", channel.topic, exc)

    def _play_from(self, start_ns: int, end_ns: int, stop: threading.Event, on_progress) -> str:
        """Play the messages in ``[start_ns, end_ns]``: ``"end"``, ``"stop"`` or ``"seek"`` (one was asked for)."""
        with open(self.recording.path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(
                log_time_order=True, starting_at=start_ns, ending_at=end_ns
            ):
                # Held from the decision to play to the count: a pause (or a status) lands between two
                # messages, never after one was let through and before it went out.
                with self._cond:
                    outcome = self._wait_until_due(message.log_time, stop)
                    if outcome != "play":
                        return outcome
                    try:
                        self._play(schema, channel, message)
                    except (ValueError, KeyError, TypeError) as exc:  # a damaged message: skip it, say so
                        log.warning("skipped a message on %s: %s", channel.topic, exc)
                    if self._seek_ns is None:
                        self._position_ns = message.log_time
                    self._published += 1
                if on_progress is not None:
                    on_progress(self)
        return "end"


def _arm_telemetry(rest: str | None) -> str | None:
    """``<arm>/tm/<kind>`` of another arm's topic (after ``P/arm/``) when it is telemetry, else None."""
    return rest if rest is not None and rest.partition("/")[2].startswith("tm/") else None
