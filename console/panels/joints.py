"""The Joints tab: six sliders (degrees or radians) that move the ghost arm at once, Apply or live.

The translucent ghost follows the sliders (the predictive display); the sliders follow the
commanded target when the operator is not editing them. Also here: the telemetered and target
angles, the toggles of the 3D view (ghost, D-H frames, camera frustums, workspace) and the joint
plots. The one writer of ``ConsoleContext.unit``, ``ConsoleContext.ghost_q`` and ``other_ghost_q``.

The sliders act on the selected arm (``ConsoleContext.arm``, the always-in-view Arm selector): its limits,
its ghost, its commanded target, and Apply and live mode send its ``tc/joints`` (the holder's:
``P/arm/holder/tc/joints``, ``TeleopClient.move_joints(arm=)``), while its authority and telemetry allow
(``ConsoleContext.selected_block``). What the sliders held for an arm is kept while another is shown
(``ArmSliders``): its ghost stays where it was edited, or follows its commanded target when not edited.
With the first arm selected the tab is exactly as before there were two. The joint plots are the first
arm's.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np
import viser

from console import text
from console.panels.base import ConsoleContext, Panel, Snapshot, gate, set_content
from console.plots import JointPlots
from console.units import ANGLE_UNITS, AngleUnit
from console.workspace import limit_warnings
from era_common.arms import FIRST_ARM
from era_common.kinematics import JOINT_NAMES
from era_common.wire import SimInfo

log = logging.getLogger("era.console")

LIVE_SEND_PERIOD_S = 0.2  # live mode sends at most 5 targets per second
GHOST_APART_RAD = np.radians(0.2)  # the ghost is hidden while within this of the telemetered arm
LIMIT_WARNING_RAD = np.radians(2.0)  # a ghost joint this close to a limit is named in the Joints tab
UNSENT_RAD = 1.5e-3  # sliders this far from what was last sent hold an edit not sent yet


@dataclass
class ArmSliders:
    """What the sliders hold for one arm: its joint limits (rad), the angles last sent or taken from its
    telemetry (rad), the target last seen (rad) and when the operator last edited them (monotonic s)."""

    lower_rad: np.ndarray
    upper_rad: np.ndarray
    synced_q: np.ndarray | None = None
    seen_target: np.ndarray | None = None
    last_edit_s: float = -np.inf
    #: A pose put on the ghost exactly (``JointsPanel.pose_arm_ghost``, rad) that the sliders show rounded to
    #: their step: Apply sends it while they still show it (0.1° a joint is some millimetres at the tip).
    exact_q: np.ndarray | None = None

    def holds_edit(self, ghost_q: np.ndarray) -> bool:
        """The ghost ``ghost_q`` (rad) is an edit not sent yet."""
        return self.synced_q is not None and np.abs(ghost_q - self.synced_q).max() > UNSENT_RAD


class JointsPanel(Panel):
    TAB = "Joints"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self._live_lock = threading.Lock()  # around the live-send state, set from viser's callbacks
        self._arm = FIRST_ARM  # the arm the sliders show (ConsoleContext.arm, as last taken)
        # Held while the sliders switch arms and while a send reads them: never one arm's angles sent to another.
        self._arm_lock = threading.RLock()
        #: Each arm's slider state (ArmSliders), the shown one's too: ``_synced_q`` and the rest are its.
        self._arms: dict[str, ArmSliders] = {
            name: ArmSliders(ids.joint_lower_rad.copy(), ids.joint_upper_rad.copy())
            for name, ids in ctx.scene_model.arms.items()
        }
        self._arms[FIRST_ARM] = ArmSliders(
            ctx.scene_model.joint_lower_rad.copy(), ctx.scene_model.joint_upper_rad.copy()
        )
        for name, figure in ctx.scene.figures.items():
            ctx.other_ghost_q[name] = figure.home_rad.copy()
        self._live_pending = False
        self._last_live_send = 0.0
        self.limit_warning = None  # made after the sliders, whose callbacks run as they are set
        self.arm_note = gui.add_html("", visible=False)  # which arm the sliders command, while not the first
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
        ctx.on_stop.append(self._after_stop)  # the ghost shows what was commanded: after a stop, "hold here"
        ctx.pose_ghost = self.pose_ghost
        ctx.pose_arm_ghost = self.pose_arm_ghost
        ctx.send_ghost = self.send_joint_targets

    # -- the arm shown ---------------------------------------------------------------------------
    @property
    def arm(self) -> str:
        """The arm the sliders show and command."""
        return self._arm

    @property
    def _shown(self) -> ArmSliders:
        return self._arms[self._arm]

    _lower_rad = property(lambda self: self._shown.lower_rad)
    _upper_rad = property(lambda self: self._shown.upper_rad)
    _synced_q = property(lambda self: self._shown.synced_q, lambda self, q: setattr(self._shown, "synced_q", q))
    _seen_target = property(
        lambda self: self._shown.seen_target, lambda self, q: setattr(self._shown, "seen_target", q)
    )
    _last_edit_s = property(
        lambda self: self._shown.last_edit_s, lambda self, t: setattr(self._shown, "last_edit_s", t)
    )

    def ghost_of(self, arm: str) -> np.ndarray:
        """``arm``'s ghost (rad): the first arm's is ``ConsoleContext.ghost_q``."""
        return self.ctx.ghost_q if arm == FIRST_ARM else self.ctx.other_ghost_q[arm]

    def _put_ghost(self, arm: str, q_rad, draw: bool = True) -> None:
        """Make ``q_rad`` ``arm``'s ghost (and draw it, unless ``draw`` is False)."""
        ctx, q = self.ctx, np.asarray(q_rad, dtype=float).copy()
        with ctx.lock:
            if arm == FIRST_ARM:
                ctx.ghost_q = q
            else:
                ctx.other_ghost_q = ctx.other_ghost_q | {arm: q}
        if draw:
            if arm == FIRST_ARM:
                ctx.scene.set_ghost(q)
            else:
                ctx.scene.figures[arm].set_ghost(q)

    def _state_of(self, arm: str) -> dict | None:
        client = self.ctx.client
        return client.state() if arm == FIRST_ARM else client.state(arm=arm)

    def show_arm(self, arm: str) -> None:
        """Show and command ``arm`` (``ConsoleContext.arm`` changed): its limits and ghost on the sliders; live
        mode back to apply (a drag must not send to an arm the operator did not mean)."""
        if arm == self._arm or arm not in self._arms:
            return
        if self.mode.value == "live":
            self.mode.value = "apply"
        with self._arm_lock:
            with self._live_lock:
                self._live_pending = False
                self._arm = arm
            self._show_sliders(self.ghost_of(arm))
        self._warn_limits()
        first = arm == FIRST_ARM
        keys = self.ctx.scene_model.arms[arm].spec.keys(self.ctx.client.keys.prefix)
        set_content(self.arm_note, "" if first else text.arm_sliders_html(arm, keys.tc("joints")))
        if self.arm_note.visible == first:
            self.arm_note.visible = not first
        set_content(self.joint_readout, text.joint_table(self._state_of(arm), self.ctx.unit))
        self._show_ghost_if_apart()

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
        ghost = self.ghost_of(self._arm)
        warnings = limit_warnings(ghost, self._lower_rad, self._upper_rad, LIMIT_WARNING_RAD, unit=ctx.unit)
        set_content(self.limit_warning, text.limit_markdown(warnings))

    def _set_unit(self, unit: AngleUnit) -> None:
        ctx = self.ctx
        if unit == ctx.unit:
            return
        q = self.slider_targets_rad
        ctx.unit = unit
        self._show_sliders(q)
        self._put_ghost(self._arm, q, draw=False)
        set_content(self.joint_readout, text.joint_table(self._state_of(self._arm), unit))

    def _on_slider(self, i: int, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # set here (``_set_sliders``, a unit's or a limit's change): the setter poses the ghost once
        q = self.slider_targets_rad
        self._shown.exact_q = None  # the operator's own edit
        self._put_ghost(self._arm, q, draw=False)
        self._warn_limits()
        with self._live_lock:
            self._last_edit_s = time.monotonic()
            if self.mode.value == "live":
                self._live_pending = True
        self._put_ghost(self._arm, q)

    def _set_sliders(self, q_rad) -> None:
        self._shown.exact_q = None
        self._show_sliders(q_rad)  # not under the lock: viser runs the sliders' callbacks as it sets them
        self._put_ghost(self._arm, self.slider_targets_rad)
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
        handle), held as an edit not sent yet: the commanded target no longer pulls them back. Those
        edits are the first arm's: with another arm shown, its ghost moves and the sliders stay."""
        if self._arm != FIRST_ARM:
            self._arms[FIRST_ARM].last_edit_s = time.monotonic()
            self._put_ghost(FIRST_ARM, np.clip(q_rad, *self._limits(FIRST_ARM)))
            return
        with self._live_lock:
            self._last_edit_s = time.monotonic()
        self._set_sliders(q_rad)

    def pose_arm_ghost(self, arm: str, q_rad) -> None:
        """Put ``arm``'s ghost on ``q_rad`` (rad, within its limits) exactly, and the sliders when they show it,
        held as an edit not sent yet; Apply sends ``q_rad`` itself while the sliders still show it (``ArmSliders.
        exact_q``). The Grapple folder's *Ghost to the fixture*."""
        kept = self._arms[arm]
        q = np.clip(np.asarray(q_rad, dtype=float), kept.lower_rad, kept.upper_rad)
        with self._live_lock:
            kept.last_edit_s = time.monotonic()
        if arm == self._arm:
            self._set_sliders(q)
        self._put_ghost(arm, q)
        kept.exact_q = q
        self._warn_limits()

    def _exact_or(self, q_rad: np.ndarray) -> np.ndarray:
        """The shown arm's ``exact_q`` when the sliders ``q_rad`` (rad) still show it, else ``q_rad``."""
        exact = self._shown.exact_q
        half_step_rad = 0.5 * self.ctx.unit.step / self.ctx.unit.per_rad + 1e-9
        if exact is not None and np.abs(q_rad - exact).max() <= half_step_rad:
            return exact.copy()
        return q_rad

    def _limits(self, arm: str) -> tuple[np.ndarray, np.ndarray]:
        kept = self._arms[arm]
        return kept.lower_rad, kept.upper_rad

    def _follow_kept_target(self, arm: str) -> None:
        """An arm not shown: its ghost follows its commanded target unless it holds an edit not sent."""
        state, kept = self._state_of(arm), self._arms[arm]
        if state is None:
            return
        target = np.array(state["target"], dtype=float)
        if kept.seen_target is not None and np.abs(target - kept.seen_target).max() < 1e-6:
            return
        kept.seen_target = target
        ghost = self.ghost_of(arm)
        if kept.holds_edit(ghost) or time.monotonic() - kept.last_edit_s < self.ctx.round_trip_s + 1.0:
            return
        q = np.clip(target, kept.lower_rad, kept.upper_rad)
        self._put_ghost(arm, q)
        kept.synced_q = q

    def send_joint_targets(self) -> int | None:
        """Send the sliders' angles as ``tc/joints`` (Apply, or live mode's next send); nothing while
        ``ConsoleContext.command_block`` holds (the sliders still move the ghost: it sends nothing).
        Returns the command's ``seq``, None when nothing was sent."""
        reason = self.ctx.selected_block()
        if reason is not None:
            log.info("tc/joints not sent: %s", reason)
            return None
        with self._arm_lock:
            q, arm = self._exact_or(self.slider_targets_rad), self._arm
        if arm != self.ctx.arm:  # selected, the sliders not switched yet (the next refresh does)
            log.info("tc/joints not sent: the sliders still show the %s arm, %s is selected", arm, self.ctx.arm)
            return None
        self._synced_q = q
        seq = self.ctx.client.move_joints(q) if arm == FIRST_ARM else self.ctx.client.move_joints(q, arm=arm)
        log.info("sent %s tc/joints seq %d: %s", arm, seq, np.round(q, 4).tolist())
        return seq

    def _on_show_ghost(self) -> None:
        self.ctx.ghost_wanted = bool(self.show_ghost.value)
        self._show_ghost_if_apart()

    def _show_ghost_if_apart(self) -> None:
        """The ghost is drawn (when asked for) only where it differs from the telemetered arm: on
        top of it, it would only tint it. Each arm's (the other arms' drawn by ``console.arm_figure``)."""
        ctx = self.ctx
        arm = ctx.drawn_q
        apart = arm is None or np.abs(ctx.ghost_q - arm).max() > GHOST_APART_RAD
        visible = ctx.ghost_wanted and apart
        if not ctx.previewing and visible != ctx.scene.ghost_visible:
            ctx.scene.set_ghost_visible(visible)
        for name, figure in ctx.scene.figures.items():
            heard = self._state_of(name) is not None
            apart = heard and np.abs(ctx.other_ghost_q[name] - figure.arm_q).max() > GHOST_APART_RAD
            figure.set_ghost_visible(ctx.ghost_wanted and apart)

    def reset_ghost(self) -> None:
        """Put the sliders and the ghost on the telemetered arm shown (nothing is sent)."""
        q = self.ctx.telemetered_q(self._arm)
        if q is not None:
            self._set_sliders(q)
            self._synced_q = self.slider_targets_rad

    def _after_stop(self) -> None:
        """A Stop was sent (``P/tc/stop``: every arm): each arm's ghost back on its telemetered arm."""
        self.reset_ghost()
        for arm, kept in self._arms.items():
            q = self.ctx.telemetered_q(arm) if arm != self._arm else None
            if q is not None:
                self._put_ghost(arm, q)
                kept.synced_q = q

    def refresh_info(self, info: SimInfo) -> None:
        limits = {FIRST_ARM: info.joints}
        limits |= {a.name: a.joints for a in info.arms or () if a.name != FIRST_ARM and a.name in self._arms}
        for arm, joints in limits.items():
            lower = np.array([float(j.lower_rad) for j in joints])
            upper = np.array([float(j.upper_rad) for j in joints])
            kept = self._arms[arm]
            if np.array_equal(lower, kept.lower_rad) and np.array_equal(upper, kept.upper_rad):
                continue
            kept.lower_rad, kept.upper_rad = lower, upper
            if arm == self._arm:
                self._set_sliders(self.slider_targets_rad)  # the ghost with them, should the new limits clip it
            else:
                self._put_ghost(arm, np.clip(self.ghost_of(arm), lower, upper))

    def refresh(self, snapshot: Snapshot) -> None:
        if self.ctx.arm != self._arm:
            self.show_arm(self.ctx.arm)
        reason = self.ctx.selected_block()
        gate((self.apply_button, self.mode), self.command_note, reason)
        if reason is not None and self.mode.value == "live":
            self.mode.value = "apply"  # live mode would send on the next drag once the block lifts
        for arm in self._arms:
            if arm != self._arm:
                self._follow_kept_target(arm)
        state = snapshot.state if self._arm == FIRST_ARM else self._state_of(self._arm)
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
