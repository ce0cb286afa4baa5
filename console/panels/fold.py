"""The Tool tab's Fold a flap folder: the flaps on the blanket, a preview of a fold on the ghost, Fold.

* **Flaps**: those of ``P/tm/blanket`` the console can draw (``ConsoleContext.flaps``: a hostile entry is
  left out), with their size and angle; the dropdown picks one, the slider the angle to fold it to
  (the wire's bounds: above 0, at most 180°; 120° by default: the flap clear of what is under it).
* **Preview on the ghost**: the fold planned on the ground with the onboard planner
  (``era_common.fold.plan_fold``, from the telemetered arm, the tool in hand and the flap's angle now)
  and played on the ghost, the flap turning with it in the ghost's colour and in the predicted view;
  sends nothing.
* **Fold**: ``P/tc/fold`` through the client, disabled with the reason beside it while it cannot be
  sent (``fold_block``: the tool in hand cannot grasp, no flap, a replay, no telemetry, another
  operator's command, a task or a procedure running); its progress (``P/tm/task`` ``fold``) below, and
  Abort fold (``P/tc/cut`` abort: the arm lets go where the flap is and backs out) while it runs.
"""

from __future__ import annotations

import logging
import threading

import viser

from console import text
from console.flaps import ShownFlap, fold_keyframes
from console.panels.base import ConsoleContext, Panel, Snapshot, gate, running_task, set_content, show_task_progress
from era_common.arms import FIRST_ARM
from era_common.fold import FoldInfeasible, FoldPlan, plan_fold
from era_common.kinematics import DEFAULT_ACCEL_LIMIT_RADPS2, DEFAULT_VELOCITY_LIMIT_RADPS
from era_common.tools import GRASP, needs
from era_common.wire.telecommands import MAX_FOLD_DEG

log = logging.getLogger("era.console")

#: The angle a fold asks for unless changed (deg): the flap stands clear of what it covered.
DEFAULT_FOLD_DEG = 120.0
#: The preview plays the fold this much faster than planned (a 120° fold takes about a minute).
PREVIEW_SPEEDUP = 8.0
NO_FLAP = "(no flap yet)"


class FoldPanel(Panel):
    """The flaps, the preview of a fold on the ghost, Fold and its progress."""

    TAB = "Tool"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self._planning: threading.Thread | None = None
        self._note = ""
        self._shown: tuple[ShownFlap, ...] | None = None  # the flaps the list and the dropdown show
        with gui.add_folder("Fold a flap"):
            self.flaps_list = gui.add_markdown(text.flaps_markdown([]))
            self.choice = gui.add_dropdown("Flap", (NO_FLAP,), hint="the flap to fold (P/tm/blanket flaps)")
            self.angle = gui.add_slider(
                "Angle (deg)",
                min=1.0,
                max=MAX_FOLD_DEG,
                step=1.0,
                initial_value=DEFAULT_FOLD_DEG,
                hint="the angle to fold it to about its hinge: 0 lies in the blanket, 180 flat on it beside",
            )
            self.preview_button = gui.add_button(
                "Preview fold on the ghost",
                icon=viser.Icon.PLAYER_PLAY,
                hint=f"the fold planned on the ground as the arm plans it, played on the ghost {PREVIEW_SPEEDUP:g}x "
                "with the flap turning; sends nothing",
            )
            self.preview_button.on_click(lambda _e: self.preview())
            self.preview_status = gui.add_markdown("")
            self.plan_note = gui.add_markdown("")
            self.fold_button = gui.add_button(
                "Fold", icon=viser.Icon.ARROW_BACK_UP, color="green", hint="P/tc/fold: the arm does it onboard"
            )
            self.fold_button.on_click(lambda _e: self.fold())
            self.fold_note = gui.add_html("", visible=False)
            self.progress_status = gui.add_markdown(text.fold_markdown(None))
            self.progress = gui.add_progress_bar(0.0, color="green", visible=False)
            self.abort_button = gui.add_button(
                "Abort fold",
                icon=viser.Icon.PLAYER_STOP,
                color="orange",
                visible=False,
                hint="P/tc/cut abort: the arm lets go of the flap where it is and backs out",
            )
            self.abort_button.on_click(lambda _e: self.abort())
            self.abort_note = gui.add_html("", visible=False)

    # -- the flaps ---------------------------------------------------------------------------
    @staticmethod
    def _option(shown: ShownFlap) -> str:
        """The dropdown's words: without the angle, so a turning flap does not churn the choice."""
        flap = shown.flap
        return text.flap_option(flap.id, flap.length_m, flap.width_m)

    @staticmethod
    def _line(shown: ShownFlap) -> str:
        flap = shown.flap
        return text.flap_option(flap.id, flap.length_m, flap.width_m, shown.angle_deg)

    @property
    def chosen(self) -> ShownFlap | None:
        """The flap the dropdown names, as telemetered; None without one."""
        for shown in self.ctx.flaps:
            if self._option(shown).split(":", 1)[0] == str(self.choice.value).split(":", 1)[0]:
                return shown
        return None

    def choose(self, flap_id: int) -> None:
        """Pick flap ``flap_id`` in the dropdown, as an operator would."""
        self._show_flaps()
        for option in self.choice.options:
            if option.split(":", 1)[0] == f"flap {flap_id}":
                self.choice.value = option
                return
        raise ValueError(f"no flap {flap_id} on the blanket; flaps: {[s.flap.id for s in self.ctx.flaps]}")

    def _show_flaps(self) -> None:
        flaps = self.ctx.flaps
        if flaps == self._shown:
            return
        self._shown = flaps
        options = tuple(self._option(s) for s in flaps) or (NO_FLAP,)
        chosen = str(self.choice.value).split(":", 1)[0]
        if tuple(self.choice.options) != options:
            self.choice.options = options
        same = [o for o in options if o.split(":", 1)[0] == chosen]
        value = same[0] if same else options[0]
        if self.choice.value != value:
            self.choice.value = value
        set_content(self.flaps_list, text.flaps_markdown([self._line(s) for s in flaps]))

    # -- what may be sent --------------------------------------------------------------------
    def fold_block(self) -> str | None:
        """Why Fold may not be sent now (None: it may): the console's ``command_block`` (a replay, no
        telemetry), another arm selected (the fold is the first arm's), another operator holding command,
        the tool in hand unable to grasp (``era_common.tools.needs``), no flap, a task or a procedure running, the
        arm not at rest (``ConsoleContext.rest_block``: a fold starts from rest)."""
        ctx = self.ctx
        reason = ctx.command_block() or ctx.first_arm_block()
        if reason is not None:
            return reason
        holder = ctx.authority.holder
        if holder is not None and holder != ctx.client.operator:
            return f"{holder} holds command: claim it in the Authority tab"
        missing = needs(GRASP, "the fold", ctx.tool_in_hand)
        if missing is not None:
            return missing
        if self.chosen is None:
            return "no flap on the blanket yet: three cuts around a rectangle free one"
        running = running_task(ctx.client.task())
        if running is not None:
            return f"{running}: wait for it, or abort it"
        procedure = ctx.client.procedure() or {}
        if procedure.get("state") in ("running", "held"):
            return f"procedure '{procedure.get('name')}' is {procedure.get('state')}: abort it first"
        return ctx.rest_block(FIRST_ARM, "a fold")

    def fold(self) -> int | None:
        """Send ``P/tc/fold`` of the chosen flap to the angle asked; its ``seq``, None (nothing sent) while
        ``fold_block``."""
        reason = self.fold_block()
        if reason is not None:
            log.info("tc/fold not sent: %s", reason)
            return None
        shown, angle = self.chosen, float(self.angle.value)
        seq = self.ctx.client.fold(angle, flap=shown.flap.id)
        log.info("sent tc/fold of flap %d to %g°, seq %d", shown.flap.id, angle, seq)
        return seq

    def abort(self) -> None:
        """``P/tc/cut`` abort (the fold lets go and backs out); nothing while commands are blocked."""
        if self.ctx.command_block() is None:
            self.ctx.client.abort_cut()

    # -- the preview -------------------------------------------------------------------------
    def ground_plan(self, shown: ShownFlap, angle_deg: float, in_hand: str | None, q) -> FoldPlan:
        """The fold of ``shown`` to ``angle_deg`` from joints ``q`` (rad; None: home) with ``in_hand``,
        planned on the ground with the onboard planner and its default rate limits; ``FoldInfeasible``
        says why not."""
        model = self.ctx.scene_model
        q = model.home_qpos if q is None else q
        return plan_fold(
            model,
            shown.flap,
            angle_deg,
            in_hand,
            q,
            DEFAULT_VELOCITY_LIMIT_RADPS,
            DEFAULT_ACCEL_LIMIT_RADPS2,
            shown.angle_deg,
        )

    def preview(self) -> None:
        """Plan the fold on the ground (in a thread) and play it on the ghost, the flap turning with it."""
        if self._planning is not None and self._planning.is_alive():
            return
        shown, angle, in_hand, q = self.chosen, float(self.angle.value), self.ctx.tool_in_hand, self.ctx.telemetered_q()
        if shown is None:
            self._note = "No flap to fold yet."
            return

        def plan_and_play() -> None:
            self._note = f"Planning the fold of flap {shown.flap.id} to {angle:g}° on the ground…"
            try:
                plan = self.ground_plan(shown, angle, in_hand, q)
            except FoldInfeasible as exc:
                self._note = f"The ground's planner refuses it, as the arm would: {exc}"
                return
            self._note = (
                f"Planned on the ground: {plan.duration_s:.0f} s, flap {shown.flap.id} from "
                f"{plan.angle_from_deg:.0f}° to {plan.angle_to_deg:.0f}° (approach {plan.approach_route})"
            )
            frames = fold_keyframes(plan, in_hand)
            if not self.ctx.play_on_ghost(frames, PREVIEW_SPEEDUP, self.preview_status):
                self._note += "; not played: another preview plays on the ghost"

        self._planning = threading.Thread(target=plan_and_play, name="fold-preview", daemon=True)
        self._planning.start()

    # -- refresh -----------------------------------------------------------------------------
    def refresh(self, snapshot: Snapshot) -> None:
        ctx = self.ctx
        self._show_flaps()
        block = self.fold_block()
        gate((self.fold_button,), self.fold_note, block)
        if not snapshot.text:
            return
        preview_block = needs(GRASP, "the fold", ctx.tool_in_hand) or (None if self.chosen else "no flap yet")
        if self.preview_button.disabled != (preview_block is not None):
            self.preview_button.disabled = preview_block is not None
        set_content(self.plan_note, self._note)
        show_task_progress(self, "fold", text.fold_markdown)
