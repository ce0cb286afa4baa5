"""What every program's ``main`` does alike: logging, Ctrl-C/SIGTERM handling, a quick exit."""

from __future__ import annotations

import faulthandler
import gc
import logging
import signal
import threading


def freeze_heap_for_exit() -> None:
    """Call last in a program's ``main``, once everything is closed: the interpreter's final garbage
    collections, full passes over every object (a second and more on a loaded machine, most of a
    program's exit time), then skip the heap."""
    gc.freeze()


def install_signal_handlers(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (the main thread then shuts down cleanly); SIGUSR1 prints
    every thread's stack to stderr (``kill -USR1 <pid>``: what a process that seems stuck is doing)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    faulthandler.register(signal.SIGUSR1, all_threads=True)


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
