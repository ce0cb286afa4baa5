"""A MuJoCo renderer as a process of its own: the offscreen renderer and the JPEG encoder.

Two segments run one each: the sim's cameras (``sim_server.cameras.CameraRig``) and the console's
predicted tool view (``console.prediction.PredictedView``), each through
``era_common.render_client.RendererClient``. The parent starts ``serve`` with
multiprocessing's ``spawn`` context (a fresh interpreter, so it imports MuJoCo with the parent's
``MUJOCO_GL``, inherited through the environment: ``era_common.gl``) and talks to it over one duplex
pipe. The child gets the parent's compiled scene first, on the pipe (``SceneModel``, pickled: the
same model, not a reload of a file; its ``cameras`` are the ones rendered), makes its own
``MjData`` and ``mujoco.Renderer``, and then answers requests, one at a time:

* child -> parent, once: ``("ready", RenderInfo)`` (the GL it found, its ``RenderSettings`` and what
  they resolved to: ``era_common.wire.RenderInfo``), or ``("error", reason)`` when it cannot render
  (no GL) and ends;
* parent -> child: a ``RenderRequest`` (the model's ``qpos`` and, only when they changed, the cut
  polylines, the markings and the blanket's flaps: placed in the child's own model,
  ``era_common.flap_slots``, their angles in ``qpos``);
* child -> parent: ``("frames", [RenderedCamera, ...])`` followed by one ``send_bytes`` per camera
  rendered (those mounted with the request's ``in_hand``), the JPEGs in the same order; or
  ``("failed", reason)`` when rendering raised, and it ends.

It ends by itself when the pipe reaches EOF (the parent closed it or died: at once, with
``os._exit``) or when its parent process is gone, and it ignores SIGINT (a Ctrl-C in a terminal
reaches the whole process group; the parent decides when its renderer stops). It runs at a lower
priority than its parent (``RENDERER_NICE``): short of cores, the physics (or the console) goes first.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from era_common import gl
from era_common.model import SceneModel
from era_common.render_settings import RenderSettings
from era_common.scene_lines import add_polylines, cut_lift_m, simplify_polyline
from era_common.tools import DEFAULT_TOOL
from era_common.wire.control import RenderInfo

#: How often (s) an idle renderer checks that its parent process is still there.
PARENT_CHECK_PERIOD_S = 1.0
#: The renderer's niceness above its parent's: when the cores run short, the physics process (a
#: tenth of a core) gets them first, and the cameras give way.
RENDERER_NICE = 5


@dataclass(frozen=True)
class Marking:
    """A polyline drawn in a colour of its own, as capsules through its points (world frame, m, as
    drawn: not lifted off the blanket like the cuts). ``rgba`` 0..1; ``width_m`` the capsules' diameter."""

    points_m: np.ndarray
    rgba: tuple[float, float, float, float]
    width_m: float


@dataclass(frozen=True)
class RenderRequest:
    """What the parent asks for: render every camera at ``qpos`` (the model's full ``qpos``).

    ``polylines``: the cuts to draw (world frame, m, on the blanket's mid-plane: drawn lifted to
    its outer face), or None to draw the same as last time. ``markings``: further lines to draw,
    each in its own colour (the predicted view's planned cut line), or None for the same as last time.
    ``flaps``: the flaps formed (``era_common.flaps.Flap``, each in its slot ``id``; their angles are in
    ``qpos``), or None for the same as last time. ``in_hand``: the tool on the flange in ``qpos`` (None:
    none): the cameras rendered are those mounted with it (``SceneModel.mounted_cameras``: the fixed
    ones, and a tool camera only while its tool is held; the default, the cutter, carries none).
    """

    qpos: np.ndarray
    polylines: list[np.ndarray] | None
    markings: tuple[Marking, ...] | None = None
    flaps: tuple | None = None
    in_hand: str | None = DEFAULT_TOOL


@dataclass(frozen=True)
class RenderedCamera:
    """One rendered camera: its pose in the state rendered (world frame) and what it cost.

    ``world_p_camera_m``: camera position (m); ``world_q_camera_wxyz``: its orientation, unit
    quaternion scalar first, in MuJoCo's camera convention (the camera looks along its -z axis,
    image up is +y, image right +x); ``fovy_deg``: vertical field of view (deg).
    """

    camera: str
    world_p_camera_m: tuple[float, float, float]
    world_q_camera_wxyz: tuple[float, float, float, float]
    fovy_deg: float
    render_s: float
    encode_s: float


def camera_pose(model: mujoco.MjModel, data: mujoco.MjData, camera_id: int) -> tuple[tuple, tuple, float]:
    """(position m, wxyz, fovy deg) of a camera in the world frame, from ``data`` after ``mj_camlight``."""
    wxyz = np.empty(4)
    mujoco.mju_mat2Quat(wxyz, data.cam_xmat[camera_id])
    return tuple(data.cam_xpos[camera_id].tolist()), tuple(wxyz.tolist()), float(model.cam_fovy[camera_id])


def probe_gl() -> gl.GLInfo:
    """What OpenGL this process renders with (``MUJOCO_GL``'s backend), from a small context of its own
    made current and freed; all ``UNKNOWN`` where none can be made (the renderer's own then fails)."""
    try:
        context = mujoco.GLContext(16, 16)
    except Exception:
        return gl.GLInfo()
    try:
        context.make_current()
        return gl.current_gl_info()
    except Exception:
        return gl.GLInfo()
    finally:
        context.free()


def fit_framebuffer(model: mujoco.MjModel, width: int, height: int) -> None:
    """Size ``model``'s offscreen framebuffer (``vis.global_.offwidth`` x ``offheight``, px) to the pictures
    rendered, ``width`` x ``height``, where they fit in it (else leave it: ``mujoco.Renderer`` refuses them,
    as before).

    MuJoCo makes that buffer (colour and depth, each of its ``offsamples``, and the resolve buffer)
    at the model's size whatever the size rendered: the scene's 1280x960 for 640x480 cameras holds
    four times the pixels used. The pictures are the same bytes (``benchmarks/bench_renderer_memory.py``).
    """
    glob = model.vis.global_
    if width <= glob.offwidth and height <= glob.offheight:
        glob.offwidth, glob.offheight = int(width), int(height)


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    """The JPEG of an RGB image (height x width x 3, uint8) at ``quality`` (1..100), by OpenCV (its
    libjpeg-turbo, 4:2:0 chroma). RuntimeError if OpenCV fails.

    OpenCV takes BGR: ``cvtColor`` makes a contiguous BGR copy (about 0.1 ms at 640x480). Handing
    it the flipped view ``rgb[:, :, ::-1]`` gives the same bytes for several times the CPU: OpenCV
    first copies an array with a negative stride the slow way (``benchmarks/bench_render.py``)."""
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return jpeg.tobytes()


class Renderer:
    """Renders and encodes every camera of ``scene`` from a ``RenderRequest`` (in the child), with
    ``settings`` resolved on the GL found (``info``)."""

    def __init__(self, scene: SceneModel, width: int, height: int, settings: RenderSettings):
        self.scene = scene
        self.model = scene.model  # this process's own copy (unpickled): its settings are changed here
        self.data = mujoco.MjData(self.model)
        # Anti-aliasing is fixed when the GL context's buffers are made: resolved on a probe context first.
        found = probe_gl()
        offsamples = settings.offsamples(found.renderer, found.max_samples)
        self.model.vis.quality.offsamples = offsamples
        fit_framebuffer(self.model, width, height)
        self.renderer = mujoco.Renderer(self.model, height=height, width=width)  # GL failures raise here
        self.jpeg_quality = settings.jpeg_quality
        self.info = RenderInfo(
            gl_renderer=found.renderer,
            gl_vendor=found.vendor,
            gl_version=found.version,
            antialias=settings.antialias,
            offsamples=offsamples,
            jpeg_quality=settings.jpeg_quality,
        )
        self.polylines: list = []
        self.markings: tuple[Marking, ...] = ()
        self.lift_m = cut_lift_m(scene.blanket.normal, scene.blanket.thickness)

    def render(self, request: RenderRequest) -> tuple[list[RenderedCamera], list[bytes]]:
        if request.polylines is not None:  # drawn simplified: a capsule per straight run, not per 2 mm sample
            self.polylines = [simplify_polyline(line) for line in request.polylines]
        if request.markings is not None:
            self.markings = request.markings
        if request.flaps is not None:
            self.scene.flap_slots.show(self.model, self.scene.blanket, request.flaps)
        self.data.qpos[:] = request.qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        cameras, jpegs = [], []
        for name in self.scene.mounted_cameras(request.in_hand):
            cam_id = self.scene.camera_ids[name]
            t0 = time.perf_counter()
            self.renderer.update_scene(self.data, camera=cam_id)
            if self.polylines:
                add_polylines(self.renderer.scene, self.polylines, lift_m=self.lift_m)
            for marking in self.markings:
                rgba = np.asarray(marking.rgba, np.float32)
                add_polylines(self.renderer.scene, [marking.points_m], rgba, marking.width_m)
            rgb = self.renderer.render()
            t1 = time.perf_counter()
            try:
                jpeg = encode_jpeg(rgb, self.jpeg_quality)
            except RuntimeError as exc:
                raise RuntimeError(f"{exc} for camera {name}") from None
            t2 = time.perf_counter()
            position, wxyz, fovy = camera_pose(self.model, self.data, cam_id)
            cameras.append(RenderedCamera(name, position, wxyz, fovy, t1 - t0, t2 - t1))
            jpegs.append(jpeg)
        return cameras, jpegs

    def close(self) -> None:
        self.renderer.close()


def serve(conn, width: int, height: int, settings: RenderSettings, parent_pid: int) -> None:
    """The renderer process's main: read the scene (a ``SceneModel``) from ``conn``, say it is ready
    (with its ``RenderInfo``), then answer ``RenderRequest``s on it until EOF or the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.nice(RENDERER_NICE)
    try:
        scene = conn.recv()
    except EOFError:
        return
    try:
        renderer = Renderer(scene, width, height, settings)
    except Exception as exc:  # no GL (MUJOCO_GL=disable, a failing EGL): the parent runs without cameras
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        conn.close()
        return
    try:
        conn.send(("ready", renderer.info))
        while True:
            if not conn.poll(PARENT_CHECK_PERIOD_S):
                if os.getppid() != parent_pid:
                    return  # orphaned: the parent died without closing the pipe
                continue
            try:
                request = conn.recv()
            except EOFError:
                # The parent closed the pipe (stopping) or died. Exit at once: nothing here needs
                # saving, the kernel frees the GL context with the process, and every step of an
                # interpreter's teardown at nice +5 on busy cores is time the parent's shutdown waits.
                os._exit(0)
            try:
                cameras, jpegs = renderer.render(request)
            except Exception as exc:
                conn.send(("failed", f"{type(exc).__name__}: {exc}"))
                return
            conn.send(("frames", cameras))
            for jpeg in jpegs:
                conn.send_bytes(jpeg)
    except (BrokenPipeError, ConnectionResetError, EOFError):
        os._exit(0)  # the parent went away mid-answer (stopping while a render ran): at once, as above
    finally:
        renderer.close()
        conn.close()
