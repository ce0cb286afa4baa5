"""The recording tap: subscribes ``P/**`` on an open Zenoh session and feeds the records to sinks.

Zenoh's callbacks only stamp the receive time and queue the sample; one writer thread translates
(``recorder.translate``) and writes, so the order of the file is the order of arrival. A second
thread asks ``P/sim/info`` at start (again every 2 s until a sim answers) and whenever a sample
asks for it (a reset, an authority change, a link put). The queue is bounded by bytes: past
``MAX_QUEUED_BYTES`` new samples are dropped and counted (``TapStats.dropped``).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import zenoh

from recorder.translate import SampleTranslator
from recorder.views import FoxgloveViews

log = logging.getLogger("era.recorder")

MAX_QUEUED_BYTES = 256 * 1024 * 1024
#: Retry period of the first ``P/sim/info`` query, and the time a query waits for its reply (s).
INFO_RETRY_S = 2.0
INFO_TIMEOUT_S = 2.0
#: A failing write is logged at most once per this many seconds.
LOG_EVERY_S = 30.0


@dataclass(frozen=True)
class TapStats:
    """Samples received, written (as one or more records), dropped (the queue full),
    failed (an error writing), and ``P/sim/info`` replies recorded."""

    received: int
    written: int
    dropped: int
    failed: int
    info_replies: int
    last_error: str | None


class SessionTap:
    """Records everything under ``prefix`` seen on ``session`` into ``sinks`` until ``stop()``.

    Args:
        session: an open Zenoh session (not closed by the tap).
        prefix: the key prefix ``P``.
        sinks: objects with ``write(record)`` (``recorder.sinks``); not closed by the tap.
        views: the Foxglove view builder (default: on the packaged scene model).
    """

    def __init__(self, session: zenoh.Session, prefix: str, sinks: Sequence, views: FoxgloveViews | None = None):
        self.session = session
        self.translator = SampleTranslator(prefix, views)
        self.keys = self.translator.keys
        self.sinks = list(sinks)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._queued_bytes = 0
        self._received = self._written = self._dropped = self._failed = self._info_replies = 0
        self._last_error: str | None = None
        self._last_logged_s = -LOG_EVERY_S
        self._stop = threading.Event()
        self._info_wanted = threading.Event()
        self._subscriber = None
        self._threads: list[threading.Thread] = []

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> SessionTap:
        self._subscriber = self.session.declare_subscriber(f"{self.keys.prefix}/**", self._on_sample)
        self._info_wanted.set()
        for name, target in (("recorder-writer", self._write_loop), ("recorder-info", self._info_loop)):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop taking samples, write what is queued, end the threads (the sinks stay open)."""
        if self._subscriber is None:
            return
        self._subscriber.undeclare()
        self._subscriber = None
        self._stop.set()
        self._info_wanted.set()
        self._queue.put(None)
        for thread in self._threads:
            thread.join(timeout_s)

    def __enter__(self) -> SessionTap:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def stats(self) -> TapStats:
        with self._lock:
            return TapStats(
                self._received,
                self._written,
                self._dropped,
                self._failed,
                self._info_replies,
                self._last_error,
            )

    # -- threads -----------------------------------------------------------------------------
    def _on_sample(self, sample: zenoh.Sample) -> None:
        received_ns = time.time_ns()
        payload = sample.payload.to_bytes()
        attachment = None if sample.attachment is None else sample.attachment.to_bytes()
        size = len(payload) + len(attachment or b"")
        with self._lock:
            self._received += 1
            if self._queued_bytes + size > MAX_QUEUED_BYTES:
                self._dropped += 1
                return
            self._queued_bytes += size
        self._queue.put(("sample", str(sample.key_expr), payload, attachment, str(sample.encoding), received_ns, size))

    def _write_loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                self._write(self.translator.flush)  # the samples held for a P/sim/info that never came: raw
                return
            if item[0] == "info":
                _, payload, received_ns = item
                self._write(lambda: self.translator.sim_info(payload, received_ns))  # noqa: B023
            else:
                _, key, payload, attachment, encoding, received_ns, size = item
                with self._lock:
                    self._queued_bytes -= size
                self._write(lambda: self.translator.sample(key, payload, attachment, encoding, received_ns))  # noqa: B023

    def _write(self, translate) -> None:
        """Write the records of ``translate()`` to every sink; ask for ``P/sim/info`` when they want it."""
        try:
            translation = translate()
            for record in translation.records:
                for sink in self.sinks:
                    sink.write(record)
            if translation.wants_info:
                self._info_wanted.set()
            with self._lock:
                self._written += translation.written
        except Exception as exc:  # a bad sample or a failing disk must not end the recording
            self._note_failure(exc)

    def _note_failure(self, exc: Exception) -> None:
        now = time.monotonic()
        with self._lock:
            self._failed += 1
            self._last_error = f"{type(exc).__name__}: {exc}"
            due = now - self._last_logged_s >= LOG_EVERY_S
            if due:
                self._last_logged_s = now
        if due:
            log.exception("recording a sample failed (%d so far; logged at most every %g s)", self._failed, LOG_EVERY_S)

    def _info_loop(self) -> None:
        answered = False
        while not self._stop.is_set():
            # Once a sim answered, wait for a reason to ask again; until then, ask every INFO_RETRY_S.
            self._info_wanted.wait(None if answered else INFO_RETRY_S)
            if self._stop.is_set():
                return
            self._info_wanted.clear()
            try:
                for reply in self.session.get(self.keys.sim_info, timeout=INFO_TIMEOUT_S):
                    if reply.ok is not None:
                        self._queue.put(("info", reply.ok.payload.to_bytes(), time.time_ns()))
                        with self._lock:
                            self._info_replies += 1
                        answered = True
                        break
            except zenoh.ZError as exc:  # the session closing under us
                log.debug("P/sim/info query failed: %s", exc)
