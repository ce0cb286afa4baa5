"""The Procedure tab: build a servicing procedure, check it on the ground, upload it, and supervise it.

* **Build**: steps added one at a time (the Operate tab's checked cut line, a move to the ghost's
  joints, a wait, a tool change; "Gate the next step" gates the one added next; the cuts only while
  the tool in hand by then is the cutter, the reason beside them otherwise), or the standard flap in one click:
  three cuts around the cut line (the line is the flap's free edge, the two sides run ``FLAP_DEPTH_M``
  from its ends towards the blanket's centre, the fourth side stays as the hinge). The steps are the
  wire's (``era_common.wire.procedure``); nothing is sent while building.
* **Preview on the ghost**: the same plans played on the ghost (``ConsoleContext.play_on_ghost``), so the
  predicted tool view shows the procedure too.
* **Check and upload**: every cut planned on the ground with the onboard planner, each from where
  the previous step leaves the arm (from the telemetered arm), as the arm will check it again; only a
  procedure that passes is sent (``P/tc/procedure`` load).
* **Run**: Start, then the steps with their state and times from ``P/tm/procedure``; a hold as a
  prompt (why, since when, what the arm proposes, what an answer costs) with Go, Skip and Abort, each
  naming the hold shown.
"""

from __future__ import annotations

import html
import logging
import threading
import time

import numpy as np
import viser

from console import text
from console.flaps import fold_keyframes
from console.panels.base import ConsoleContext, Panel, Snapshot, gate, set_content
from era_common.cut import CutInfeasible, plan_cut
from era_common.flaps import find_flaps
from era_common.fold import FOLD_TOOL, FoldInfeasible, plan_fold
from era_common.kinematics import DEFAULT_ACCEL_LIMIT_RADPS2, DEFAULT_VELOCITY_LIMIT_RADPS
from era_common.tool_change import ToolChangeInfeasible, plan_tool_change
from era_common.tools import CUT, GRASP, TOOL_NAMES, needs
from era_common.wire.procedure import CONTACT_KINDS

log = logging.getLogger("era.console")

#: The standard flap's sides run this far from the free edge's ends (m): a 15 cm flap, room for a hand tool.
FLAP_DEPTH_M = 0.15
#: The standard flap is folded back this far (deg): clear of what it covered (the Fold control's default).
FLAP_FOLD_DEG = 120.0
NAME = "flap"
FLAP_BUTTON = "Standard flap: cuts, gripper, fold"
#: The preview plays the procedure this much faster than planned.
PREVIEW_SPEEDUP = 5.0
#: A joint move's two speed ramps (s) on top of its largest joint's travel at its rate limit, and how
#: long the preview shows a wait (or a step the ghost cannot show): estimates for the ghost only.
MOVE_RAMPS_S = 1.0
WAIT_SHOWN_S = 2.0


class ProcedurePanel(Panel):
    TAB = "Procedure"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self.steps: list[dict] = []  # the procedure being built, as the wire's steps
        self._checking: threading.Thread | None = None
        self._check_note = ""
        with gui.add_folder("Run"):
            self.status = gui.add_markdown(text.procedure_markdown(None))
            self.hold_prompt = gui.add_html("", visible=False)
            self.start_button = gui.add_button("Start procedure", icon=viser.Icon.PLAYER_PLAY, color="green")
            self.start_button.on_click(lambda _e: self._send(self.ctx.client.start_procedure))
            self.go_button = gui.add_button("Go", icon=viser.Icon.PLAYER_TRACK_NEXT, color="yellow", visible=False)
            self.go_button.on_click(lambda _e: self._answer(self.ctx.client.go))
            self.skip_button = gui.add_button("Skip step", icon=viser.Icon.PLAYER_SKIP_FORWARD, visible=False)
            self.skip_button.on_click(lambda _e: self._answer(self.ctx.client.skip))
            self.abort_button = gui.add_button("Abort procedure", icon=viser.Icon.PLAYER_STOP, color="orange")
            self.abort_button.on_click(lambda _e: self._send(self.ctx.client.abort_procedure))
            self.run_note = gui.add_html("", visible=False)
        with gui.add_folder("Build"):
            self.name = gui.add_text("Name", NAME)
            self.autonomy = gui.add_dropdown(
                "Autonomy",
                ("contact", "step", "anomaly"),
                initial_value="contact",
                hint="where the arm holds for the ground by itself: before steps that touch the client or a tool "
                "(contact), before every step (step), only on anomalies (anomaly)",
            )
            self.gate_next = gui.add_checkbox("Gate the next step", False, hint="the arm holds before it for a Go")
            self.buttons: dict[str, viser.GuiButtonHandle] = {}
            for label, action in (
                ("Add cut: the Operate tab's line", self.add_cut),
                (FLAP_BUTTON, self.add_flap),
                ("Add move: to the ghost's joints", self.add_move),
                ("Add wait", self.add_wait),
            ):
                self.buttons[label] = gui.add_button(label)
                self.buttons[label].on_click(lambda _e, action=action: action())
                if action == self.add_flap:  # why the cuts cannot be added: below both
                    self.cut_note = gui.add_html("", visible=False)
            self.change_to = gui.add_dropdown(
                "Tool to take", TOOL_NAMES, initial_value=TOOL_NAMES[1], hint="the tool a tool change step takes"
            )
            for label, action in (
                ("Add tool change: the tool above", self.add_tool_change),
                ("Remove last step", self.remove_last),
                ("Clear", self.clear),
            ):
                self.buttons[label] = gui.add_button(label)
                self.buttons[label].on_click(lambda _e, action=action: action())
            self.built = gui.add_markdown(self._built_markdown())
            self.preview_button = gui.add_button(
                "Preview on the ghost",
                icon=viser.Icon.PLAYER_PLAY,
                hint=f"the whole procedure planned on the ground and played on the ghost {PREVIEW_SPEEDUP:g}x; "
                "sends nothing",
            )
            self.preview_button.on_click(lambda _e: self.preview())
            self.preview_status = gui.add_markdown("")
            self.upload_button = gui.add_button("Check and upload", icon=viser.Icon.UPLOAD, color="blue")
            self.upload_button.on_click(lambda _e: self.upload())
            self.upload_note = gui.add_html("", visible=False)

    # -- building --------------------------------------------------------------------------
    def _add(self, step: dict) -> None:
        if self.gate_next.value:
            step["gate"] = True
            self.gate_next.value = False
        self.steps.append(step)
        self._check_note = ""
        set_content(self.built, self._built_markdown())

    def tool_after_steps(self) -> str | None:
        """The tool in hand once the steps built so far have run: the arm's now, then each tool change's."""
        tool = self.ctx.tool_in_hand
        for step in self.steps:
            if step["kind"] == "tool_change":
                tool = step["tool"]
        return tool

    def cut_block(self) -> str | None:
        """Why no cut step may be added next: the tool in hand then cannot cut (``era_common.tools.needs``)."""
        return needs(CUT, "the cut", self.tool_after_steps())

    def add_tool_change(self) -> None:
        """A tool change step to the tool the dropdown names."""
        self._add({"kind": "tool_change", "tool": str(self.change_to.value)})

    def add_cut(self) -> bool:
        """The Operate tab's line as a cut step (False, with a note, while it is not a feasible line or
        the tool in hand by then cannot cut)."""
        reason = self.cut_block()
        if reason is not None:
            self._note(reason)
            return False
        line = self.ctx.cut_line
        if line is None or not line[3]:
            self._note("the Operate tab's line is not feasible (or not checked yet): set it there first")
            return False
        start, end, speed, _ = line
        self._add({"kind": "cut", "start": _rounded(start), "end": _rounded(end), "speed": float(speed)})
        return True

    def add_move(self) -> None:
        self._add({"kind": "move", "joints": [round(float(q), 6) for q in self.ctx.ghost_q]})

    def add_wait(self) -> None:
        self._add({"kind": "wait"})

    def add_flap(self) -> bool:
        """The whole standard flap: three cuts (the Operate tab's line as the flap's free edge, its two sides
        towards the blanket's centre, ``FLAP_DEPTH_M``, the far side left as the hinge), a change to the
        gripper, the fold of the free edge back to ``FLAP_FOLD_DEG`` and, when the ground's planners reach
        it from where the fold leaves the arm, a change back to the cutter. False, with a note, when the
        tool in hand then cannot cut or the line is not set."""
        reason = self.cut_block()
        if reason is not None:
            self._note(reason)
            return False
        line = self.ctx.cut_line
        if line is None or line[3] is None:
            self._note("set the flap's free edge as the Operate tab's cut line first")
            return False
        blanket = self.ctx.scene_model.blanket
        a, b = (np.array(blanket.plane_point(p)[:2]) for p in line[:2])
        along = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
        side = np.array([-along[1], along[0]])
        if float(side @ -(a + b) / 2) < 0:  # towards the centre
            side = -side
        a2, b2 = a + FLAP_DEPTH_M * side, b + FLAP_DEPTH_M * side
        speed = float(line[2])
        steps = [
            {
                "kind": "cut",
                "start": _rounded(blanket.from_plane([*p, 0.0])),
                "end": _rounded(blanket.from_plane([*q, 0.0])),
                "speed": speed,
            }
            for p, q in ((a2, a), (a, b), (b, b2))
        ]
        tool = self.tool_after_steps()
        if needs(GRASP, "the fold", tool) is not None:
            steps.append({"kind": "tool_change", "tool": FOLD_TOOL})
        edge = [[round(float(x), 4) for x in p] for p in (a, b)]
        steps.append({"kind": "fold", "edge": edge, "angle_deg": FLAP_FOLD_DEG})
        back = {"kind": "tool_change", "tool": tool}
        words = ""
        if tool is not None and tool != FOLD_TOOL:
            error = self.ground_plan([*self.steps, *steps, back], self.ctx.telemetered_q())[1]
            if error is None or not error.startswith(f"step {len(self.steps) + len(steps)} "):
                steps.append(back)  # reachable (or an earlier step fails: the check on upload says which)
            else:
                words = f"no change back to the {tool}: {error}"
        for step in steps:
            self._add(step)
        self._note(words)
        return True

    def remove_last(self) -> None:
        if self.steps:
            self.steps.pop()
            set_content(self.built, self._built_markdown())

    def clear(self) -> None:
        self.steps.clear()
        set_content(self.built, self._built_markdown())

    def _built_markdown(self) -> str:
        if not self.steps:
            return "*No steps yet.*"
        lines = []
        for i, step in enumerate(self.steps):
            gate_words = " (gate)" if step.get("gate") else ""
            if step["kind"] == "cut":
                length = float(np.linalg.norm(np.subtract(step["end"], step["start"])))
                words = f"cut {length:.3f} m at {step['speed']:g} m/s"
            elif step["kind"] == "move":
                words = "move to " + ", ".join(f"{q:.2f}" for q in step["joints"]) + " rad"
            elif step["kind"] == "tool_change":
                words = f"tool change: take the {step['tool']}"
            elif step["kind"] == "fold":
                words = f"fold the free edge back to {step['angle_deg']:g}°"
            else:
                words = step["kind"]
            autonomy = str(self.autonomy.value)
            if not gate_words and (autonomy == "step" or (autonomy == "contact" and step["kind"] in CONTACT_KINDS)):
                gate_words = f" (the arm holds before it: {autonomy})"
            lines.append(f"{i}. {words}{gate_words}")
        return "  \n".join(lines)

    def _note(self, words: str) -> None:
        """A line under the build buttons (shown on the next refresh)."""
        self._check_note = words

    # -- check and upload --------------------------------------------------------------------
    def upload_block(self) -> str | None:
        """Why Check and upload may not be sent now: ``command_block``, another arm selected (a procedure is
        the first arm's), no steps, a check under way, a procedure running."""
        reason = self.ctx.command_block() or self.ctx.first_arm_block()
        if reason is not None:
            return reason
        if not self.steps:
            return "no steps: build the procedure first"
        if self._checking is not None and self._checking.is_alive():
            return "being checked on the ground…"
        procedure = self.ctx.client.procedure() or {}
        if procedure.get("state") in ("running", "held"):
            return f"procedure '{procedure.get('name')}' is {procedure.get('state')}: abort it first"
        return None

    def upload(self) -> None:
        """Check the steps on the ground (in a thread), then send them as ``tc/procedure`` load."""
        if self.upload_block() is not None:
            return
        steps, name, autonomy = [dict(s) for s in self.steps], str(self.name.value), str(self.autonomy.value)
        q = self.ctx.telemetered_q()
        self._checking = threading.Thread(
            target=self._check_and_send, args=(steps, name, autonomy, q), name="procedure-check", daemon=True
        )
        self._check_note = "Checking on the ground…"
        self._checking.start()

    def _check_and_send(self, steps: list[dict], name: str, autonomy: str, q) -> None:
        error = self.ground_plan(steps, q)[1]
        if error is not None:
            self._check_note = f"Not sent: {error}"
            return
        seq = self.ctx.client.load_procedure(name, steps, autonomy)
        self._check_note = f"Checked on the ground: {len(steps)} steps; sent as tc/procedure load (seq {seq})"
        log.info("sent tc/procedure load %r seq %d", name, seq)

    def ground_plan(self, steps: list[dict], q) -> tuple[list, str | None]:
        """The steps planned on the ground from ``q`` (rad; None: home) with the tool in hand now, each
        from where the previous leaves the arm and with the tool it leaves on the flange, as the arm will
        plan them: the keyframes of the whole procedure ((t s, phase, q rad, tool on the flange), for
        the ghost), or the first step that fails and why."""
        model = self.ctx.scene_model
        q = model.home_qpos if q is None else np.asarray(q, float)
        tool = self.ctx.tool_in_hand
        frames, t = [(0.0, "start", q, tool)], 0.0
        cut_lines: list[np.ndarray] = []  # the procedure's cuts so far, (u, v) m: the flaps a fold step finds
        for index, step in enumerate(steps):
            if step["kind"] == "cut":
                try:
                    reason = needs(CUT, "the cut", tool)
                    if reason is not None:
                        raise CutInfeasible(reason)
                    plan = plan_cut(step["start"], step["end"], step["speed"], model, q_current=q)
                except CutInfeasible as exc:
                    return frames, f"step {index} (cut) is infeasible on the ground: {exc}"
                frames += [(t + dt, f"step {index}: {phase}", qk, tool) for dt, phase, qk in plan.keyframes()[1:]]
                t, q = frames[-1][0], plan.q_standoff_end
                cut_lines.append(np.array([model.blanket.plane_point(p)[:2] for p in (step["start"], step["end"])]))
            elif step["kind"] == "tool_change":
                try:
                    change = plan_tool_change(
                        model, step["tool"], tool, q, DEFAULT_VELOCITY_LIMIT_RADPS, DEFAULT_ACCEL_LIMIT_RADPS2
                    )
                except ToolChangeInfeasible as exc:
                    return frames, f"step {index} (tool change) is infeasible on the ground: {exc}"
                frames += [
                    (t + dt, f"step {index}: {phase}", qk, held) for dt, phase, qk, held in change.keyframes()[1:]
                ]
                t, tool = frames[-1][0], change.tool_to
            elif step["kind"] == "fold":
                try:
                    reason = needs(GRASP, "the fold", tool)
                    if reason is not None:
                        raise FoldInfeasible(reason)
                    flap, angle_from = self._flap_for(step, cut_lines)
                    fold = plan_fold(
                        model,
                        flap,
                        float(step["angle_deg"]),
                        tool,
                        q,
                        DEFAULT_VELOCITY_LIMIT_RADPS,
                        DEFAULT_ACCEL_LIMIT_RADPS2,
                        angle_from,
                    )
                except FoldInfeasible as exc:
                    return frames, f"step {index} (fold) is infeasible on the ground: {exc}"
                frames += [
                    (t + dt, f"step {index}: {phase}", qk, held, angles)
                    for dt, phase, qk, held, angles in fold_keyframes(fold, tool)[1:]
                ]
                t, q = frames[-1][0], np.asarray(fold.retract.q_samples_rad[-1], float)
            elif step["kind"] == "move":
                goal = np.asarray(step["joints"], float)
                t += float(np.max(np.abs(goal - q) / DEFAULT_VELOCITY_LIMIT_RADPS)) + MOVE_RAMPS_S
                frames.append((t, f"step {index}: move", goal, tool))
                q = goal
            else:
                t += WAIT_SHOWN_S
                frames.append((t, f"step {index}: {step['kind']} (the arm waits)", q, tool))
        return frames, None

    def _flap_for(self, step: dict, cut_lines: list[np.ndarray]):
        """The flap a fold step names and its angle then (deg): one on the blanket now (telemetered), else
        one the procedure's cuts before it free (at 0°), as the arm finds it; ``FoldInfeasible``: none."""
        for shown in self.ctx.flaps:
            if step.get("flap") == shown.flap.id or (step.get("edge") and shown.flap.matches_edge(step["edge"])):
                return shown.flap, shown.angle_deg
        if step.get("edge"):
            size = self.ctx.scene_model.blanket.size
            first = max((s.flap.id for s in self.ctx.flaps), default=-1) + 1
            for flap in find_flaps(cut_lines, size, first_id=first):
                if flap.matches_edge(step["edge"]):
                    return flap, 0.0
        raise FoldInfeasible("no flap on the blanket or freed by the cuts before it has that free edge")

    def preview(self) -> None:
        """Plan the steps on the ground (in a thread) and play the whole procedure on the ghost."""
        if not self.steps:
            return
        steps, q = [dict(s) for s in self.steps], self.ctx.telemetered_q()

        def plan_and_play() -> None:
            frames, error = self.ground_plan(steps, q)
            if error is not None:
                self._check_note = f"Preview stopped: {error}"
            if len(frames) > 1:
                self.ctx.play_on_ghost(frames, PREVIEW_SPEEDUP, self.preview_status)

        threading.Thread(target=plan_and_play, name="procedure-preview", daemon=True).start()

    # -- running -------------------------------------------------------------------------------
    def _send(self, send) -> None:
        if self.ctx.command_block() is None:
            send()

    def _answer(self, send) -> None:
        """Go or Skip naming the hold shown (nothing while commands are blocked or none is shown)."""
        hold = self.current_hold()
        if hold is not None and self.ctx.command_block() is None:
            send(hold["hold"])

    def current_hold(self) -> dict | None:
        procedure = self.ctx.client.procedure()
        if procedure is None or procedure.get("state") != "held" or not isinstance(procedure.get("hold"), dict):
            return None
        return procedure["hold"]

    def refresh(self, snapshot: Snapshot) -> None:
        if not snapshot.text:
            return
        ctx = self.ctx
        procedure = ctx.client.procedure()
        set_content(self.status, text.procedure_markdown(procedure))
        hold = self.current_hold()
        shown = hold is not None
        set_content(self.hold_prompt, text.procedure_hold_html(hold, time.time(), ctx.round_trip_s) if shown else "")
        for handle in (self.hold_prompt, self.go_button, self.skip_button):
            if handle.visible != shown:
                handle.visible = shown
        state = (procedure or {}).get("state")
        block = ctx.command_block()
        gate((self.go_button, self.skip_button), self.run_note, block if shown else None)
        for button, why in (
            (
                self.start_button,
                block
                or ctx.first_arm_block()
                or (None if state in ("loaded", "done", "aborted", "failed") else "load one"),
            ),
            (self.abort_button, block or (None if state in ("running", "held") else "none running")),
        ):
            if button.disabled != (why is not None):
                button.disabled = why is not None
        cut_buttons = [self.buttons["Add cut: the Operate tab's line"], self.buttons[FLAP_BUTTON]]
        gate(cut_buttons, self.cut_note, self.cut_block())
        why_not = self.upload_block()
        if self.upload_button.disabled != (why_not is not None):
            self.upload_button.disabled = why_not is not None
        note = self._check_note or (why_not if why_not and self.steps else "")
        set_content(self.upload_note, f"<div style='font-size:13px;padding:0 8px'>{html.escape(note)}</div>")
        if self.upload_note.visible != bool(note):
            self.upload_note.visible = bool(note)


def _rounded(point) -> list[float]:
    """A world point (m) for a step, to 0.1 mm."""
    return [round(float(x), 4) for x in point]
