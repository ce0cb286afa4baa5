"""What every program's ``main`` does alike: logging, Ctrl-C/SIGTERM handling, a quick exit."""

from __future__ import annotations

import contextlib
import faulthandler
import gc
import logging
import os
import signal
import sys
import threading
import time

#: A shutdown slower than this (s) logs where its time went (the target is 1 s from the signal).
SLOW_SHUTDOWN_S = 0.5


def freeze_heap_for_exit() -> None:
    """Call last in a program's ``main``, once everything is closed: the interpreter's final garbage
    collections, full passes over every object (a second and more on a loaded machine, most of a
    program's exit time), then skip the heap."""
    gc.freeze()


def install_signal_handlers(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (the main thread then shuts down cleanly); SIGUSR1 prints
    every thread's stack to stderr (``kill -USR1 <pid>``: what a process that seems stuck is doing).

    Call it from the main thread. ``stop`` is set by a thread of its own, woken through
    ``signal.set_wakeup_fd``, never by the Python handler: a handler runs in the main thread between
    two bytecodes, possibly inside ``stop.wait()`` while that holds the event's lock, and
    ``stop.set()`` there would wait for that lock forever (seen: a console that never stopped).
    """
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    stopping = {signal.SIGINT, signal.SIGTERM}
    for sig in stopping:
        signal.signal(sig, lambda *_: None)  # the C-level handler writes its number to write_fd

    def wait_for_signals() -> None:
        while True:
            received = os.read(read_fd, 64)
            if not received:
                return
            if stopping & set(received):
                stop.set()

    threading.Thread(target=wait_for_signals, name="signals", daemon=True).start()
    # To the process's own stderr (file descriptor 2), whatever sys.stderr is now (a test captures it).
    with contextlib.suppress(AttributeError, OSError, ValueError):
        faulthandler.register(signal.SIGUSR1, file=sys.__stderr__, all_threads=True)


class ShutdownSteps:
    """Times the steps of a shutdown; if the whole took longer than ``SLOW_SHUTDOWN_S``, ``done()``
    logs each step's seconds at INFO (otherwise at DEBUG), so a slow stop names its slow part.

    ``with steps("viser"): ...`` times one step."""

    def __init__(self, what: str, logger: logging.Logger) -> None:
        self.what, self.log = what, logger
        self.t0_s = time.monotonic()
        self.steps: list[tuple[str, float]] = []

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0_s = time.monotonic()
        try:
            yield
        finally:
            self.steps.append((name, time.monotonic() - t0_s))

    def done(self) -> float:
        total_s = time.monotonic() - self.t0_s
        level = logging.INFO if total_s > SLOW_SHUTDOWN_S else logging.DEBUG
        if self.log.isEnabledFor(level):
            parts = ", ".join(f"{name} {seconds:.2f}" for name, seconds in self.steps)
            self.log.log(level, "%s closed in %.2f s (%s)", self.what, total_s, parts)
        return total_s


class StartupError(Exception):
    """A start-up problem the user fixes (a busy port, an endpoint in use): ``main`` prints it as one
    line, ``<program>: <message>``, and exits with code 2; no traceback."""


def configure_logging(level: str) -> None:
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if logging.getLevelName(level) > logging.DEBUG:
        # PyOpenGL says at INFO on every start that an optional accelerator is missing, and
        # websockets says at INFO that it listens and that each browser connection opened: noise.
        for name in ("OpenGL", "websockets"):
            logging.getLogger(name).setLevel(logging.WARNING)
