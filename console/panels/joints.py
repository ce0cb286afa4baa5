"""The Joints tab: six sliders (degrees or radians) that move the ghost arm at once, Apply or live.

The translucent ghost follows the sliders (the predictive display); the sliders follow the
commanded target when the operator is not editing them. Also here: the telemetered and target
angles, the toggles of the 3D view (ghost, D-H frames, camera frustums, workspace) and the joint
plots. The one writer of ``ConsoleContext.unit`` and ``ConsoleContext.ghost_q``.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import viser

from console import text
from console.panels.base import ConsoleContext, Panel, Snapshot, gate, set_content
from console.plots import JointPlots
from console.units import ANGLE_UNITS, AngleUnit
from console.workspace import limit_warnings
from era_common.kinematics import JOINT_NAMES
from era_common.wire import SimInfo

log = logging.getLogger("era.console")

LIVE_SEND_PERIOD_S = 0.2  # live mode sends at most 5 targets per second
GHOST_APART_RAD = np.radians(0.2)  # the ghost is hidden while within this of the telemetered arm
LIMIT_WARNING_RAD = np.radians(2.0)  # a ghost joint this close to a limit is named in the Joints tab
UNSENT_RAD = 1.5e-3  # sliders this far from what was last sent hold an edit not sent yet


class JointsPanel(Panel):
    TAB = "Joints"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self._live_lock = threading.Lock()  # around the live-send state, set from viser's callbacks
        self._synced_q: np.ndarray | None = None  # slider values last sent or taken from telemetry
        self._seen_target: np.ndarray | None = None
        self._last_edit_s = -np.inf
        self._live_pending = False
        self._last_live_send = 0.0
        self.limit_warning = None  # made after the sliders, whose callbacks run as they are set
        self.units = gui.add_dropdown(
            "Angles",
            tuple(ANGLE_UNITS),
            initial_value=ctx.unit.name,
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
        self._lower_rad = ctx.scene_model.joint_lower_rad.copy()
        self._upper_rad = ctx.scene_model.joint_upper_rad.copy()
        self._show_sliders(ctx.ghost_q)
        self.limit_warning = gui.add_markdown("")
        self.apply_button = gui.add_button("Apply joint targets", icon=viser.Icon.SEND)
        self.apply_button.on_click(lambda _e: self.send_joint_targets())
        self.command_note = gui.add_html("", visible=False)  # why Apply and live mode are disabled
        self.ghost_to_arm = gui.add_button(
            "Ghost to telemetry",
            icon=viser.Icon.ARROW_BACK_UP,
            hint="put the sliders and the ghost back on the telemetered arm",
        )
        self.ghost_to_arm.on_click(lambda _e: self.reset_ghost())
        self.joint_readout = gui.add_markdown(text.joint_table(None, ctx.unit))
        self.show_ghost = gui.add_checkbox(
            "Show ghost arm", True, hint="the commanded pose, in amber: drawn where it differs from the telemetered arm"
        )
        self.show_ghost.on_update(lambda _e: self._on_show_ghost())
        self.show_frames = gui.add_checkbox("Show D-H frames", False)
        self.show_frames.on_update(lambda _e: ctx.scene.set_dh_frames_visible(self.show_frames.value))
        self.show_frustums = gui.add_checkbox(
            "Show camera frustums", False, hint="each camera's field of view at its telemetered pose, with a thumbnail"
        )
        self.show_frustums.on_update(lambda _e: ctx.frustums.set_visible(self.show_frustums.value))
        self.show_workspace = gui.add_checkbox(
            "Show workspace", False, hint="where the blade tip can reach within the joint limits (sampled once)"
        )
        self.show_workspace.on_update(lambda _e: ctx.workspace.set_visible(self.show_workspace.value))
        with gui.add_folder("Joint plots (last 60 s)", expand_by_default=False):
            self.joint_plots = JointPlots(gui, ctx.client, lambda: ctx.unit)
        ctx.on_stop.append(self.reset_ghost)  # the ghost shows what was commanded: after a stop, "hold here"
        ctx.pose_ghost = self.pose_ghost
        ctx.send_ghost = self.send_joint_targets

    @property
    def slider_targets_rad(self) -> np.ndarray:
        """The joint sliders' angles in radians (the wire's unit), whatever unit they show."""
        return np.array([s.value for s in self.sliders], dtype=float) / self.ctx.unit.per_rad

    def _show_sliders(self, q_rad) -> None:
        """Put the sliders on ``q_rad`` (clipped to the joint limits), in the unit they show now.

        Range and value are set in an order that never leaves the old value outside the new range
        (the page would clamp it).
        """
        u = self.ctx.unit
        for i, slider in enumerate(self.sliders):
            lower, upper = round(self._lower_rad[i] * u.per_rad, 6), round(self._upper_rad[i] * u.per_rad, 6)
            value = float(np.clip(round(float(q_rad[i]) * u.per_rad, 6), lower, upper))
            slider.min, slider.max = min(slider.min, lower), max(slider.max, upper)
            slider.step = u.step
            slider.precision = u.precision  # viser derives it only at creation; Mantine rounds to it
            slider.value = value
            slider.min, slider.max = lower, upper
            slider.label = text.slider_label(JOINT_NAMES[i], u)
            slider.hint = text.slider_hint(JOINT_NAMES[i], self._lower_rad[i], self._upper_rad[i], u)

    def _warn_limits(self) -> None:
        """Name the ghost's joints at or near a limit (a target there leaves no room to move)."""
        if self.limit_warning is None:
            return  # the sliders being built (their callbacks run as they are set)
        ctx = self.ctx
        warnings = limit_warnings(ctx.ghost_q, self._lower_rad, self._upper_rad, LIMIT_WARNING_RAD, unit=ctx.unit)
        set_content(self.limit_warning, text.limit_markdown(warnings))

    def _set_unit(self, unit: AngleUnit) -> None:
        ctx = self.ctx
        if unit == ctx.unit:
            return
        q = self.slider_targets_rad
        ctx.unit = unit
        self._show_sliders(q)
        with ctx.lock:
            ctx.ghost_q = q
        set_content(self.joint_readout, text.joint_table(ctx.client.state(), unit))

    def _on_slider(self, i: int, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # set here (``_set_sliders``, a unit's or a limit's change): the setter poses the ghost once
        ctx = self.ctx
        with ctx.lock:
            ctx.ghost_q = self.slider_targets_rad
        self._warn_limits()
        with self._live_lock:
            self._last_edit_s = time.monotonic()
            if self.mode.value == "live":
                self._live_pending = True
        ctx.scene.set_ghost(ctx.ghost_q)

    def _set_sliders(self, q_rad) -> None:
        ctx = self.ctx
        self._show_sliders(q_rad)  # not under the lock: viser runs the sliders' callbacks as it sets them
        with ctx.lock:
            ctx.ghost_q = self.slider_targets_rad
        ctx.scene.set_ghost(ctx.ghost_q)
        self._warn_limits()

    def _follow_target(self, target: np.ndarray) -> None:
        """Keep the ghost on the commanded target when the operator is not editing it.

        The target changes from outside during a cut, after a stop, or by another operator. The
        sliders follow it unless they hold unsent edits, or were touched within one round trip
        (+1 s): older targets still in flight must not pull a live drag back.
        """
        if self._seen_target is not None and np.abs(target - self._seen_target).max() < 1e-6:
            return
        self._seen_target = target
        unsent = self._synced_q is not None and np.abs(self.slider_targets_rad - self._synced_q).max() > UNSENT_RAD
        if unsent or time.monotonic() - self._last_edit_s < self.ctx.round_trip_s + 1.0:
            return
        self._set_sliders(target)
        self._synced_q = self.slider_targets_rad

    def pose_ghost(self, q_rad) -> None:
        """Put the sliders and the ghost on ``q_rad`` (another tab's edit: the Tool tab's jogs and
        handle), held as an edit not sent yet: the commanded target no longer pulls them back."""
        with self._live_lock:
            self._last_edit_s = time.monotonic()
        self._set_sliders(q_rad)

    def send_joint_targets(self) -> int | None:
        """Send the sliders' angles as ``tc/joints`` (Apply, or live mode's next send); nothing while
        ``ConsoleContext.command_block`` holds (the sliders still move the ghost: it sends nothing).
        Returns the command's ``seq``, None when nothing was sent."""
        reason = self.ctx.command_block()
        if reason is not None:
            log.info("tc/joints not sent: %s", reason)
            return None
        q = self.slider_targets_rad
        self._synced_q = q
        seq = self.ctx.client.move_joints(q)
        log.info("sent tc/joints seq %d: %s", seq, np.round(q, 4).tolist())
        return seq

    def _on_show_ghost(self) -> None:
        self.ctx.ghost_wanted = bool(self.show_ghost.value)
        self._show_ghost_if_apart()

    def _show_ghost_if_apart(self) -> None:
        """The ghost is drawn (when asked for) only where it differs from the telemetered arm: on
        top of it, it would only tint it."""
        ctx = self.ctx
        arm = ctx.drawn_q
        apart = arm is None or np.abs(ctx.ghost_q - arm).max() > GHOST_APART_RAD
        visible = ctx.ghost_wanted and apart
        if not ctx.previewing and visible != ctx.scene.ghost_visible:
            ctx.scene.set_ghost_visible(visible)

    def reset_ghost(self) -> None:
        """Put the sliders and the ghost on the telemetered arm (nothing is sent)."""
        q = self.ctx.telemetered_q()
        if q is not None:
            self._set_sliders(q)
            self._synced_q = self.slider_targets_rad

    def refresh_info(self, info: SimInfo) -> None:
        lower = np.array([float(j.lower_rad) for j in info.joints])
        upper = np.array([float(j.upper_rad) for j in info.joints])
        if not (np.array_equal(lower, self._lower_rad) and np.array_equal(upper, self._upper_rad)):
            q = self.slider_targets_rad
            self._lower_rad, self._upper_rad = lower, upper
            self._set_sliders(q)  # the ghost with them, should the new limits clip it

    def refresh(self, snapshot: Snapshot) -> None:
        reason = self.ctx.command_block()
        gate((self.apply_button, self.mode), self.command_note, reason)
        if reason is not None and self.mode.value == "live":
            self.mode.value = "apply"  # live mode would send on the next drag once the block lifts
        state = snapshot.state
        if state is not None:
            self._show_ghost_if_apart()
            self._follow_target(np.array(state["target"]))
            if snapshot.text:
                set_content(self.joint_readout, text.joint_table(state, self.ctx.unit))
        self.joint_plots.update(snapshot.wall_s)
        with self._live_lock:
            send = self._live_pending and time.monotonic() - self._last_live_send >= LIVE_SEND_PERIOD_S
            if send:
                self._live_pending = False
                self._last_live_send = time.monotonic()
        if send:
            self.send_joint_targets()

    def close(self) -> None:
        self.joint_plots.close()
