"""The Tool tab's Change tool folder: the tool box and the tool in hand, a preview of a change, Change tool.

* **Tool box**: the tool in hand and each slot's tool, from ``P/tm/tool`` (with the tools' masses and
  capabilities from ``P/sim/info`` ``tools``), and the last capture's misalignment.
* **Preview on the ghost**: the change planned on the ground with the onboard planner
  (``era_common.tool_change.plan_tool_change``, from the telemetered arm and the tool in hand) and
  played on the ghost (``ConsoleContext.play_on_ghost``), the ghost's flange carrying what the arm
  would carry in each phase; sends nothing.
* **Change tool**: ``P/tc/tool`` change through the client, disabled with the reason beside it while it
  cannot be sent (``change_block``); the change's progress (``P/tm/task`` ``tool_change``) below, and
  Abort change (``P/tc/cut`` abort: the arm backs out and holds) while one runs.
"""

from __future__ import annotations

import logging
import threading

import viser

from console import text
from console.panels.base import ConsoleContext, Panel, Snapshot, gate, running_task, set_content, show_task_progress
from era_common.arms import FIRST_ARM
from era_common.kinematics import DEFAULT_ACCEL_LIMIT_RADPS2, DEFAULT_VELOCITY_LIMIT_RADPS
from era_common.tool_change import ToolChangeInfeasible, ToolChangePlan, plan_tool_change
from era_common.tools import TOOLS, tool_spec
from era_common.wire import SimInfo

log = logging.getLogger("era.console")

#: The preview plays the change this much faster than planned (a change takes about half a minute).
PREVIEW_SPEEDUP = 5.0


class ToolsPanel(Panel):
    """The tool box, the tool in hand, the preview of a change on the ghost and Change tool."""

    TAB = "Tool"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        #: Each tool as this panel shows it: the registry's labels, the sim's slots, masses and capabilities.
        self.tools: list[dict] = [
            {"name": t.name, "label": t.label, "slot": t.slot, "mass_kg": t.mass_kg, "capabilities": t.capabilities}
            for t in TOOLS
        ]
        self._planning: threading.Thread | None = None
        self._note = ""  # the last preview's outcome, or why it stopped
        with gui.add_folder("Change tool"):
            self.box = gui.add_html(text.tool_box_html(None, self.tools))
            self.choice = gui.add_dropdown(
                "Tool",
                self._options(),
                initial_value=self._options()[1],
                hint="the tool to take; its capabilities after the colon (cut: the autonomous cut and a "
                "procedure's cuts; grasp: folds; inspect: a close look)",
            )
            self.preview_button = gui.add_button(
                "Preview change on the ghost",
                icon=viser.Icon.PLAYER_PLAY,
                hint=f"the change planned on the ground as the arm plans it, played on the ghost "
                f"{PREVIEW_SPEEDUP:g}x: stow the tool in hand, take the new one, come back; sends nothing",
            )
            self.preview_button.on_click(lambda _e: self.preview())
            self.preview_status = gui.add_markdown("")  # the ghost player's progress while it plays
            self.plan_note = gui.add_markdown("")  # what the ground's planner made of the last preview
            self.change_button = gui.add_button(
                "Change tool",
                icon=viser.Icon.ARROWS_EXCHANGE,
                color="green",
                hint="P/tc/tool change: the arm does it onboard",
            )
            self.change_button.on_click(lambda _e: self.change())
            self.change_note = gui.add_html("", visible=False)  # why Change tool is disabled
            self.progress_status = gui.add_markdown(text.tool_change_markdown(None))
            self.progress = gui.add_progress_bar(0.0, color="green", visible=False)
            self.abort_button = gui.add_button(
                "Abort change",
                icon=viser.Icon.PLAYER_STOP,
                color="orange",
                visible=False,
                hint="P/tc/cut abort: the arm backs out along the slot and holds; the tools stay where they are held",
            )
            self.abort_button.on_click(lambda _e: self.abort())
            self.abort_note = gui.add_html("", visible=False)

    # -- the tools ---------------------------------------------------------------------------
    def _options(self) -> tuple[str, ...]:
        return tuple(text.tool_option(t["name"], t["label"], t["capabilities"]) for t in self.tools)

    @property
    def chosen(self) -> str:
        """The wire name of the tool the dropdown names."""
        options = self._options()
        value = self.choice.value
        return self.tools[options.index(value)]["name"] if value in options else self.tools[0]["name"]

    def choose(self, tool: str) -> None:
        """Pick ``tool`` (a wire name) in the dropdown, as an operator would."""
        names = [t["name"] for t in self.tools]
        self.choice.value = self._options()[names.index(tool_spec(tool).name)]

    def refresh_info(self, info: SimInfo) -> None:
        """The sim's own slots, masses and capabilities (``P/sim/info`` ``tools``) for the tools this
        console's model has; a tool it lacks is left out (nothing could draw or plan it)."""
        if not info.tools:
            return
        known = {t.name: t for t in TOOLS}
        tools = [
            {
                "name": t.name,
                "label": known[t.name].label,
                "slot": t.slot,
                "mass_kg": t.mass_kg,
                "capabilities": tuple(t.capabilities),
            }
            for t in info.tools
            if t.name in known
        ]
        if tools and tools != self.tools:
            chosen = self.chosen
            self.tools = tools
            options = self._options()
            self.choice.options = options
            names = [t["name"] for t in tools]
            self.choice.value = options[names.index(chosen)] if chosen in names else options[0]

    # -- what may be sent --------------------------------------------------------------------
    def change_block(self) -> str | None:
        """Why Change tool may not be sent now (None: it may): the console's ``command_block`` (a replay,
        no telemetry), another arm selected (the tools are the first arm's), another operator holding
        command, no ``P/tm/tool`` yet, a task or a procedure running, the chosen tool in hand already, the arm not
        at rest (``ConsoleContext.rest_block``: a change starts from rest)."""
        ctx = self.ctx
        reason = ctx.command_block() or ctx.first_arm_block()
        if reason is not None:
            return reason
        holder = ctx.authority.holder
        if holder is not None and holder != ctx.client.operator:
            return f"{holder} holds command: claim it in the Authority tab"
        if ctx.client.latest("tool") is None:
            return "no tool telemetry yet (P/tm/tool): the arm's tools are not known"
        running = running_task(ctx.client.task())
        if running is not None:
            return f"{running}: wait for it, or abort it"
        procedure = ctx.client.procedure() or {}
        if procedure.get("state") in ("running", "held"):
            return f"procedure '{procedure.get('name')}' is {procedure.get('state')}: abort it first"
        if self.chosen == ctx.tool_in_hand:
            return f"the {self.chosen} is in hand already"
        return ctx.rest_block(FIRST_ARM, "a tool change")

    def change(self) -> int | None:
        """Send ``P/tc/tool`` change to the chosen tool; its ``seq``, None (nothing sent) while ``change_block``."""
        reason = self.change_block()
        if reason is not None:
            log.info("tc/tool not sent: %s", reason)
            return None
        seq = self.ctx.client.change_tool(self.chosen)
        log.info("sent tc/tool change to the %s, seq %d", self.chosen, seq)
        return seq

    def abort(self) -> None:
        """``P/tc/cut`` abort (the onboard change backs out and holds); nothing while commands are blocked."""
        if self.ctx.command_block() is None:
            self.ctx.client.abort_cut()

    # -- the preview -------------------------------------------------------------------------
    def ground_plan(self, tool: str, in_hand: str | None, q):
        """The change to ``tool`` from joints ``q`` (rad; None: home) with ``in_hand``, planned on the ground
        with the onboard planner and its default rate limits; ``ToolChangeInfeasible`` says why not."""
        model = self.ctx.scene_model
        q = model.home_qpos if q is None else q
        return plan_tool_change(model, tool, in_hand, q, DEFAULT_VELOCITY_LIMIT_RADPS, DEFAULT_ACCEL_LIMIT_RADPS2)

    def preview(self) -> None:
        """Plan the chosen change on the ground (in a thread) and play it on the ghost."""
        if self._planning is not None and self._planning.is_alive():
            return
        tool, in_hand, q = self.chosen, self.ctx.tool_in_hand, self.ctx.telemetered_q()

        def plan_and_play() -> None:
            self._note = f"Planning the change to the {tool} on the ground…"
            try:
                plan = self.ground_plan(tool, in_hand, q)
            except ToolChangeInfeasible as exc:
                self._note = f"The ground's planner refuses it, as the arm would: {exc}"
                return
            self._note = (
                f"Planned on the ground: {plan.duration_s:.0f} s, "
                + ", then ".join(f"{leg.action} the {leg.tool} ({leg.slot})" for leg in plan.legs)
                + f", then back ({plan.return_route})"
            )
            if not self.ctx.play_on_ghost(preview_frames(plan), PREVIEW_SPEEDUP, self.preview_status):
                self._note += "; not played: another preview plays on the ghost"

        self._planning = threading.Thread(target=plan_and_play, name="tool-change-preview", daemon=True)
        self._planning.start()

    # -- refresh -----------------------------------------------------------------------------
    def refresh(self, snapshot: Snapshot) -> None:
        ctx = self.ctx
        gate((self.change_button,), self.change_note, self.change_block())
        if not snapshot.text:
            return
        set_content(self.box, text.tool_box_html(ctx.client.latest("tool"), self.tools))
        set_content(self.plan_note, self._note)
        show_task_progress(self, "tool_change", text.tool_change_markdown)


def preview_frames(plan: ToolChangePlan) -> list[tuple]:
    """``plan.keyframes()`` with each phase named with its leg, as the preview shows it: ``stow the cutter ·
    insert``, ``take the gripper · capture``, ``back · return``."""
    out, leg = [], -1
    for i, (t, phase, q, tool) in enumerate(plan.keyframes()):
        if phase == "approach" and (i == 0 or out[-1][1].rsplit(" · ", 1)[-1] != "approach"):
            leg += 1
        if phase == "start":
            words = "start"
        elif phase == "return":
            words = "back · return"
        else:
            action = plan.legs[leg]
            words = f"{action.action} the {action.tool} · {phase}"
        out.append((t, words, q, tool))
    return out
