"""The ground operator's console: a viser web app over ``TeleopClient`` (no private channel).

Layout (one shared GUI: every browser tab shows the same state, units included):
    * always in view, whatever tab is open: the status banner (telemetry live / lost, age,
      who holds command), the Stop button (also the Esc key, from any tab), and the camera panes
      over the 3D view (``console/static/console.js``, fed outside viser: ``console.frame_channel``);
    * tabs: **Operate** (task state and phase, cut line, Start autonomous cut, Abort), **Joints**
      (six sliders in degrees or radians beside the telemetered angles; the translucent ghost arm
      follows them at once: the predictive display), **Link** (editable delays, telemetry age,
      commands in flight, telemetry dropped as malformed), **Events** (and the flight recorder:
      ``console.record_panel``), **Authority**.

The page is served through ``console.front_door`` (one public port: viser behind it on a private
loopback port, the console's own routes under ``/era/``). A refresh thread (``REFRESH_HZ``)
drives the scene and the widgets from the client's latest state, so viser's batching never sees
more than one update per node per frame.
"""

from __future__ import annotations

import contextlib
import functools
import html
import io
import logging
import threading
import time
from dataclasses import dataclass

import numpy as np
import viser

from console.client import TeleopClient
from console.cut_gizmo import FEASIBLE_RGB, INFEASIBLE_RGB, PENDING_RGB, CutGizmo, Feasibility
from console.frame_channel import FrameHub
from console.front_door import FrontDoor
from console.frustums import CameraFrustums
from console.page import BOOTSTRAP_HTML, page_routes
from console.plots import AgePlot, CutPlots, JointPlots
from console.prediction import PREDICTED_NAME, PredictedView, camera_settings
from console.record_panel import add_record_panel
from console.scene import MAX_DRAWN_DISTANCE_M, ConsoleScene
from console.telemetry import shown_key
from console.workspace import WorkspaceCloud, limit_warnings
from era_common.kinematics import JOINT_NAMES
from era_common.link_settings import link_field
from era_common.model import SceneModel

log = logging.getLogger("era.console")

REFRESH_HZ = 20.0  # scene updates (coalesced to the latest pose)
POSE_RESOLUTION_RAD = 1e-5  # 0.05 mm at the 5 m tip: smaller changes are not drawn
TEXT_EVERY = 4  # text panels every 4th refresh (5 Hz): readable, and no layout churn
LIVE_SEND_PERIOD_S = 0.2  # live mode sends at most 5 targets per second
TELEMETRY_LOST_S = 2.0  # no joint state for this long (beyond the delay) raises the banner
EVENT_ROWS = 12
VISER_STOP_WAIT_S = 0.5  # how long close() waits for viser's own stop
GHOST_APART_RAD = np.radians(0.2)  # the ghost is hidden while within this of the telemetered arm
LIMIT_WARNING_RAD = np.radians(2.0)  # a ghost joint this close to a limit is named in the Joints tab
UNSENT_RAD = 1.5e-3  # sliders this far from what was last sent hold an edit not sent yet
PREDICT_PERIOD_S = 0.2  # the predicted view renders at most 5 times a second (each render ~25 ms of CPU)
PREVIEW_SPEEDUP = 5.0  # the preview plays the plan this much faster than planned, unless changed


@dataclass(frozen=True)
class AngleUnit:
    """How the joint sliders show angles; the wire is always radians."""

    name: str
    symbol: str
    per_rad: float
    step: float  # slider step, in this unit
    precision: int  # decimals the slider keeps (its step's)
    digits: int  # decimals the tables show

    def show(self, rad: float) -> str:
        """An angle (rad) in this unit, fixed point, or exponent form when absurdly large."""
        value = rad * self.per_rad
        return f"{value:+.{self.digits}f}{self.symbol}" if abs(value) < 1e6 else f"{value:+.3e}{self.symbol}"


DEGREES = AngleUnit("degrees", "°", 180.0 / np.pi, 0.1, 1, 2)
RADIANS = AngleUnit("radians", " rad", 1.0, 0.001, 3, 4)
ANGLE_UNITS = {u.name: u for u in (DEGREES, RADIANS)}


class ConsoleApp:
    """The console on a viser server.

    Args:
        client: the ground client (the console's only link to the sim).
        host, port: where viser serves (default loopback only).
        scene_model: the MJCF scene (the same the sim loads).
    """

    def __init__(
        self, client: TeleopClient, host: str = "127.0.0.1", port: int = 8080, scene_model: SceneModel | None = None
    ):
        self.client = client
        self.scene_model = scene_model or SceneModel()
        # viser on a private loopback port; the public one is the front door's (console.front_door).
        with contextlib.redirect_stdout(io.StringIO()):  # viser prints its private address: not the user's
            self.server = viser.ViserServer(host="127.0.0.1", port=0, label="ERA teleop console", verbose=False)
        self.frames = FrameHub(client, tuple(c.name for c in self.scene_model.cameras), local=(PREDICTED_NAME,))
        predicted_pane = {"name": PREDICTED_NAME, "label": "tool camera, predicted", "predicted": True}
        routes = page_routes(self.frames, self.scene_model.cameras, (predicted_pane,))
        try:
            self.front_door = FrontDoor(host, port, ("127.0.0.1", self.server.get_port()), routes)
        except OSError:
            self.frames.close()
            self.server.stop()
            raise
        self.server.gui.configure_theme(
            show_share_button=False, control_width="large", dark_mode=True, brand_color=(212, 160, 50)
        )
        self.scene = ConsoleScene(self.server, self.scene_model)
        # Off by default: each thumbnail is a scene update, and with software WebGL each costs a 3D frame.
        # The tool camera as it will see the scene at the ghost pose, rendered in a process of its own.
        self.prediction = PredictedView(
            self.scene_model,
            lambda meta, jpeg: self.frames.put_frame(PREDICTED_NAME, meta, jpeg),
            on_error=lambda reason: self.frames.set_note(PREDICTED_NAME, f"no prediction: {reason}"),
            min_interval_s=PREDICT_PERIOD_S,  # the first change after a quiet spell renders at once
        )
        self.frustums = CameraFrustums(self.server, self.client, self.scene_model, visible=False)
        self.workspace = WorkspaceCloud(self.server, self.scene_model)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ghost_q = self.scene_model.home_qpos.copy()
        self._unit = DEGREES
        self._synced_q: np.ndarray | None = None  # slider values last sent or taken from telemetry
        self._seen_target: np.ndarray | None = None
        self._last_edit_s = -np.inf
        self._live_pending = False
        self._last_live_send = 0.0
        self._unshown_cameras: set = set()  # cameras the sim has and this console has no pane for
        self._cuts_seq = None
        self._authority: dict = {"holder": None, "since": None}
        self._authority_event_seq = -1
        self._tick = 0
        self._drawn_q: np.ndarray | None = None
        self._lost: bool | None = None
        self._build_gui()
        self._cuts_m: list[list] = []  # the cuts so far, for the page's overlay (world frame, m)
        self._preview: threading.Thread | None = None
        self._preview_stop = threading.Event()
        self.previewing = False
        self.gizmo = CutGizmo(self.server, self.scene_model, self._on_feasibility, self._telemetered_q)
        self._send_overlay()
        self._thread = threading.Thread(target=self._refresh_loop, name="console-refresh", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        """The public web port (the front door's)."""
        return self.front_door.port

    @property
    def url(self) -> str:
        host = self.front_door.host
        return f"http://{f'[{host}]' if ':' in host else host}:{self.port}"

    def close(self) -> None:
        """Stop the refresh thread, the gizmo's checker and viser: well under a second, browsers open."""
        self._stop.set()
        self._preview_stop.set()
        self._thread.join(timeout=2.0)
        if self._preview is not None:
            self._preview.join(timeout=2.0)  # it puts the ghost back: before viser stops
        self.gizmo.close()
        self.recorder.close()  # a recording in progress ends with a whole file
        self.prediction.close()
        for view in (self.joint_plots, self.age_plot, self.cut_plots, self.frustums, self.workspace):
            view.close()
        self.frames.close()
        self.front_door.close()
        _cut_off_browsers(self.server)
        # viser's stop can still wait seconds on a socket the cut-off could not reach (a browser's
        # half-open one): give it VISER_STOP_WAIT_S, then leave the rest to the process exit (its
        # threads are daemons; the sockets close with the process).
        stopper = threading.Thread(target=self.server.stop, name="viser-stop", daemon=True)
        stopper.start()
        stopper.join(timeout=VISER_STOP_WAIT_S)
        if stopper.is_alive():
            log.info("viser still closing browser connections after %.1f s: left to the exit", VISER_STOP_WAIT_S)

    # -- layout ------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        """Banner, Stop and the tabs (one builder per tab); the camera panes are the page script's."""
        gui = self.server.gui
        self.banner = gui.add_html(self._banner_html(None), order=0)
        gui.add_html(BOOTSTRAP_HTML, order=1)  # loads console/static/console.js: camera panes, keys
        self.stop_button = gui.add_button(
            "Stop (Esc)",
            icon=viser.Icon.HAND_STOP,
            color="red",
            hint="hold the arm where it is and cancel any task; accepted from any operator",
            order=2,
        )
        self.stop_button.on_click(lambda event: self._stop_arm(event))
        self.stop_command = gui.add_command(
            "Stop the arm", description="hold the arm where it is; cancels any task", hotkey="escape"
        )
        self.stop_command.on_trigger(lambda event: self._stop_arm(event))
        self.tabs = gui.add_tab_group(order=3)
        with self.tabs.add_tab("Operate"):
            self._build_task_panel()
            self._build_cut_panel()
        with self.tabs.add_tab("Joints"):
            self._build_joints_panel()
        with self.tabs.add_tab("Link"):
            self._build_link_panel()
        with self.tabs.add_tab("Events"):
            self._build_events_panel()
            self.recorder = add_record_panel(
                gui, self.client, container=gui.add_folder("Flight recorder"), scene_model=self.scene_model
            )
        with self.tabs.add_tab("Authority"):
            self._build_authority_panel()

    def _build_authority_panel(self) -> None:
        gui = self.server.gui
        self.authority_status = gui.add_markdown(self._authority_markdown())
        self.take_button = gui.add_button(
            "Take command",
            icon=viser.Icon.STEERING_WHEEL,
            hint="claim command authority (takes it from another operator)",
        )
        take = functools.partial(self.client.claim_authority, force=True)
        self.take_button.on_click(lambda _e: self._request_authority(take))
        self.release_button = gui.add_button("Release command", icon=viser.Icon.HAND_OFF)
        self.release_button.on_click(lambda _e: self._request_authority(self.client.release_authority))

    def _build_joints_panel(self) -> None:
        gui = self.server.gui
        self.units = gui.add_dropdown(
            "Angles",
            tuple(ANGLE_UNITS),
            initial_value=self._unit.name,
            hint="how the sliders and the table show angles (shared by every browser tab; the wire is radians)",
        )
        self.units.on_update(lambda _e: self._set_unit(ANGLE_UNITS[self.units.value]))
        self.mode = gui.add_dropdown(
            "Mode",
            ("live", "apply"),
            initial_value="apply",
            hint="live: send while dragging (rate-limited); apply: send on Apply",
        )
        self.sliders = []
        for i, name in enumerate(JOINT_NAMES):
            slider = gui.add_slider(name, min=-1.0, max=1.0, step=1.0, initial_value=0.0)
            slider.on_update(lambda event, i=i: self._on_slider(i, event))
            self.sliders.append(slider)
        self._lower_rad = self.scene_model.joint_lower_rad.copy()
        self._upper_rad = self.scene_model.joint_upper_rad.copy()
        self._show_sliders(self._ghost_q)
        self.limit_warning = gui.add_markdown("")
        self.apply_button = gui.add_button("Apply joint targets", icon=viser.Icon.SEND)
        self.apply_button.on_click(lambda _e: self._send_joint_targets())
        self.ghost_to_arm = gui.add_button(
            "Ghost to telemetry",
            icon=viser.Icon.ARROW_BACK_UP,
            hint="put the sliders and the ghost back on the telemetered arm",
        )
        self.ghost_to_arm.on_click(lambda _e: self._reset_ghost())
        self.joint_readout = gui.add_markdown(self._joint_readout(None))
        self.show_ghost = gui.add_checkbox(
            "Show ghost arm", True, hint="the commanded pose, in amber: drawn where it differs from the telemetered arm"
        )
        self.show_ghost.on_update(lambda _e: self._show_ghost_if_apart())
        self.show_frames = gui.add_checkbox("Show D-H frames", False)
        self.show_frames.on_update(lambda _e: self.scene.set_dh_frames_visible(self.show_frames.value))
        self.show_frustums = gui.add_checkbox(
            "Show camera frustums", False, hint="each camera's field of view at its telemetered pose, with a thumbnail"
        )
        self.show_frustums.on_update(lambda _e: self.frustums.set_visible(self.show_frustums.value))
        self.show_workspace = gui.add_checkbox(
            "Show workspace", False, hint="where the blade tip can reach within the joint limits (sampled once)"
        )
        self.show_workspace.on_update(lambda _e: self.workspace.set_visible(self.show_workspace.value))
        with gui.add_folder("Joint plots (last 60 s)", expand_by_default=False):
            self.joint_plots = JointPlots(gui, self.client, lambda: self._unit)

    def _build_cut_panel(self) -> None:
        gui = self.server.gui
        self.cut_status = gui.add_markdown("Drag the two handles on the blanket to set the cut line.")
        self.start_cut_button = gui.add_button(
            "Start autonomous cut", icon=viser.Icon.SCISSORS, disabled=True, color="green"
        )
        self.start_cut_button.on_click(lambda _e: self._start_cut())
        self.abort_button = gui.add_button(
            "Abort cut", icon=viser.Icon.PLAYER_STOP, color="orange", hint="retract the blade and end the cut"
        )
        self.abort_button.on_click(lambda _e: self.client.abort_cut())
        with gui.add_folder("Preview", expand_by_default=False):
            self.preview_speedup = gui.add_slider(
                "Speed-up",
                min=1.0,
                max=20.0,
                step=1.0,
                initial_value=PREVIEW_SPEEDUP,
                hint="how much faster than planned the preview plays",
            )
            self.preview_button = gui.add_button(
                "Preview cut",
                icon=viser.Icon.PLAYER_PLAY,
                disabled=True,
                hint="play the onboard plan (approach, plunge, cut, retract) on the ghost arm; sends nothing",
            )
            self.preview_button.on_click(lambda _e: self._toggle_preview())
            self.preview_status = gui.add_markdown("")
        with gui.add_folder("Cut plots", expand_by_default=False):
            self.cut_plots = CutPlots(gui, self.client, self.scene_model.blanket)
        with gui.add_folder("Cut line"):
            self.cut_start_uv = gui.add_vector2("Start (u, v) m", (-0.2, 0.0), step=0.01)
            self.cut_end_uv = gui.add_vector2("End (u, v) m", (0.2, 0.0), step=0.01)
            self.cut_start_uv.on_update(lambda e: self._on_cut_uv("start", e))
            self.cut_end_uv.on_update(lambda e: self._on_cut_uv("end", e))
            self.cut_speed = gui.add_slider("Speed (m/s)", min=0.01, max=0.1, step=0.01, initial_value=0.1)
            self.cut_speed.on_update(self._on_cut_speed)

    def _build_task_panel(self) -> None:
        gui = self.server.gui
        self.task_status = gui.add_markdown(self._task_markdown(None))
        self.task_progress = gui.add_progress_bar(0.0, color="yellow")

    def _build_link_panel(self) -> None:
        """The editable delays: labels, defaults and ranges from ``LinkSettings``."""
        gui = self.server.gui
        self.up_delay = _link_number(gui, "up_delay_s")
        self.down_delay = _link_number(gui, "down_delay_s")
        self.link_apply = gui.add_button("Apply link delays", icon=viser.Icon.CLOCK)
        self.link_apply.on_click(lambda _e: self._apply_link())
        self.link_status = gui.add_markdown("")
        self.age_plot = AgePlot(gui, self.client)
        # Telemetry the client dropped as malformed: one line per key, hidden while there is none.
        self.rejected_log = gui.add_html("", visible=False)

    def _build_events_panel(self) -> None:
        self.event_log = self.server.gui.add_html("")
        self._link_loaded = False

    # -- operator actions --------------------------------------------------------------------
    def _telemetered_q(self) -> np.ndarray | None:
        state = self.client.state()
        if state is None:
            return None
        # Within the joint limits, as the arm is: odd telemetry must not send the planner astray.
        return np.clip(np.array(state["position"]), self.scene_model.joint_lower_rad, self.scene_model.joint_upper_rad)

    @property
    def slider_targets_rad(self) -> np.ndarray:
        """The joint sliders' angles in radians (the wire's unit), whatever unit they show."""
        return self._slider_q()

    def _slider_q(self) -> np.ndarray:
        """The sliders' angles in radians (the wire's unit), whatever unit they show."""
        return np.array([s.value for s in self.sliders], dtype=float) / self._unit.per_rad

    def _show_sliders(self, q_rad) -> None:
        """Put the sliders on ``q_rad`` (clipped to the joint limits), in the unit they show now.

        Range and value are set in an order that never leaves the old value outside the new range
        (the page would clamp it).
        """
        u = self._unit
        for i, slider in enumerate(self.sliders):
            lower, upper = round(self._lower_rad[i] * u.per_rad, 6), round(self._upper_rad[i] * u.per_rad, 6)
            value = float(np.clip(round(float(q_rad[i]) * u.per_rad, 6), lower, upper))
            slider.min, slider.max = min(slider.min, lower), max(slider.max, upper)
            slider.step = u.step
            slider.precision = u.precision  # viser derives it only at creation; Mantine rounds to it
            slider.value = value
            slider.min, slider.max = lower, upper
            slider.label = f"{JOINT_NAMES[i]} ({u.symbol.strip()})"
            slider.hint = (
                f"{JOINT_NAMES[i]} target, {u.show(self._lower_rad[i])} .. {u.show(self._upper_rad[i])} "
                "(limits from P/sim/info)"
            )

    def _warn_limits(self) -> None:
        """Name the ghost's joints at or near a limit (a target there leaves no room to move)."""
        if getattr(self, "limit_warning", None) is None:
            return  # the sliders being built (their callbacks run as they are set)
        warnings = limit_warnings(self._ghost_q, self._lower_rad, self._upper_rad, LIMIT_WARNING_RAD, unit=self._unit)
        _set_content(self.limit_warning, "".join(f"⚠ {w}  \n" for w in warnings))

    def _set_unit(self, unit: AngleUnit) -> None:
        if unit == self._unit:
            return
        q = self._slider_q()
        self._unit = unit
        self._show_sliders(q)
        with self._lock:
            self._ghost_q = q
        state = self.client.state()
        _set_content(self.joint_readout, self._joint_readout(state))

    def _on_slider(self, i: int, event: viser.GuiEvent) -> None:
        with self._lock:
            self._ghost_q = self._slider_q()
        self._warn_limits()
        with self._lock:
            if event.client is not None:
                self._last_edit_s = time.monotonic()
            if event.client is not None and self.mode.value == "live":
                self._live_pending = True
        self.scene.set_ghost(self._ghost_q)

    def _set_sliders(self, q_rad) -> None:
        self._show_sliders(q_rad)  # not under the lock: viser runs the sliders' callbacks as it sets them
        with self._lock:
            self._ghost_q = self._slider_q()
        self.scene.set_ghost(self._ghost_q)

    def _follow_target(self, target: np.ndarray) -> None:
        """Keep the ghost on the commanded target when the operator is not editing it.

        The target changes from outside during a cut, after a stop, or by another operator. The
        sliders follow it unless they hold unsent edits, or were touched within one round trip
        (+1 s): older targets still in flight must not pull a live drag back.
        """
        if self._seen_target is not None and np.abs(target - self._seen_target).max() < 1e-6:
            return
        self._seen_target = target
        unsent = self._synced_q is not None and np.abs(self._slider_q() - self._synced_q).max() > UNSENT_RAD
        round_trip_s = float(self.up_delay.value) + float(self.down_delay.value)
        if unsent or time.monotonic() - self._last_edit_s < round_trip_s + 1.0:
            return
        self._set_sliders(target)
        self._synced_q = self._slider_q()

    def _send_joint_targets(self) -> None:
        q = self._slider_q()
        self._synced_q = q
        seq = self.client.move_joints(q)
        log.info("sent tc/joints seq %d: %s", seq, np.round(q, 4).tolist())

    def _predict(self) -> None:
        """Ask for the predicted tool view at the ghost as drawn (the preview's pose while it plays),
        with the cuts so far and the planned line in its feasibility colour; renders only on change."""
        gizmo = self.gizmo
        feasible = gizmo.result.feasible
        rgb = FEASIBLE_RGB if feasible else PENDING_RGB if feasible is None else INFEASIBLE_RGB
        line = [gizmo.point("start"), gizmo.point("end")]
        self.prediction.update(self.scene.ghost_q, self._cuts_m, line, rgb)

    def _show_ghost_if_apart(self) -> None:
        """The ghost is drawn (when asked for) only where it differs from the telemetered arm: on
        top of it, it would only tint it."""
        arm = self._drawn_q
        apart = arm is None or np.abs(self._ghost_q - arm).max() > GHOST_APART_RAD
        visible = bool(self.show_ghost.value) and apart
        if not self.previewing and visible != self.scene.ghost_visible:
            self.scene.set_ghost_visible(visible)

    def _reset_ghost(self) -> None:
        q = self._telemetered_q()
        if q is not None:
            self._set_sliders(q)
            self._synced_q = self._slider_q()

    def _stop_arm(self, event=None) -> None:
        """Stop (button or Esc): accepted from any operator; the event names who sent it."""
        seq = self.client.stop()
        who = getattr(getattr(event, "client", None), "client_id", None)
        log.info("sent tc/stop seq %d (browser client %s)", seq, who)
        # The ghost shows what was commanded: after a stop that is "hold here".
        self._reset_ghost()

    def _on_cut_uv(self, name: str, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # our own echo of a handle drag
        handle = self.cut_start_uv if name == "start" else self.cut_end_uv
        self.gizmo.set_uv(name, handle.value)

    def _on_cut_speed(self, _event) -> None:
        self.gizmo.speed_mps = float(self.cut_speed.value)
        self.gizmo.request_check()

    def _on_feasibility(self, result: Feasibility) -> None:
        self.start_cut_button.disabled = not result.feasible
        self.preview_button.disabled = not result.feasible
        self._send_overlay()
        length = float(np.linalg.norm(np.subtract(result.end_m, result.start_m)))
        if result.feasible:
            self.cut_status.content = (
                f"<span style='color:#28c850'>**Feasible**</span>: {length:.3f} m line, "
                f"planned {result.duration_s:.1f} s onboard."
            )
        else:
            self.cut_status.content = f"<span style='color:#e63228'>**Infeasible**</span>: {result.reason}"

    def _send_overlay(self) -> None:
        """The page's overlay on the camera frames: the planned line (in its feasibility colour), the
        blanket's outline and the cuts so far, on the blanket's outer face (world frame, m)."""
        if getattr(self, "gizmo", None) is None:
            return  # a first check that finished while the gizmo was being made: sent right after
        blanket = self.scene_model.blanket
        face = blanket.thickness / 2
        half_u, half_v = blanket.size[0] / 2, blanket.size[1] / 2
        corners = [(-half_u, -half_v), (half_u, -half_v), (half_u, half_v), (-half_u, half_v)]
        outline = [blanket.from_plane(np.array([u, v, face])) for u, v in corners]
        lift = blanket.normal * face
        feasible = self.gizmo.result.feasible
        rgb = FEASIBLE_RGB if feasible else PENDING_RGB if feasible is None else INFEASIBLE_RGB
        self.frames.set_overlay(
            {
                "line": [_rounded(self.gizmo.point(name) + lift) for name in ("start", "end")],
                "line_rgb": list(rgb),
                "outline": [_rounded(p) for p in outline],
                "cuts": [[_rounded(p) for p in line] for line in self._cuts_m],
            }
        )

    # -- preview of the onboard plan on the ghost ----------------------------------------------
    def _toggle_preview(self) -> None:
        if self._preview is not None and self._preview.is_alive():
            self._preview_stop.set()
            return
        plan = self.gizmo.result.plan
        if plan is None:
            return
        self._preview_stop.clear()
        speedup = float(self.preview_speedup.value)
        self._preview = threading.Thread(target=self._play_preview, args=(plan, speedup), daemon=True)
        self._preview.start()

    def _play_preview(self, plan, speedup: float) -> None:
        """Step the ghost along the plan's keyframes (joint interpolation) at ``speedup``; then put
        it back on the sliders. Nothing is sent: Start sends this plan's line."""
        frames = plan.keyframes()
        times = np.array([t for t, _phase, _q in frames])
        qs = np.array([q for _t, _phase, q in frames])
        self.preview_button.label = "Stop preview"
        was_visible = self.show_ghost.value
        self.previewing = True
        t0 = time.monotonic()
        try:
            while not self._preview_stop.wait(1.0 / REFRESH_HZ) and not self._stop.is_set():
                t = (time.monotonic() - t0) * speedup
                if t > times[-1]:
                    break
                k = int(np.clip(np.searchsorted(times, t, side="right"), 1, len(times) - 1))
                span = max(times[k] - times[k - 1], 1e-9)
                q = qs[k - 1] + (qs[k] - qs[k - 1]) * float(np.clip((t - times[k - 1]) / span, 0.0, 1.0))
                self.scene.set_ghost(q)
                self.scene.set_ghost_visible(True)
                _set_content(
                    self.preview_status,
                    f"Preview: **{frames[k][1]}** · {t:.1f} of {times[-1]:.1f} s planned ({speedup:g}×)",
                )
        finally:
            self.preview_button.label = "Preview cut"
            _set_content(self.preview_status, "")
            self.scene.set_ghost(self._ghost_q)
            self.scene.set_ghost_visible(was_visible)
            self.previewing = False  # last: whoever reads it false sees the ghost back on the sliders

    def _start_cut(self) -> None:
        result = self.gizmo.result
        if not result.feasible:
            return
        seq = self.client.start_cut(result.start_m, result.end_m, self.gizmo.speed_mps)
        log.info("sent tc/cut start seq %d", seq)

    def _request_authority(self, request) -> None:
        try:
            self._set_authority(request())
        except TimeoutError as exc:  # sim down: say so, change nothing
            _set_content(self.authority_status, self._authority_markdown(str(exc)))

    def _set_authority(self, reply: dict) -> None:
        self._authority = {"holder": reply.get("holder"), "since": reply.get("since")}
        if reply.get("granted") is False:
            log.warning("authority request refused: %s", reply.get("message"))
        _set_content(self.authority_status, self._authority_markdown(reply.get("message")))

    def _authority_markdown(self, note: str | None = None) -> str:
        holder = self._authority["holder"]
        me = self.client.operator
        if holder is None:
            text = f"Nobody holds command authority: anyone may command. You are `{me}`."
        elif holder == me:
            text = f"**You hold command authority** (`{me}`)."
        else:
            text = f"Command authority: **`{html.escape(holder)}`**. Your commands will be rejected until you take it."
        return text + (f"  \n{html.escape(note)}" if note else "")

    def _apply_link(self) -> None:
        self.client.set_link(up_delay_s=float(self.up_delay.value), down_delay_s=float(self.down_delay.value))

    # -- refresh -----------------------------------------------------------------------------
    def _refresh_loop(self) -> None:
        period = 1.0 / REFRESH_HZ
        next_info = 0.0
        while not self._stop.wait(period):
            try:
                now = time.monotonic()
                if now >= next_info:
                    next_info = now + (5.0 if self._link_loaded else 1.0)
                    self._refresh_info()
                self._refresh()
            except Exception:  # the refresh thread must survive anything a sample holds
                log.exception("console refresh failed")

    def _refresh_info(self) -> None:
        try:
            info = self.client.info(timeout=0.5)
        except TimeoutError:
            return
        if info.get("authority") is not None and info["authority"] != self._authority:
            self._set_authority(info["authority"])
        lower = np.array([float(j["lower"]) for j in info["joints"]])
        upper = np.array([float(j["upper"]) for j in info["joints"]])
        if not (np.array_equal(lower, self._lower_rad) and np.array_equal(upper, self._upper_rad)):
            q = self._slider_q()
            self._lower_rad, self._upper_rad = lower, upper
            self._show_sliders(q)
        panes = {c.name for c in self.scene_model.cameras}
        unshown = {c.get("name") for c in info.get("cameras", [])} - panes - self._unshown_cameras
        if unshown:  # a sim with cameras this console's model lacks: say so once, not drop them silently
            self._unshown_cameras |= unshown
            log.warning("the sim has cameras %s that this console has no pane for", sorted(unshown, key=str))
        settings = camera_settings(info, self.prediction.camera)
        if settings:
            self.prediction.configure(**settings)  # the sim's camera size and field of view
        if not self._link_loaded:
            self.up_delay.value = info["link"]["up_delay_s"]
            self.down_delay.value = info["link"]["down_delay_s"]
            self._link_loaded = True

    def _refresh(self) -> None:
        self._tick += 1
        text = self._tick % TEXT_EVERY == 0
        state = self.client.state()
        since = self.client.since_last("joint_states")
        lost = state is None or since is None or since > TELEMETRY_LOST_S
        if text or lost != self._lost:
            self._lost = lost
            _set_content(self.banner, self._banner_html(None if lost else self.client.telemetry_age(), since))
        if state is not None:
            q = np.array(state["position"])
            if self._drawn_q is None or np.abs(q - self._drawn_q).max() > POSE_RESOLUTION_RAD:
                # Only a visible change costs a scene update (a still arm sends none).
                self._drawn_q = q
                self.scene.set_arm(q)
            self._show_ghost_if_apart()
            self._follow_target(np.array(state["target"]))
            if text:
                _set_content(self.joint_readout, self._joint_readout(state))
        self._predict()
        now = time.time()
        for view in (self.joint_plots, self.age_plot, self.cut_plots, self.frustums):
            view.update(now)  # each sends at most 2 updates a second, and only what changed
        with self._lock:
            send = self._live_pending and time.monotonic() - self._last_live_send >= LIVE_SEND_PERIOD_S
            if send:
                self._live_pending = False
                self._last_live_send = time.monotonic()
        if send:
            self._send_joint_targets()
        for name, handle in (("start", self.cut_start_uv), ("end", self.cut_end_uv)):
            uv = tuple(round(float(x), 3) for x in self.gizmo.uv(name))
            if tuple(handle.value) != uv:
                handle.value = uv
        blanket = self.client.blanket()
        if blanket is not None and blanket["seq"] != self._cuts_seq:
            self._cuts_seq = blanket["seq"]
            self.scene.set_cuts([np.array(line) for line in blanket["cuts"] if len(line) >= 2])
            self._cuts_m = [line for line in drawable_polylines(blanket["cuts"]) if len(line) >= 2]
            self._send_overlay()
        if text:
            task = self.client.task()
            _set_content(self.task_status, self._task_markdown(task))
            if task is not None:
                progress = float(np.clip(100.0 * float(task.get("progress", 0.0)), 0.0, 100.0))
                self.task_progress.value = round(progress, 1)
            _set_content(self.link_status, self._link_markdown())
            rejected = self._rejected_html()
            _set_content(self.rejected_log, rejected)
            if self.rejected_log.visible != bool(rejected):
                self.rejected_log.visible = bool(rejected)
            _set_content(self.event_log, self._events_html())
            for event in self.client.events(EVENT_ROWS):
                if event.get("code") == "authority" and event["seq"] > self._authority_event_seq:
                    self._authority_event_seq = event["seq"]
                    self._set_authority(event["authority"])

    # -- text --------------------------------------------------------------------------------
    def _banner_html(self, age_s: float | None, since_s: float | None = None) -> str:
        """The banner: telemetry live (age) or lost, and who holds command."""
        command = html.escape(self._command_words())
        if age_s is None:
            detail = "no telemetry yet" if since_s is None else f"no telemetry for {since_s:.1f} s"
            return (
                "<div id='era-banner' data-state='lost' style='background:#b3261e;color:white;padding:8px;"
                f"border-radius:6px;font-weight:600'>NO TELEMETRY — {detail}: sim server down or unreachable."
                f"<div style='font-weight:400;font-size:12px'>{command}</div></div>"
            )
        return (
            "<div id='era-banner' data-state='live' style='background:#1e6b34;color:white;padding:8px;"
            f"border-radius:6px'>Telemetry live · age {age_s:.2f} s"
            f"<div style='font-size:12px'>{command}</div></div>"
        )

    def _command_words(self) -> str:
        holder = self._authority.get("holder")
        if holder is None:
            return "Command: open to anyone"
        return "Command: you" if holder == self.client.operator else f"Command: {holder} (yours are rejected)"

    def _joint_readout(self, state: dict | None) -> str:
        return joint_table(state, self._unit)

    @staticmethod
    def _task_markdown(task: dict | None) -> str:
        """State and phase as one ("approach · plunge"), then the two fractions, named apart."""
        if task is None:
            return "**Task:** no task telemetry yet"
        state, phase = str(task["state"]), task.get("phase")
        words = state if phase in (None, state) else f"{state} · {phase}"
        lines = [f"**Task:** `{html.escape(words)}`"]
        if task.get("message"):
            lines[0] += f" — {html.escape(task['message'])}"
        if state != "idle":
            timing = f"time through plan {100 * task.get('progress', 0):.0f} %"
            if task.get("completion") is not None:
                length = task.get("line_length_m")
                of = f" of {1000 * length:.0f} mm" if length else ""
                timing += f" · line cut {100 * task['completion']:.1f} %{of}"
            lines.append(timing)
        if task.get("cut_length_m"):
            lines.append(
                f"blade path {1000 * task['cut_length_m']:.0f} mm · deviation RMS "
                f"{1000 * task['deviation_rms_m']:.2f} mm, max {1000 * task['deviation_max_m']:.2f} mm"
            )
        return "  \n".join(lines)

    def _link_markdown(self) -> str:
        now = time.time()
        age = self.client.telemetry_age()
        lines = [f"Measured telemetry age: **{age:.2f} s**" if age is not None else "Measured telemetry age: —", ""]
        in_flight = self.client.sent_commands(in_flight_only=True)[-6:]
        if in_flight:
            lines.append("| command | seq | reaches arm | confirmation |")
            lines.append("|---|---|---|---|")
            for cmd in in_flight:
                reach = "?" if cmd.reaches_arm_s is None else _eta(cmd.reaches_arm_s - now)
                confirm = "?" if cmd.confirmable_s is None else _eta(cmd.confirmable_s - now)
                lines.append(f"| {cmd.key.rsplit('/', 1)[-1]} | {cmd.seq} | {reach} | {confirm} |")
        else:
            lines.append("No command in flight.")
        return "\n".join(lines)

    def _events_html(self) -> str:
        colours = {"info": "#9bd39b", "warning": "#f0c060", "error": "#ff7b72"}
        rows = []
        for event in reversed(self.client.events(EVENT_ROWS)):
            stamp = _clock(event.get("stamp", 0))
            colour = colours.get(event.get("level"), "#ccc")
            rows.append(
                f"<div style='font-family:monospace;font-size:11px;color:{colour}'>{stamp} "
                f"<b>{html.escape(str(event.get('code')))}</b> {html.escape(str(event.get('message')))}</div>"
            )
        return "".join(rows) or "<div style='font-size:11px'>No events yet.</div>"

    def _rejected_html(self) -> str:
        """'Telemetry rejected': one line per key whose samples the client dropped; empty when none."""
        bad = self.client.bad_samples()
        if not bad:
            return ""
        rows = ["<div id='era-rejected' style='font-size:12px;color:#f0c060'><b>Telemetry rejected</b></div>"]
        for key, entry in sorted(bad.items()):
            rows.append(
                "<div class='era-rejected-key' style='font-family:monospace;font-size:11px;color:#f0c060'>"
                f"{html.escape(shown_key(key))}: {entry.count} dropped, last at {_clock(entry.last_s)}: "
                f"{html.escape(entry.last_reason)}</div>"
            )
        return "".join(rows)


def _link_number(gui: viser.GuiApi, name: str) -> viser.GuiNumberHandle:
    """A number field for the ``LinkSettings`` field ``name``: its label, unit, default and range."""
    f = link_field(name)
    return gui.add_number(f.label_with_unit, f.default, min=0.0, max=f.maximum, step=0.1)


def _set_content(handle, content: str) -> None:
    """Send a markdown/HTML element only when its text changed."""
    if handle.content != content:
        handle.content = content


def _eta(seconds: float) -> str:
    return f"in {seconds:.1f} s" if seconds > 0 else f"{-seconds:.1f} s ago"


def joint_table(state: dict | None, unit: AngleUnit) -> str:
    """The telemetered and target angles of a ``P/tm/joint_states`` body, as a markdown table in ``unit``."""
    if state is None:
        return "Telemetered joints: —"
    head = unit.symbol.strip()
    rows = [f"| joint | telemetry ({head}) | target ({head}) |", "|---|---|---|"]
    for name, q, t in zip(state["name"], state["position"], state["target"], strict=True):
        shown = (_number(angle * unit.per_rad, unit.digits) for angle in (q, t))
        rows.append(f"| {html.escape(name)} | {' | '.join(shown)} |")
    return "\n".join(rows)


def _rounded(point) -> list[float]:
    """A world point (m) for the page, to 0.1 mm."""
    return [round(float(x), 4) for x in point]


def drawable_polylines(polylines, max_distance_m: float = MAX_DRAWN_DISTANCE_M) -> list[list]:
    """The points of each polyline that are finite and within ``max_distance_m`` of the origin."""
    out = []
    for line in polylines:
        points = np.asarray(line, dtype=float).reshape(-1, 3)
        keep = np.all(np.isfinite(points), axis=1) & (np.linalg.norm(points, axis=1) < max_distance_m)
        out.append(points[keep].tolist())
    return out


def _number(value: float, digits: int = 2) -> str:
    """A telemetered value for a table: fixed point, or exponent form when absurdly large."""
    return f"{value:+.{digits}f}" if abs(value) < 1e6 else f"{value:+.3e}"


def _clock(stamp) -> str:
    """``HH:MM:SS`` local time of a Unix stamp, ``--:--:--`` when no clock can show it."""
    try:
        return time.strftime("%H:%M:%S", time.localtime(float(stamp)))
    except (OverflowError, OSError, ValueError, TypeError):
        return "--:--:--"


def _cut_off_browsers(server: viser.ViserServer) -> None:
    """Drop every browser connection of ``server`` at once, so that its ``stop()`` does not wait.

    viser's own stop waits for every browser connection to end: a closing handshake with a busy
    browser (software WebGL), and a socket Chromium opened ahead of use, whose handshake waits up
    to websockets' 10 s ``open_timeout``. So browsers are cut off first, on viser's event loop:
    stop accepting, abort open connections (a browser sees what it sees when a console dies, and
    reconnects by itself), cancel handshakes not begun. This uses viser 1.1 and websockets
    internals (as ``console/image_passthrough.py`` does); should they change, the stop is only
    slower (up to about 6 s), never broken: tests/test_faults.py measures it.
    """
    from websockets.protocol import State

    try:
        websock = server._websock_server
        loop = websock._background_event_loop
    except AttributeError:
        log.warning("this viser keeps its websocket server elsewhere: stopping may take seconds")
        return

    def cut_off() -> None:
        try:
            for ws_server in {connection.server for connection in websock._live_connections.values()}:
                ws_server.server.close()
                for connection, handler in tuple(ws_server.handlers.items()):
                    if connection.protocol.state is State.CONNECTING:
                        handler.cancel()  # aborts the socket, logs nothing
                    else:
                        connection.transport.abort()
        except AttributeError:
            log.warning("this viser/websockets keeps its connections elsewhere: stopping may take seconds")

    if loop is not None and not loop.is_closed():
        loop.call_soon_threadsafe(cut_off)
