"""The parent's end of a renderer process (``era_common.render_process``): start it, ask it for
pictures, see it fail, end it.

Both owners (the sim's ``sim_server.cameras.CameraRig`` and the console's
``console.prediction.PredictedView``) keep a thread that sleeps on a ``WakePipe`` and a stop event;
``RendererClient`` waits on the renderer's pipe, its process sentinel and that wake pipe together,
so a render in flight gives way to a stop at once and a renderer that dies, is killed or hangs is a
``RendererFailedError`` with the reason, never a hang of its owner.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import wait as wait_ready

from era_common import gl, render_process
from era_common.model import SceneModel
from era_common.render_process import RenderedCamera, RenderRequest
from era_common.render_settings import RenderSettings
from era_common.wire.control import RenderInfo

log = logging.getLogger(__name__)

#: How long ``end`` waits for the process to end by itself on the pipe's EOF before it sends SIGTERM
#: (s). An idle renderer exits at once on the EOF; one still rendering finishes first, and at nice +5
#: on busy cores that can take longer than a program's shutdown should. It holds nothing to save.
STOP_GRACE_S = 0.25
#: How long ``end`` waits after SIGTERM, then after SIGKILL, and a failure's reaping (s).
STOP_JOIN_S = 1.0


class RendererFailedError(RuntimeError):
    """The renderer process answered a failure, ended, was killed or hung (``str`` says which)."""


class RendererStoppingError(Exception):
    """The owner's stop was set while waiting for the renderer."""


def exit_reason(process) -> str:
    """How a renderer process ended, in words: its exit code or the signal that killed it."""
    code = process.exitcode
    if code is None:
        return "it stopped answering"
    if code < 0:
        return f"it was killed by {signal.Signals(-code).name}"
    return f"it exited with code {code}"


class WakePipe:
    """A self-pipe that wakes a thread sleeping in ``multiprocessing.connection.wait`` (pass the pipe
    itself: it has a ``fileno``).

    ``wake`` is for any thread: it never blocks (a full pipe wakes the sleeper all the same) and never
    writes once ``close`` has closed the pipe (its fd number may be reused by then). ``drain``
    empties it; the sleeper calls it once woken.
    """

    def __init__(self):
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)
        self._lock = threading.Lock()

    def fileno(self) -> int:
        return self._r

    def wake(self) -> None:
        with self._lock, contextlib.suppress(OSError):
            if self._w is not None:
                os.write(self._w, b"x")

    def drain(self) -> None:
        with self._lock, contextlib.suppress(OSError):
            while self._r is not None and os.read(self._r, 4096):
                pass

    def close(self) -> None:
        with self._lock:
            if self._r is not None:
                os.close(self._r)
                os.close(self._w)
                self._r = self._w = None


class RendererClient:
    """One renderer process and the pipe to it.

    Args:
        name: the process's name (``ps``, logs).
        stop: the owner's stop event: a wait raises ``RendererStoppingError`` once it is set (and
            the owner writes to its wake pipe).
        wake: the owner's wake pipe, waited on beside the renderer (and drained when it wakes a wait).
        main: the process's target (``render_process.serve``, or a test's wrapper importable by name).

    ``start`` and ``render`` are called from the owner's thread; ``end`` from any thread, any number
    of times.
    """

    def __init__(
        self,
        name: str,
        stop: threading.Event,
        wake: WakePipe,
        main: Callable = render_process.serve,
    ):
        self.name = name
        self._stop = stop
        self._wake = wake
        self._main = main
        self._process = None
        self._conn = None
        self._end_lock = threading.Lock()
        #: What the renderer said when it was ready: the GL it found, its settings, what they resolved to.
        self.info: RenderInfo | None = None

    @property
    def pid(self) -> int | None:
        """The process's pid (None before ``start``)."""
        process = self._process
        return None if process is None else process.pid

    @property
    def sentinel(self):
        """The process's sentinel (readable once it ended), for the owner's own waits."""
        return self._process.sentinel

    def raise_if_ended(self, ready=()) -> None:
        """Raise ``RendererFailedError`` if the process has ended, or its ``sentinel`` is among ``ready``
        (what the owner's own wait returned)."""
        if self._process.sentinel in ready or self._process.exitcode is not None:
            self._process.join(STOP_JOIN_S)
            raise RendererFailedError(f"the renderer process ended: {exit_reason(self._process)}")

    def start(
        self, scene: SceneModel, width: int, height: int, settings: RenderSettings, timeout_s: float
    ) -> RenderInfo:
        """Spawn the process, send it ``scene`` and wait until it can render; what it said then (``info``).

        Raises:
            RendererFailedError: it could not start, could not render (no GL: the reason it gave), or
                gave no answer within ``timeout_s``; the message ends with ``gl.setup_hint()``, and
                the process is ended.
            RendererStoppingError: the owner stopped meanwhile; the process is ended.
        """
        ctx = multiprocessing.get_context("spawn")
        conn, child_conn = ctx.Pipe(duplex=True)
        # The arguments stay small: spawn writes them to the child before it starts (and blocks on a
        # child that dies before reading). The scene (about 2 MB pickled) follows on the pipe.
        args = (child_conn, int(width), int(height), settings, os.getpid())
        process = ctx.Process(target=self._main, args=args, name=self.name, daemon=True)
        try:
            process.start()
        except Exception as exc:
            reason = f"cannot start the renderer process: {type(exc).__name__}: {exc}"
            raise RendererFailedError(f"{reason} ({gl.setup_hint()})") from None
        finally:
            child_conn.close()  # only the child holds its end now: its death is an EOF here
        with self._end_lock:
            self._process, self._conn = process, conn
        # Sent from a thread of its own, so a child that never reads cannot block start past its timeout.
        threading.Thread(target=self._send_quietly, args=(conn, scene), name=f"{self.name}-setup", daemon=True).start()
        try:
            kind, detail = self._receive(timeout_s)
        except RendererFailedError as exc:
            self.end()
            raise RendererFailedError(f"the renderer process did not start: {exc} ({gl.setup_hint()})") from None
        except RendererStoppingError:
            self.end()
            raise
        if kind != "ready":
            self.end()
            raise RendererFailedError(f"cannot render offscreen: {detail} ({gl.setup_hint()})")
        self.info = detail
        return detail

    @staticmethod
    def _send_quietly(conn, obj) -> None:
        # The child ended (or start gave up; start reports why), or close() closed the pipe meanwhile
        # (multiprocessing then raises TypeError or ValueError on its cleared handle).
        with contextlib.suppress(OSError, TypeError, ValueError):
            conn.send(obj)

    def render(self, request: RenderRequest, timeout_s: float) -> list[tuple[RenderedCamera, bytes]]:
        """Send ``request``; the cameras' pictures as ``(RenderedCamera, jpeg)``, in the scene's order.

        Raises:
            RendererFailedError: it failed, ended or gave no answer within ``timeout_s``.
            RendererStoppingError: the owner stopped meanwhile.
        """
        try:
            self._conn.send(request)
        except (BrokenPipeError, ConnectionResetError) as exc:
            self._process.join(STOP_JOIN_S)
            raise RendererFailedError(f"the renderer process ended: {exit_reason(self._process)}") from exc
        kind, detail = self._receive(timeout_s)
        if kind != "frames":
            raise RendererFailedError(f"rendering failed in the renderer process: {detail}")
        return [(camera, self._conn.recv_bytes()) for camera in detail]

    def _receive(self, timeout_s: float):
        """The renderer's next message; raises ``RendererFailedError`` if it ended, was killed or hung."""
        deadline = time.monotonic() + timeout_s
        while True:
            left_s = max(0.0, deadline - time.monotonic())
            ready = wait_ready([self._conn, self._process.sentinel, self._wake], timeout=left_s)
            if self._conn in ready:
                try:
                    return self._conn.recv()
                except (EOFError, OSError):
                    self._process.join(STOP_JOIN_S)
                    raise RendererFailedError(f"the renderer process ended: {exit_reason(self._process)}") from None
            if self._process.sentinel in ready:  # the process ended and left nothing to read
                self._process.join(STOP_JOIN_S)
                raise RendererFailedError(f"the renderer process ended: {exit_reason(self._process)}")
            if self._stop.is_set():
                raise RendererStoppingError
            if self._wake in ready:
                self._wake.drain()
                continue
            if time.monotonic() >= deadline:
                raise RendererFailedError(f"the renderer process gave no answer in {timeout_s:g} s")

    def end(self) -> None:
        """Close the pipe (the renderer ends on its EOF), wait for it, then SIGTERM, then SIGKILL."""
        with self._end_lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None
            process = self._process
            if process is None or process.pid is None or process.exitcode is not None:
                return
            process.join(STOP_GRACE_S)
            if process.exitcode is None:
                log.info(
                    "the %s process did not end within %g s of its pipe's end: terminating it", self.name, STOP_GRACE_S
                )
                process.terminate()
                process.join(STOP_JOIN_S)
            if process.exitcode is None:
                process.kill()
                process.join(STOP_JOIN_S)
