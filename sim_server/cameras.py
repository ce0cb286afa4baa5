"""The arm's cameras (``era_common.cameras``): rendered in a process of their own, on change.

Which cameras: those mounted with the tool in hand (``SceneModel.mounted_cameras``): the two fixed on
link 6 always, a tool's camera (the inspector's) only while that tool is held. A camera not mounted
costs nothing (no render, no JPEG, no frame: its key goes quiet); a change of the tool in hand is a
change that renders at once.

``CameraRig`` lives in the physics process but renders nothing there. The physics loop offers it
the joint positions every few milliseconds (``submit_state``); once per camera period (``fps``)
that call decides, on the caller's thread:

* **nothing shown changed** (no joint moved more than ``min_change_rad`` since the last render,
  the blanket's ``cuts_version`` and the tool in hand are the same): it hands the last JPEG of each camera on again
  (``on_frame``), the same bytes, with a fresh ``stamp``/``sim_time``, the pose it was rendered at
  and ``unchanged=True``: no IPC, no render, no thread woken. Ages, rates and liveness stay
  honest at the cost of a stamp;
* **something changed**: it wakes the rig's feeder thread (``camera-rig``), which sends the state to
  the renderer process (``era_common.render_process``: MuJoCo's offscreen renderer with its own
  ``MjData``, the cut polylines drawn as extra geoms, OpenCV JPEG encoding) over a pipe, the
  polylines only when they changed, and hands each camera's new JPEG to ``on_frame`` with the
  camera's world pose.

Every frame handed on gets the next ``seq`` of its camera. A period that comes while a render is
in flight is owed: the next offer after the render is done serves it at once (one period owed at
most: late, never a burst). A renderer that cannot start (no GL) makes ``start`` return False; one
that fails, dies or is killed later calls ``on_failure`` once and the rig stops (the feeder sleeps
on the renderer's sentinel too, so a death is seen at once): the physics process runs on without
cameras. The renderer process never outlives its
parent: it ends on EOF of its pipe or when its parent is gone.

multiprocessing's ``spawn`` imports the parent's main module again in the renderer process (as
``__mp_main__``): a script that starts a ``SimServer`` with cameras must keep its own start-up
under ``if __name__ == "__main__":``, as every program of this package does.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_ready

import numpy as np

from era_common import gl, render_process
from era_common.cameras import DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX
from era_common.model import SceneModel
from era_common.render_client import RendererClient, RendererFailedError, RendererStoppingError, WakePipe
from era_common.render_process import RenderedCamera, RenderRequest
from era_common.render_settings import RenderSettings
from era_common.wire.control import RenderInfo

log = logging.getLogger(__name__)

#: A joint that moved less than this since the last render (rad) changes no pixel worth a render:
#: the cameras ride 5 m out on link 6, where 1e-5 rad moves them 0.05 mm (about 0.05 px at 640x480).
DEFAULT_MIN_CHANGE_RAD = 1e-5
#: How long a render of every camera may take before the renderer counts as hung (s).
RENDER_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class CameraFrame:
    """One encoded camera image and the onboard state it shows.

    ``position``/``wxyz``: the camera's world pose for the state rendered (m; unit quaternion,
    scalar first, MuJoCo's camera convention: looking along -z, image up +y); ``fovy_deg``: its
    vertical field of view. ``unchanged``: the same JPEG as this camera's previous frame, handed
    on again because nothing it shows changed (``stamp``/``sim_time`` are still those of now).
    """

    camera: str
    seq: int
    stamp: float  # wall time (s) at which the state shown was taken onboard
    sim_time: float
    width: int
    height: int
    jpeg: bytes
    position: tuple[float, float, float] | None = None
    wxyz: tuple[float, float, float, float] | None = None
    fovy_deg: float | None = None
    unchanged: bool = False


class CameraRig:
    """Renders the scene's cameras (``SceneModel.cameras``) in a renderer process, on change.

    Args:
        scene: the scene model (the renderer process gets a copy and makes its own ``MjData``).
        on_frame: called with each ``CameraFrame``: from the feeder thread (renders) or from the
            thread of ``submit_state`` (unchanged frames), never from both at once; it must not block.
        fps: frames per second per camera (rendered or handed on unchanged).
        width, height: image size (px).
        render: anti-aliasing and JPEG quality (``era_common.render_settings``; None: the defaults);
            what the renderer resolved them to on its GL is ``render_info`` once started.
        polylines: callable returning the cut polylines to draw (world frame), or None.
        on_failure: called from the feeder thread, with the reason, if rendering fails after a
            successful start (the rig has then stopped; the caller runs on without cameras).
        cuts_version: callable returning a number that changes whenever ``polylines`` (or ``flaps``)
            would (``BlanketCuts.version``); required with ``polylines``.
        flaps: callable returning the flaps formed (``era_common.flaps.Flap``), placed in the renderer's
            model with the cuts (their angles come with ``qpos``), or None.
        min_change_rad: the joint motion since the last render (rad, any joint) that makes a new one.
        in_hand: callable returning the tool in hand now (a name, None: none; ``sim.tools.in_hand``),
            called by ``submit_state`` on its thread: a tool's camera is rendered only while it is held.
            None: no tool, the fixed cameras only.
    """

    #: The renderer process's main (a test may point it at a wrapper of its own, importable by name).
    renderer_main = staticmethod(render_process.serve)

    def __init__(
        self,
        scene: SceneModel,
        on_frame: Callable[[CameraFrame], None],
        fps: float = 15.0,
        width: int = DEFAULT_WIDTH_PX,
        height: int = DEFAULT_HEIGHT_PX,
        render: RenderSettings | None = None,
        polylines: Callable[[], list] | None = None,
        on_failure: Callable[[str], None] | None = None,
        cuts_version: Callable[[], int] | None = None,
        min_change_rad: float = DEFAULT_MIN_CHANGE_RAD,
        flaps: Callable[[], tuple] | None = None,
        in_hand: Callable[[], str | None] | None = None,
    ):
        self.scene = scene
        self.on_frame = on_frame
        self.on_failure = on_failure
        self.fps = float(fps)
        self.width, self.height = int(width), int(height)
        self.render_settings = render or RenderSettings()
        #: The renderer's ``RenderInfo`` (GL found, settings, what they resolved to), once started.
        self.render_info: RenderInfo | None = None
        self.polylines = polylines
        self.cuts_version = cuts_version
        self.flaps = flaps
        self.in_hand = in_hand
        self.min_change_rad = float(min_change_rad)
        if polylines is not None and cuts_version is None:
            raise ValueError("CameraRig: polylines need cuts_version (a number that changes with them)")
        self.names = tuple(scene.camera_ids)
        self._period_s = 1.0 / self.fps
        self._next_t = 0.0
        self._owed = False  # a period came while a render was in flight
        self._seqs = dict.fromkeys(self.names, 0)
        # Shared by submit_state and the feeder, under _lock: the request in flight (qpos, stamp,
        # sim_time, cuts version or None, cuts changed, tool in hand) and what the last render showed.
        self._lock = threading.Lock()
        self._request: tuple | None = None
        self._last: dict[str, tuple[RenderedCamera, bytes]] = {}
        self._rendered_qpos: np.ndarray | None = None
        self._rendered_version: int | None = None
        self._rendered_in_hand: str | None = None
        self._failed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._renderer: RendererClient | None = None
        self._wake: WakePipe | None = None  # wakes the feeder: a render is due, a failure, or stop
        self.error: str | None = None
        #: Counters (read by benchmarks): renders of one camera, frames handed on unchanged, and the
        #: renderer's own render and encode seconds plus the rest of each request's round trip (pipe).
        self.frames_rendered = 0
        self.frames_unchanged = 0
        self.render_time_s = 0.0
        self.encode_time_s = 0.0
        self.ipc_time_s = 0.0

    @property
    def pid(self) -> int | None:
        """The renderer process's pid (None before ``start``)."""
        return None if self._renderer is None else self._renderer.pid

    def submit_state(self, qpos: np.ndarray, stamp: float, sim_time: float) -> None:
        """Offer the latest state (the model's ``qpos``, its wall ``stamp`` and ``sim_time``).

        Cheap, and never blocks: between camera periods a clock read; at a period, either the
        unchanged frames handed on (``on_frame`` on this thread) or a render asked of the feeder.
        """
        now = time.monotonic()
        due = now >= self._next_t
        if self._thread is None or self._failed or self._stop.is_set() or not (due or self._owed):
            return
        if due:
            self._next_t = max(self._next_t + self._period_s, now)  # skip, never burst, when late
        version = self.cuts_version() if self.cuts_version is not None else None
        in_hand = self.in_hand() if self.in_hand is not None else None
        with self._lock:
            if self._request is not None:
                # A render is in flight: this period's frame follows it at once (one, not a burst), so a
                # render a little slower than the period costs a little of the rate, not half of it.
                self._owed = True
                return
            self._owed = False
            rendered_qpos, last = self._rendered_qpos, self._last
            cuts_changed = version != self._rendered_version
            changed = rendered_qpos is None or cuts_changed or in_hand != self._rendered_in_hand
            changed = changed or float(np.max(np.abs(qpos - rendered_qpos))) > self.min_change_rad
            if changed:
                self._request = (np.array(qpos, dtype=float), stamp, sim_time, version, cuts_changed, in_hand)
        if changed:
            self._wake.wake()
            return
        try:
            self.frames_unchanged += len(last)
            self._hand_on(last, stamp, sim_time, unchanged=True)
        except Exception as exc:  # on_frame failing takes the cameras down, never its caller
            log.exception("handing a camera frame on failed")
            self._fail(f"handing a camera frame on failed: {type(exc).__name__}: {exc}")

    def _hand_on(self, frames: dict, stamp: float, sim_time: float, unchanged: bool) -> None:
        for name, (camera, jpeg) in frames.items():  # the cameras the last render had mounted, in order
            pose = (camera.world_p_camera_m, camera.world_q_camera_wxyz, camera.fovy_deg)
            self.on_frame(
                CameraFrame(name, self._seqs[name], stamp, sim_time, self.width, self.height, jpeg, *pose, unchanged)
            )
            self._seqs[name] += 1

    def _fail(self, reason: str) -> None:
        """Cameras off, once: ``error``, a log line, ``on_failure``; the feeder then ends the renderer."""
        with self._lock:
            if self._failed:
                return
            self._failed = True
        self.error = reason
        log.error("camera rendering failed; cameras stopped: %s", reason)
        self._wake.wake()
        if self.on_failure is not None:
            self.on_failure(reason)

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self, timeout_s: float = 60.0) -> bool:
        """Start the renderer process and wait until it can render; False (``error`` set) if it cannot
        (and none is started where ``MUJOCO_GL`` turns rendering off)."""
        disabled = gl.rendering_disabled_reason()
        if disabled is not None:
            self.error = disabled
            return False
        self._wake = WakePipe()  # submit_state never blocks on it
        # No request comes while one is in flight: a wake during a render is a late one (or stop).
        self._renderer = RendererClient("camera-renderer", self._stop, self._wake, self.renderer_main)
        try:
            size = (self.width, self.height)
            self.render_info = self._renderer.start(self.scene, *size, self.render_settings, timeout_s)
        except (RendererFailedError, RendererStoppingError) as exc:
            self.error = str(exc) or "stopped while the renderer process started"
            self._wake.close()
            return False
        self._thread = threading.Thread(target=self._run, name="camera-rig", daemon=True)
        self._thread.start()
        return True

    def stop(self) -> None:
        """End the feeder thread and the renderer process (it finishes the render in progress first)."""
        self._stop.set()
        if self._wake is not None:
            self._wake.wake()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        if self._renderer is not None:
            self._renderer.end()
        if self._wake is not None and not (self._thread is not None and self._thread.is_alive()):
            self._wake.close()

    def _render(self, qpos: np.ndarray, polylines, flaps=None, in_hand=None) -> list[tuple[RenderedCamera, bytes]]:
        t0 = time.perf_counter()
        request = RenderRequest(qpos, polylines, flaps=flaps, in_hand=in_hand)
        rendered = self._renderer.render(request, RENDER_TIMEOUT_S)
        cameras = [camera for camera, _jpeg in rendered]
        self.ipc_time_s += time.perf_counter() - t0 - sum(c.render_s + c.encode_s for c in cameras)
        self.frames_rendered += len(cameras)
        self.render_time_s += sum(c.render_s for c in cameras)
        self.encode_time_s += sum(c.encode_s for c in cameras)
        return rendered

    # -- the feeder thread ---------------------------------------------------------------------
    def _run(self) -> None:
        """Sleep until a render is asked for (or ``stop``, or the renderer ends); render; hand it on."""
        try:
            while not (self._stop.is_set() or self._failed):
                ready = wait_ready([self._renderer.sentinel, self._wake])
                self._renderer.raise_if_ended(ready)  # it may have ended while nothing was asked of it
                self._wake.drain()
                with self._lock:
                    request = self._request
                if request is None or self._stop.is_set() or self._failed:
                    continue
                qpos, stamp, sim_time, version, cuts_changed, in_hand = request
                flaps = tuple(self.flaps()) if cuts_changed and self.flaps is not None else None
                rendered = self._render(qpos, self.polylines() if cuts_changed else None, flaps, in_hand)
                frames = {camera.camera: (camera, jpeg) for camera, jpeg in rendered}
                self._hand_on(frames, stamp, sim_time, unchanged=False)
                with self._lock:
                    self._last, self._rendered_qpos, self._rendered_version = frames, qpos, version
                    self._rendered_in_hand = in_hand
                    self._request = None
        except RendererStoppingError:
            return
        except Exception as exc:  # a renderer that dies takes only the cameras down, never the sim
            self._fail(str(exc) if isinstance(exc, RendererFailedError) else f"{type(exc).__name__}: {exc}")
        if self._failed:
            self._renderer.end()
