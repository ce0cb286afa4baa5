"""The end-effector cameras (``era_common.cameras``): offscreen MuJoCo rendering, JPEG encoding, own thread.

The physics loop hands over a snapshot of joint positions (``CameraRig.submit_state``); the
camera thread, with its own ``MjData`` and its own GL context (``mujoco.Renderer`` made in that
thread), renders every camera of the scene at ``fps`` from the latest snapshot, draws the blanket's cut
polylines as extra geoms, encodes JPEGs with OpenCV and hands them to ``on_frame``. Physics never
waits for rendering: a snapshot is a copy under a short lock.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from era_common.cameras import DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX
from era_common.model import SceneModel

log = logging.getLogger(__name__)

CUT_RGBA = np.array([0.08, 0.05, 0.02, 1.0], dtype=np.float32)
CUT_WIDTH_M = 0.004


@dataclass(frozen=True)
class CameraFrame:
    """One encoded camera image and the onboard state it shows."""

    camera: str
    seq: int
    stamp: float  # wall time (s) at which the rendered state was taken onboard
    sim_time: float
    width: int
    height: int
    jpeg: bytes


def add_polylines(
    scene: mujoco.MjvScene, polylines, rgba=CUT_RGBA, width_m: float = CUT_WIDTH_M, lift_m: np.ndarray | None = None
) -> None:
    """Append capsules along each polyline (world frame) to a renderer's scene, as far as room allows."""
    for line in polylines:
        pts = np.asarray(line, dtype=float)
        if lift_m is not None:
            pts = pts + lift_m
        for a, b in itertools.pairwise(pts):
            if scene.ngeom >= scene.maxgeom:
                return
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, width_m / 2, a, b)
            scene.ngeom += 1


class CameraRig:
    """Renders the scene's cameras (``SceneModel.cameras``) in a thread of their own.

    Args:
        scene: the scene model (the rig makes its own ``MjData``).
        on_frame: called from the camera thread with each ``CameraFrame``.
        on_failure: called from the camera thread, with the reason, if rendering fails after a
            successful start (the rig has then stopped; the caller runs on without cameras).
        fps: frames per second per camera.
        width, height: image size (px).
        jpeg_quality: OpenCV JPEG quality 0..100.
        polylines: callable returning the cut polylines to draw (world frame), or None.
    """

    def __init__(
        self,
        scene: SceneModel,
        on_frame: Callable[[CameraFrame], None],
        fps: float = 15.0,
        width: int = DEFAULT_WIDTH_PX,
        height: int = DEFAULT_HEIGHT_PX,
        jpeg_quality: int = 80,
        polylines: Callable[[], list] | None = None,
        on_failure: Callable[[str], None] | None = None,
    ):
        self.scene = scene
        self.on_frame = on_frame
        self.on_failure = on_failure
        self.fps = float(fps)
        self.width, self.height = int(width), int(height)
        self.jpeg_quality = int(jpeg_quality)
        self.polylines = polylines
        self.names = tuple(scene.camera_ids)
        self._lock = threading.Lock()
        self._snapshot: tuple[np.ndarray, float, float] | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: str | None = None
        self.frames_rendered = 0
        self.render_time_s = 0.0
        self.encode_time_s = 0.0

    def submit_state(self, qpos: np.ndarray, stamp: float, sim_time: float) -> None:
        """Offer the latest state to render (cheap: a copy under a lock)."""
        with self._lock:
            self._snapshot = (qpos.copy(), stamp, sim_time)

    def start(self, timeout_s: float = 20.0) -> bool:
        """Start the thread; return False (with ``error`` set) if rendering is unavailable."""
        self._thread = threading.Thread(target=self._run, name="camera-rig", daemon=True)
        self._thread.start()
        self._ready.wait(timeout_s)
        return self.error is None and self._ready.is_set()

    def stop(self) -> None:
        """End the camera thread; it finishes the render in progress first (waited for up to 2 s)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _make_renderer(self) -> mujoco.Renderer:
        # The GL backend is MUJOCO_GL, chosen at import (EGL by default: see sim_server/__init__.py).
        return mujoco.Renderer(self.scene.model, height=self.height, width=self.width)

    def _run(self) -> None:
        try:
            renderer = self._make_renderer()
        except Exception as exc:  # any GL/EGL failure means: no cameras, server runs on
            self.error = f"{type(exc).__name__}: {exc}"
            self._ready.set()
            return
        self._ready.set()
        data = mujoco.MjData(self.scene.model)
        seqs = dict.fromkeys(self.names, 0)
        period = 1.0 / self.fps
        lift = self.scene.blanket.normal * (self.scene.blanket.thickness / 2 + 0.0015)
        next_t = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now < next_t:
                    self._stop.wait(next_t - now)
                    continue
                next_t = max(next_t + period, now)  # skip, never burst, when late
                with self._lock:
                    snapshot = self._snapshot
                if snapshot is None:
                    continue
                qpos, stamp, sim_time = snapshot
                data.qpos[:] = qpos
                mujoco.mj_kinematics(self.scene.model, data)
                mujoco.mj_camlight(self.scene.model, data)
                cuts = self.polylines() if self.polylines is not None else []
                for name in self.names:
                    if self._stop.is_set():
                        break  # stopping: the next camera's render would only delay it
                    t0 = time.perf_counter()
                    renderer.update_scene(data, camera=self.scene.camera_ids[name])
                    if cuts:
                        add_polylines(renderer.scene, cuts, lift_m=lift)
                    rgb = renderer.render()
                    t1 = time.perf_counter()
                    ok, jpeg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
                    t2 = time.perf_counter()
                    if not ok:
                        log.error("JPEG encoding failed for camera %s", name)
                        continue
                    self.render_time_s += t1 - t0
                    self.encode_time_s += t2 - t1
                    self.frames_rendered += 1
                    self.on_frame(
                        CameraFrame(name, seqs[name], stamp, sim_time, self.width, self.height, jpeg.tobytes())
                    )
                    seqs[name] += 1
        except Exception as exc:  # a renderer that dies takes only the cameras down, never the sim
            self.error = f"{type(exc).__name__}: {exc}"
            log.exception("camera rendering failed; cameras stopped")
            if self.on_failure is not None:
                self.on_failure(self.error)
        finally:
            renderer.close()
