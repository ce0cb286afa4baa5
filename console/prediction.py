"""The predicted tool-camera view: the tool camera as it will see the scene at the commanded pose.

Under a 5 s round trip every real picture of the blade is a downlink delay old and shows where the
arm *was*; this one shows, on the ground, where it *will be* (the predictive display). It renders
the same MJCF the sim renders (``era_common.model``: the camera mounts on the last link), at the
ghost's joint angles, with the cuts made so far and the planned cut line drawn on the blanket, in a
renderer process of its own (``era_common.render_process``, the sim cameras' renderer: never in the
process that runs the physics, which ``era-teleop`` shares with the console), with the sim's
anti-aliasing and JPEG quality once ``P/sim/info`` gives them (``render``: what the sim's renderer
resolved them to, so both pictures compare whatever GL each side has; until then its own ``auto``).

``PredictedView.update(q_rad, cuts_m, line_m, tool_in_hand=...)`` is cheap (a comparison and, when something changed
beyond ``min_change_rad`` / ``min_line_change_m``, a copy under a lock and a byte on a pipe); the
view's thread renders the newest wanted state whenever the renderer is free (the latest request
wins, nothing queues) and hands the JPEG to ``on_frame(meta, jpeg)``. While nothing changes it costs
nothing: no render, no wake-up. Where MuJoCo cannot render (``MUJOCO_GL=disable``, no EGL, a renderer
that dies), ``error`` says why and the console runs on without the prediction.

``meta`` (what ``console.frame_channel.FrameHub.put_frame`` needs, and what the page's overlay
projects with): ``seq`` (counting renders from 0), ``stamp`` (wall time, s, of the ``update`` that
asked for this picture), ``width``, ``height`` (px), ``position`` (m), ``wxyz`` (unit quaternion,
scalar first): the camera's world pose in MuJoCo's camera frame (looking along -z, image up +y),
``fovy_deg``, ``predicted`` (true), ``q`` (the joint angles rendered, rad), ``render_s`` (the
renderer's render + encode time).
"""

from __future__ import annotations

import copy
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_ready

import numpy as np

from console.flaps import ShownFlap
from era_common import gl, render_process
from era_common.cameras import DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX
from era_common.kinematics import as_joint_angles
from era_common.model import SceneModel
from era_common.render_client import RendererClient, RendererFailedError, RendererStoppingError, WakePipe
from era_common.render_settings import RenderSettings
from era_common.tools import DEFAULT_TOOL
from era_common.wire import RenderInfo, SimInfo

log = logging.getLogger("era.console.prediction")

#: The name the console's frame channel carries the predicted view under (``FrameHub(local=...)``).
PREDICTED_NAME = "predicted"
#: The planned line's colour (0..255, as the console's colours): cyan, apart from the gold blanket, the
#: dark cuts and the grey arm.
DEFAULT_LINE_RGB = (25, 215, 240)
#: The planned line's width (m): 5 mm is two pixels or more at 640x480 from a metre away.
LINE_WIDTH_M = 0.005
#: How far above the blanket's outer face the planned line's axis runs (m). The cuts' capsules (4 mm,
#: axis 1.5 mm above the face) reach higher, so a cut along the line shows over it, edged with it.
LINE_LIFT_M = 0.0005
#: A joint that moved less than this (rad) since the last picture asked for changes no pixel worth a
#: render: the camera rides 5 m out, where 1e-5 rad is 0.05 mm (the sim's cameras use the same).
MIN_CHANGE_RAD = 1e-5
#: A flap that turned less than this (deg) since the last picture is not drawn again (the sim's blanket
#: telemetry says a turning flap's angle every 0.5°).
MIN_FLAP_CHANGE_DEG = 0.05
#: A planned line end that moved less than this (m) is not redrawn (a tenth of a millimetre).
MIN_LINE_CHANGE_M = 1e-4
START_TIMEOUT_S = 60.0  # the renderer process's start-up (a fresh interpreter importing MuJoCo)
RENDER_TIMEOUT_S = 30.0  # one render before the renderer counts as hung


@dataclass(frozen=True)
class _Wanted:
    """The newest state asked for (world frame, m; rad)."""

    q_rad: np.ndarray
    cuts_m: tuple[np.ndarray, ...]
    line_m: np.ndarray | None
    line_rgb: tuple[int, int, int]
    stamp: float  # wall time of the update that asked for it
    asked_s: float  # monotonic time of that update
    cuts_version: int
    line_version: int
    tool_in_hand: str | None = DEFAULT_TOOL  # on the flange (None: none), the other tools in their slots
    flaps: tuple[ShownFlap, ...] = ()  # the flaps (each in its slot) at their angles
    flaps_version: int = 0  # counts changes of the flaps' geometry (their angles are in qpos)


def _as_points(points, what: str) -> np.ndarray:
    """A polyline as an (n, 3) float array of finite points (world, m); ValueError otherwise."""
    arr = np.asarray(points, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or not np.isfinite(arr).all():
        raise ValueError(f"{what} must be a list of finite [x, y, z] points (m), got shape {arr.shape}")
    return arr


def camera_settings(info: SimInfo, camera: str = "tool") -> dict:
    """The ``width``, ``height`` and ``fovy_deg`` of ``camera`` in a ``P/sim/info`` reply (those it
    gives; empty when the sim lists no such camera: cameras off) and ``render``, the settings that
    render as the sim's renderer does (its ``render``: the samples per pixel and JPEG quality it
    resolved to, not its ``auto``), for ``PredictedView(**settings)`` or ``PredictedView.configure(**settings)``."""
    for entry in info.cameras or ():
        if entry.name == camera:
            settings = {"width": entry.width_px, "height": entry.height_px, "fovy_deg": entry.fovy_deg}
            if info.render is not None:
                settings["render"] = RenderSettings.same_as(info.render.offsamples, info.render.jpeg_quality)
            return {ours: value for ours, value in settings.items() if value is not None}
    return {}


class PredictedView:
    """The tool camera rendered on the ground at a given arm pose, in a renderer process of its own.

    Args:
        scene_model: the scene (the same MJCF the sim loads); its camera ``camera`` is rendered.
        on_frame: called from the view's thread with ``(meta, jpeg)`` for every picture (module docstring).
        width, height: image size (px): the sim's camera size (``P/sim/info``, ``camera_settings``).
        fovy_deg: vertical field of view (deg); None: the model's (the sim's, unless it says otherwise).
        camera: the wire name of the camera to predict (default ``tool``).
        render: anti-aliasing and JPEG quality (None: ``RenderSettings()``, resolved on this console's GL,
            until ``configure`` gives the sim's: ``camera_settings``).
        min_change_rad, min_line_change_m: changes below these draw no new picture.
        min_interval_s: the least time between the starts of two renders (s; a CPU cap): a change after
            a quiet spell renders at once, changes that follow within it wait, and the newest of them
            renders when it has passed. 0: as fast as the renderer goes.
        line_rgb: the planned line's default colour (0..255), unless ``update`` gives one.
        on_error: called once, from the view's thread, with ``error`` when there is no prediction.

    The renderer process starts in the view's thread: the constructor returns at once, ``update``
    may be called before the renderer is ready (its picture comes when it is), ``wait_ready`` waits.
    """

    def __init__(
        self,
        scene_model: SceneModel,
        on_frame: Callable[[dict, bytes], None],
        width: int = DEFAULT_WIDTH_PX,
        height: int = DEFAULT_HEIGHT_PX,
        fovy_deg: float | None = None,
        camera: str = "tool",
        render: RenderSettings | None = None,
        min_change_rad: float = MIN_CHANGE_RAD,
        min_line_change_m: float = MIN_LINE_CHANGE_M,
        min_interval_s: float = 0.0,
        line_rgb: Sequence[int] = DEFAULT_LINE_RGB,
        on_error: Callable[[str], None] | None = None,
    ):
        specs = {c.name: c for c in scene_model.cameras}
        if camera not in specs:
            raise ValueError(f"camera {camera!r} is not one of the scene's cameras {tuple(specs)}")
        self.scene_model = scene_model
        self.camera = camera
        self.on_frame = on_frame
        self.on_error = on_error
        self.min_change_rad = float(min_change_rad)
        self.min_line_change_m = float(min_line_change_m)
        self.min_interval_s = float(min_interval_s)
        self._render_started_s = -np.inf  # monotonic
        self.line_rgb = _rgb(line_rgb)
        self._settings = self._checked_settings(width, height, fovy_deg, render or RenderSettings())
        self._restart = False
        blanket = scene_model.blanket
        self._line_lift_m = blanket.normal * (blanket.thickness / 2 + LINE_LIFT_M)
        self._lock = threading.Lock()
        self._wanted: _Wanted | None = None
        self._pending = False
        self._cuts_given: object = None  # the cuts object last given (the same object: not compared again)
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._done = threading.Event()  # ready, or no prediction (error set)
        self._wake = WakePipe()  # update, configure and close wake the view's thread
        self._renderer: RendererClient | None = None
        self.error: str | None = None
        #: Counters (read by benchmarks and tests): pictures rendered; the renderer's own render and
        #: encode seconds; per picture, update() to on_frame (s), the newest last.
        self.renders = 0
        self.render_time_s = 0.0
        self.encode_time_s = 0.0
        self.latencies_s: deque[float] = deque(maxlen=1000)
        self._seq = 0
        self._thread = threading.Thread(target=self._run, name="predicted-view", daemon=True)
        self._thread.start()

    # -- the operator's side -------------------------------------------------------------------
    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the pictures (px)."""
        width, height, _fovy, _render = self._settings
        return width, height

    @property
    def render_settings(self) -> RenderSettings:
        """The anti-aliasing and JPEG quality asked for (the sim's, once ``configure`` gave them)."""
        return self._settings[3]

    @property
    def render_info(self) -> RenderInfo | None:
        """What the running renderer renders with (GL found, settings, what they resolved to), once ready."""
        renderer = self._renderer
        return None if renderer is None or not self.ready else renderer.info

    @property
    def ready(self) -> bool:
        """True once the renderer answered that it can render (and until it fails)."""
        return self._ready.is_set() and self.error is None

    @property
    def pid(self) -> int | None:
        """The renderer process's pid (None before it started)."""
        renderer = self._renderer
        return None if renderer is None else renderer.pid

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> bool:
        """Wait until the renderer is ready (True) or there is no prediction (False: ``error`` says why)."""
        self._done.wait(timeout_s)
        return self.ready

    def update(
        self,
        q_rad,
        cuts_m=(),
        line_m=None,
        line_rgb: Sequence[int] | None = None,
        stamp: float | None = None,
        tool_in_hand: str | None = DEFAULT_TOOL,
        flaps: Sequence[ShownFlap] = (),
    ) -> bool:
        """Ask for the picture at joint angles ``q_rad`` (6, rad) with the cuts ``cuts_m`` (polylines,
        world frame, m, as ``P/tm/blanket`` gives them: on the blanket's mid-plane) and the planned line
        ``line_m`` (its points, world frame, m, on the mid-plane as the cut handles are; None: no line),
        drawn in ``line_rgb`` (0..255, as ``console.cut_gizmo``'s colours; default the view's).
        Cheap; True when it asked for a new picture (something changed beyond the thresholds), False
        when the last one still shows it. ``stamp``: wall time to put in the picture's meta (default: now);
        ``tool_in_hand``: the tool drawn on the flange (a name of ``era_common.tools``, None: none), the
        others in their slots; ``flaps``: the flaps drawn, each in its slot at its angle
        (``console.flaps.telemetered_flaps``: ids within the model's slots)."""
        q = as_joint_angles(q_rad)
        if tool_in_hand is not None and tool_in_hand not in self.scene_model.tools:
            raise ValueError(f"unknown tool {tool_in_hand!r}; valid: {', '.join(self.scene_model.tools)} or None")
        line = None if line_m is None else _as_points(line_m, "line_m")
        flaps = tuple(flaps)
        n_slots = len(self.scene_model.flap_slots.slots)
        if any(not 0 <= f.flap.id < n_slots for f in flaps):
            ids = [f.flap.id for f in flaps]
            raise ValueError(f"a flap's id must name one of the model's {n_slots} slots, got {ids}")
        rgb = self.line_rgb if line_rgb is None else _rgb(line_rgb)
        with self._lock:
            last = self._wanted
            if cuts_m is self._cuts_given and last is not None:
                cuts, cuts_changed = last.cuts_m, False
            else:
                cuts = tuple(_as_points(c, "each cut") for c in cuts_m)
                cuts_changed = last is None or not _same_polylines(cuts, last.cuts_m)
                self._cuts_given = cuts_m
            line_changed = last is None or self._line_moved(line, rgb, last)
            moved = last is None or float(np.max(np.abs(q - last.q_rad))) > self.min_change_rad
            moved = moved or tool_in_hand != last.tool_in_hand
            flaps_changed = last is None or [f.flap for f in flaps] != [f.flap for f in last.flaps]
            moved = moved or flaps_changed or _flaps_turned(flaps, last.flaps)
            if not (moved or cuts_changed or line_changed) or self._stop.is_set() or self.error is not None:
                return False
            self._wanted = _Wanted(
                q.copy(),
                cuts if cuts_changed or last is None else last.cuts_m,
                line if line_changed or last is None else last.line_m,
                rgb if line_changed or last is None else last.line_rgb,
                time.time() if stamp is None else float(stamp),
                time.monotonic(),
                (0 if last is None else last.cuts_version) + (1 if cuts_changed else 0),
                (0 if last is None else last.line_version) + (1 if line_changed else 0),
                tool_in_hand,
                flaps,
                (0 if last is None else last.flaps_version) + (1 if flaps_changed else 0),
            )
            wake = not self._pending
            self._pending = True
        if wake:
            self._wake.wake()
        return True

    def _line_moved(self, line: np.ndarray | None, rgb: tuple, last: _Wanted) -> bool:
        if (line is None) != (last.line_m is None) or rgb != last.line_rgb:
            return True
        if line is None:
            return False
        return line.shape != last.line_m.shape or float(np.max(np.abs(line - last.line_m))) > self.min_line_change_m

    def configure(
        self,
        width: int | None = None,
        height: int | None = None,
        fovy_deg: float | None = None,
        render: RenderSettings | None = None,
    ) -> bool:
        """Take the sim's camera size, field of view and render settings (``camera_settings(info)``) once
        known; when the pictures would differ from the view's, the renderer restarts with them and
        renders the newest state again (render settings the running renderer resolved to already, as
        ``off`` where its ``auto`` was off, restart nothing). True when it restarts."""
        cur_w, cur_h, cur_fovy, cur_render = self._settings
        settings = self._checked_settings(
            cur_w if width is None else width,
            cur_h if height is None else height,
            cur_fovy if fovy_deg is None else fovy_deg,
            cur_render if render is None else render,
        )
        if settings == self._settings:
            return False
        with self._lock:
            restart = settings[:3] != self._settings[:3] or not self._renders_as(settings[3])
            self._settings = settings
            self._restart = self._restart or restart
        if restart:
            self._wake.wake()
        return restart

    def _renders_as(self, render: RenderSettings) -> bool:
        """Whether the running renderer's pictures are those ``render`` would give on its GL."""
        info = self.render_info
        return (
            info is not None
            and info.offsamples == render.offsamples(info.gl_renderer)
            and info.jpeg_quality == render.jpeg_quality
        )

    def close(self) -> None:
        """End the view's thread and its renderer process (the render in progress finishes first)."""
        self._stop.set()
        self._wake.wake()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=RENDER_TIMEOUT_S)
        self._end_renderer()
        if not self._thread.is_alive():
            self._wake.close()

    def __enter__(self) -> PredictedView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals -----------------------------------------------------------------------------
    def _checked_settings(self, width, height, fovy_deg, render: RenderSettings) -> tuple:
        width, height = int(width), int(height)
        if not (16 <= width <= 4096 and 16 <= height <= 4096):
            raise ValueError(f"predicted view size {width}x{height} out of range 16..4096")
        cam_id = self.scene_model.camera_ids[self.camera]
        fovy = float(self.scene_model.model.cam_fovy[cam_id] if fovy_deg is None else fovy_deg)
        if not 1.0 <= fovy <= 179.0:
            raise ValueError(f"predicted view fovy_deg {fovy} out of range 1..179")
        if not isinstance(render, RenderSettings):
            raise ValueError(f"predicted view render settings must be a RenderSettings, got {render!r}")
        return width, height, fovy, render

    def _render_scene(self) -> SceneModel:
        """The scene the renderer gets: only this camera, at the view's field of view and size."""
        width, height, fovy, _render = self._settings
        model = copy.copy(self.scene_model.model)
        model.cam_fovy[self.scene_model.camera_ids[self.camera]] = fovy
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        spec = next(c for c in self.scene_model.cameras if c.name == self.camera)
        return SceneModel(model, cameras=(spec,))

    def _fail(self, reason: str) -> None:
        self.error = f"no predicted view: {reason}"
        log.warning("%s; the console runs on without it", self.error)
        self._done.set()
        if self.on_error is not None:
            self.on_error(self.error)

    def _run(self) -> None:
        try:
            disabled = gl.rendering_disabled_reason()
            if disabled is not None:
                self._fail(disabled)
                return
            gl.choose_mujoco_gl()  # the renderer process inherits it (era-console imports no sim_server)
            while not self._stop.is_set():
                self._serve_one_renderer()
        except RendererStoppingError:
            return
        except RendererFailedError as exc:
            self._fail(str(exc))
        except Exception as exc:  # the console runs on without the prediction, whatever broke it
            log.exception("the predicted view failed")
            self._fail(f"{type(exc).__name__}: {exc}")
        finally:
            self._end_renderer()
            self._done.set()

    def _serve_one_renderer(self) -> None:
        """Start a renderer with the current settings, then render wanted states until a restart."""
        with self._lock:
            self._restart = False
            width, height, _fovy, render = self._settings
        self._start_renderer(width, height, render)
        self._ready.set()
        self._done.set()
        sent_cuts = sent_line = sent_flaps = -1  # versions the renderer has (a new renderer has none)
        with self._lock:
            self._pending = self._wanted is not None
        while True:
            with self._lock:
                pending, restart = self._pending, self._restart
            hold_s = self._render_started_s + self.min_interval_s - time.monotonic()
            if not self._stop.is_set():
                if not (pending or restart):
                    # Blocks until an update, configure or close writes to the wake pipe, or the
                    # renderer ends: no polling, nothing runs while nothing changes.
                    wait_ready([self._renderer.sentinel, self._wake])
                elif pending and not restart and hold_s > 0:
                    wait_ready([self._renderer.sentinel, self._wake], timeout=hold_s)  # the CPU cap
            self._wake.drain()
            if self._stop.is_set():
                raise RendererStoppingError
            self._renderer.raise_if_ended()
            with self._lock:
                if self._restart:
                    self._ready.clear()
                    self._end_renderer()
                    return
                if time.monotonic() < self._render_started_s + self.min_interval_s:
                    continue  # woken within the interval (a newer update): it waits its turn
                wanted, self._pending = (self._wanted if self._pending else None), False
            if wanted is not None:
                self._render_started_s = time.monotonic()
                self._render(
                    wanted,
                    sent_cuts != wanted.cuts_version,
                    sent_line != wanted.line_version,
                    sent_flaps != wanted.flaps_version,
                )
                sent_cuts, sent_line, sent_flaps = wanted.cuts_version, wanted.line_version, wanted.flaps_version

    def _start_renderer(self, width: int, height: int, render: RenderSettings) -> None:
        renderer = RendererClient("predicted-view-renderer", self._stop, self._wake)
        with self._lock:
            self._renderer = renderer
        info = renderer.start(self._render_scene(), width, height, render, START_TIMEOUT_S)
        log.info(
            "predicted %s view: renderer pid %d, %dx%d, %s", self.camera, renderer.pid, width, height, info.describe()
        )

    def _end_renderer(self) -> None:
        renderer = self._renderer
        if renderer is not None:
            renderer.end()

    def _render(self, wanted: _Wanted, send_cuts: bool, send_line: bool, send_flaps: bool = True) -> None:
        qpos = self.scene_model.qpos_for(wanted.q_rad, wanted.tool_in_hand)  # the others in their slots
        slots = self.scene_model.flap_slots
        for shown in wanted.flaps:  # the hinges' angles; the renderer places the slots (flap_slots.show)
            qpos[slots.slot(shown.flap.id).qpos_adr] = np.radians(shown.angle_deg)
        markings = None
        if send_line:
            markings = ()
            if wanted.line_m is not None:
                markings = (
                    render_process.Marking(
                        wanted.line_m + self._line_lift_m, (*np.divide(wanted.line_rgb, 255), 1.0), LINE_WIDTH_M
                    ),
                )
        request = render_process.RenderRequest(
            qpos,
            list(wanted.cuts_m) if send_cuts else None,
            markings,
            tuple(f.flap for f in wanted.flaps) if send_flaps else None,
        )
        ((camera, jpeg),) = self._renderer.render(request, RENDER_TIMEOUT_S)
        width, height, _fovy, _render = self._settings
        self.renders += 1
        self.render_time_s += camera.render_s
        self.encode_time_s += camera.encode_s
        meta = {
            "seq": self._seq,
            "stamp": wanted.stamp,
            "width": width,
            "height": height,
            "position": list(camera.world_p_camera_m),
            "wxyz": list(camera.world_q_camera_wxyz),
            "fovy_deg": camera.fovy_deg,
            "predicted": True,
            "q": wanted.q_rad.tolist(),
            "render_s": round(camera.render_s + camera.encode_s, 6),
        }
        self._seq += 1
        self.latencies_s.append(time.monotonic() - wanted.asked_s)
        self.on_frame(meta, jpeg)


def _rgb(values: Sequence[int]) -> tuple[int, int, int]:
    rgb = tuple(int(v) for v in values)
    if len(rgb) != 3 or not all(0 <= v <= 255 and v == w for v, w in zip(rgb, values, strict=True)):
        raise ValueError(f"a colour must be three integers within 0..255, got {values!r}")
    return rgb


def _flaps_turned(a: tuple[ShownFlap, ...], b: tuple[ShownFlap, ...]) -> bool:
    """Some flap of ``a`` stands more than ``MIN_FLAP_CHANGE_DEG`` from its angle in ``b`` (same flaps)."""
    return any(abs(x.angle_deg - y.angle_deg) > MIN_FLAP_CHANGE_DEG for x, y in zip(a, b, strict=True))


def _same_polylines(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> bool:
    return len(a) == len(b) and all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(a, b, strict=True))
