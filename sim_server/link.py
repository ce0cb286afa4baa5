"""The latency link: order-preserving delay queues modelling the Earth-orbit path.

Each item pushed at wall time t is released at ``t + delay + U(0, jitter)``, but never before
an item pushed earlier on the same queue (order never changes), so release times are
monotonic and a deque suffices. A ``loss`` fraction is dropped at push time. Memory is bounded:
a queue holds at most ``max_items`` items and ``max_bytes`` bytes; beyond that the *new* item is
dropped (what is already in flight still arrives) and counted in ``dropped_overflow``.
"""

from __future__ import annotations

import random
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

from era_common.link_settings import LinkSettings


@dataclass
class _Entry:
    release_s: float
    size: int
    item: Any


class DelayQueue:
    """A thread-safe, bounded, order-preserving delay line.

    Args:
        max_items: cap on queued items.
        max_bytes: cap on the summed ``size`` of queued items.
        seed: random seed for jitter and loss.
    """

    def __init__(self, max_items: int = 1_000_000, max_bytes: int = 256 * 1024 * 1024, seed: int | None = None):
        self.max_items = max_items
        self.max_bytes = max_bytes
        self._entries: deque[_Entry] = deque()
        self._bytes = 0
        self._last_release_s = 0.0
        self._rng = random.Random(seed)
        self._cond = threading.Condition()
        self._woken = False  # set by wake(): shutting down, wait_due no longer blocks
        self.dropped_loss = 0
        self.dropped_overflow = 0
        self.pushed = 0

    def push(
        self,
        item: Any,
        delay_s: float,
        jitter_s: float = 0.0,
        loss: float = 0.0,
        size: int = 0,
        now_s: float | None = None,
    ) -> bool:
        """Queue ``item``; return False when it was dropped (loss or overflow)."""
        now_s = time.time() if now_s is None else now_s
        with self._cond:
            self.pushed += 1
            if loss > 0 and self._rng.random() < loss:
                self.dropped_loss += 1
                return False
            if len(self._entries) >= self.max_items or self._bytes + size > self.max_bytes:
                self.dropped_overflow += 1
                return False
            release = now_s + delay_s + (self._rng.uniform(0.0, jitter_s) if jitter_s > 0 else 0.0)
            release = max(release, self._last_release_s)
            self._last_release_s = release
            self._entries.append(_Entry(release, size, item))
            self._bytes += size
            self._cond.notify()
            return True

    def pop_due(self, now_s: float | None = None) -> list[Any]:
        """Remove and return every item whose release time has come, in order."""
        now_s = time.time() if now_s is None else now_s
        out = []
        with self._cond:
            while self._entries and self._entries[0].release_s <= now_s:
                entry = self._entries.popleft()
                self._bytes -= entry.size
                out.append(entry.item)
        return out

    def wait_due(self, timeout_s: float) -> list[Any]:
        """Block until an item is due (or ``timeout_s`` passes); return the due items.

        Once ``wake()`` was called it no longer blocks (returns ``[]`` when nothing is due).
        """
        deadline = time.time() + timeout_s
        with self._cond:
            while True:
                now = time.time()
                if self._entries and self._entries[0].release_s <= now:
                    break
                if now >= deadline or self._woken:
                    return []
                wake = deadline if not self._entries else min(deadline, self._entries[0].release_s)
                self._cond.wait(max(0.0, wake - now))
        return self.pop_due()

    def clear(self) -> int:
        """Drop everything in flight; return how many items were dropped."""
        with self._cond:
            n = len(self._entries)
            self._entries.clear()
            self._bytes = 0
            self._last_release_s = 0.0
            self._cond.notify_all()
            return n

    def wake(self) -> None:
        """Wake every thread blocked in ``wait_due``, and keep later calls from blocking (for shutdown:
        a thread between its stop check and ``wait_due`` would otherwise sleep its whole timeout)."""
        with self._cond:
            self._woken = True
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self._entries)

    @property
    def queued_bytes(self) -> int:
        with self._cond:
            return self._bytes

    def stats(self) -> dict:
        with self._cond:
            return {
                "queued": len(self._entries),
                "queued_bytes": self._bytes,
                "pushed": self.pushed,
                "dropped_loss": self.dropped_loss,
                "dropped_overflow": self.dropped_overflow,
            }


class LatencyLink:
    """The two directions of the simulated space link with their shared, changeable settings.

    Downlink camera frames have their own queue (capped by bytes), so a long delay with two
    camera streams cannot crowd out joint states and events, whose queue is capped by count.
    """

    def __init__(
        self,
        settings: LinkSettings | None = None,
        seed: int | None = None,
        max_camera_bytes: int = 128 * 1024 * 1024,
        max_telemetry_items: int = 2_000_000,
    ):
        self._lock = threading.Lock()
        self._settings = settings or LinkSettings()
        self.uplink = DelayQueue(max_items=10_000, seed=seed)
        self.downlink = DelayQueue(max_items=max_telemetry_items, seed=None if seed is None else seed + 1)
        self.camera_downlink = DelayQueue(max_bytes=max_camera_bytes, seed=None if seed is None else seed + 2)

    @property
    def settings(self) -> LinkSettings:
        with self._lock:
            return LinkSettings(**self._settings.to_json())

    def update(self, **fields: float) -> LinkSettings:
        """Change any subset of the settings; applies to items pushed from now on."""
        with self._lock:
            merged = self._settings.to_json() | fields
            self._settings = LinkSettings(**merged)
            return LinkSettings(**merged)

    def send_up(self, item: Any, size: int = 0, now_s: float | None = None) -> bool:
        s = self.settings
        return self.uplink.push(item, s.up_delay_s, s.jitter_s, s.loss, size, now_s)

    def send_down(self, item: Any, size: int = 0, now_s: float | None = None, camera: bool = False) -> bool:
        s = self.settings
        queue = self.camera_downlink if camera else self.downlink
        return queue.push(item, s.down_delay_s, s.jitter_s, s.loss, size, now_s)

    def clear(self) -> int:
        """Drop everything in flight, both ways; return how many messages were dropped."""
        return sum(queue.clear() for queue in (self.uplink, self.downlink, self.camera_downlink))

    def stats(self) -> dict:
        return {
            "uplink": self.uplink.stats(),
            "downlink": self.downlink.stats(),
            "camera_downlink": self.camera_downlink.stats(),
        }
