"""The Operate tab: task state and phase, the cut line and its feasibility, Start / Abort, preview, cut plots.

The cut line is set with two handles on the blanket (``console.cut_gizmo``, which checks it with
the onboard planner) or by its (u, v) fields. This panel also keeps the page's overlay on the
camera frames and the predicted tool view in step with the line and the cuts so far; the one
writer of ``ConsoleContext.cuts_m`` and ``ConsoleContext.previewing``.
"""

from __future__ import annotations

import html
import itertools
import logging
import threading
import time

import numpy as np
import viser

from console import text
from console.cut_gizmo import FEASIBLE_RGB, INFEASIBLE_RGB, PENDING_RGB, CutGizmo, Feasibility
from console.flaps import telemetered_flaps, with_angles
from console.panels.base import (
    REFRESH_HZ,
    ConsoleContext,
    Panel,
    Snapshot,
    block_markdown,
    gate,
    running_task,
    set_content,
)
from console.plots import CutPlots
from console.scene import IN_HAND, MAX_DRAWN_DISTANCE_M
from era_common.tools import CUT, needs

log = logging.getLogger("era.console")

PREVIEW_SPEEDUP = 5.0  # the preview plays the plan this much faster than planned, unless changed
#: A planned line counts as cut already when this share of points along it lies within
#: ALREADY_CUT_TOLERANCE_M of a cut so far (P/tm/blanket, world frame): the blade's lateral error is
#: sub-millimetre and the kerf a few mm wide, so 5 mm is "the same line", a parallel one 1 cm off is not.
ALREADY_CUT_TOLERANCE_M = 0.005
ALREADY_CUT_SHARE = 0.9
CONFIRM_WINDOW_S = 5.0  # a second click on Start within this confirms cutting a cut line again
START_LABEL = "Start autonomous cut"
CONFIRM_LABEL = "Cut it again? Click to confirm"


class OperatePanel(Panel):
    TAB = "Operate"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self.gizmo: CutGizmo | None = None  # made last: its first answer may come before it is stored
        self._cuts_seq = None
        self._preview: threading.Thread | None = None
        self._preview_stop = threading.Event()
        self.task_status = gui.add_markdown(text.task_markdown(None))
        self.task_progress = gui.add_progress_bar(0.0, color="yellow")
        # A held cut's prompt and its answers (Abort cut below is the other one).
        self.hold_prompt = gui.add_html("", visible=False)
        self.resume_button = gui.add_button(
            "Resume cut",
            icon=viser.Icon.PLAYER_PLAY,
            color="yellow",
            visible=False,
            hint="go on along the rest of the line: tc/cut resume naming the hold shown",
        )
        self.resume_button.on_click(lambda _e: self.resume_cut())
        self.resume_note = gui.add_html("", visible=False)
        self.cut_status = gui.add_markdown(text.CUT_LINE_HINT)
        self._confirm_until = -np.inf  # monotonic time until which a second Start click confirms
        self._cut_already: tuple = (None, False)  # (line and cuts, lies along them) last worked out
        self.start_cut_button = gui.add_button(START_LABEL, icon=viser.Icon.SCISSORS, disabled=True, color="green")
        self.start_cut_button.on_click(lambda _e: self.start_cut())
        self.start_note = gui.add_html("", visible=False)  # why Start is disabled, or the confirmation asked
        self.abort_button = gui.add_button(
            "Abort cut", icon=viser.Icon.PLAYER_STOP, color="orange", hint="retract the blade and end the cut"
        )
        self.abort_button.on_click(lambda _e: self.abort_cut())
        self.abort_note = gui.add_html("", visible=False)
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
            self.preview_button.on_click(lambda _e: self.toggle_preview())
            self.preview_status = gui.add_markdown("")
        with gui.add_folder("Cut plots", expand_by_default=False):
            self.cut_plots = CutPlots(gui, ctx.client, ctx.scene_model.blanket)
        with gui.add_folder("Cut line"):
            self.cut_start_uv = gui.add_vector2("Start (u, v) m", (-0.2, 0.0), step=0.01)
            self.cut_end_uv = gui.add_vector2("End (u, v) m", (0.2, 0.0), step=0.01)
            self.cut_start_uv.on_update(lambda e: self._on_cut_uv("start", e))
            self.cut_end_uv.on_update(lambda e: self._on_cut_uv("end", e))
            self.cut_speed = gui.add_slider("Speed (m/s)", min=0.01, max=0.1, step=0.01, initial_value=0.1)
            self.cut_speed.on_update(self._on_cut_speed)
        self.gizmo = CutGizmo(ctx.server, ctx.scene_model, self._on_feasibility, ctx.telemetered_q)
        ctx.play_on_ghost = self.play_on_ghost
        self._send_overlay()

    @property
    def previewing(self) -> bool:
        """The ghost plays the plan (false only once it is back on the sliders)."""
        return self.ctx.previewing

    def start_block(self) -> str | None:
        """Why Start may not be sent now: the console's ``command_block``, else another arm selected (the
        cut is the first arm's), else a task running, else no cutter in hand (``era_common.tools.needs``)."""
        reason = self.ctx.command_block() or self.ctx.first_arm_block()
        if reason is not None:
            return reason
        task = self.ctx.client.task()
        if task is not None and task.get("state") == "held":
            return "the cut is held: answer it with Resume cut or Abort cut"
        running = running_task(task)
        if running is not None:
            return f"{running}: Abort is the way"
        return needs(CUT, "the cut", self.ctx.tool_in_hand)

    def line_cut_already(self) -> bool:
        """The planned line lies along a cut so far (``ALREADY_CUT_SHARE`` of it within
        ``ALREADY_CUT_TOLERANCE_M``); worked out again only when the line or the cuts change."""
        result, cuts = self.gizmo.checked, self.ctx.cuts_m
        key = (result.start_m, result.end_m, id(cuts))
        if self._cut_already[0] != key:
            along = bool(cuts) and lies_along(
                result.start_m, result.end_m, cuts, ALREADY_CUT_TOLERANCE_M, ALREADY_CUT_SHARE
            )
            self._cut_already = (key, along)
        return self._cut_already[1]

    def start_cut(self) -> None:
        """Send the checked line as ``tc/cut`` start; nothing while it is not feasible or ``start_block``
        holds. A line cut already asks first: a second click within ``CONFIRM_WINDOW_S`` sends it."""
        result = self.gizmo.checked
        if not result.feasible:  # infeasible, or a line moved and not checked yet: nothing is sent
            why = "being checked" if result.feasible is None else "infeasible"
            log.info("tc/cut start not sent: the line is %s", why)
            return
        reason = self.start_block()
        if reason is not None:
            log.info("tc/cut start not sent: %s", reason)
            return
        if self.line_cut_already() and time.monotonic() > self._confirm_until:
            self._confirm_until = time.monotonic() + CONFIRM_WINDOW_S
            self._show_start_note()
            return
        self._confirm_until = -np.inf
        self._show_start_note()
        seq = self.ctx.client.start_cut(result.start_m, result.end_m, self.gizmo.speed_mps)
        log.info("sent tc/cut start seq %d", seq)

    def abort_cut(self) -> None:
        """Send ``tc/cut`` abort (nothing while ``command_block`` holds)."""
        if self.ctx.command_block() is None:
            self.ctx.client.abort_cut()

    def current_hold(self) -> dict | None:
        """The hold the cut waits on (``P/tm/task`` state ``held``), or None."""
        task = self.ctx.client.task()
        if task is None or task.get("state") != "held" or not isinstance(task.get("hold"), dict):
            return None
        return {**task["hold"], "braking": task.get("phase") == "hold_brake"}

    def resume_block(self, hold: dict | None) -> str | None:
        """Why Resume may not be sent now: no hold, the console's ``command_block``, the arm still braking."""
        if hold is None:
            return "no cut is held"
        reason = self.ctx.command_block()
        if reason is not None:
            return reason
        return "the arm is still braking; Resume once it holds" if hold["braking"] else None

    def resume_cut(self) -> None:
        """Send ``tc/cut`` resume naming the hold shown (nothing while ``resume_block`` holds)."""
        hold = self.current_hold()
        reason = self.resume_block(hold)
        if reason is not None:
            log.info("tc/cut resume not sent: %s", reason)
            return
        seq = self.ctx.client.resume_cut(hold["hold"])
        log.info("sent tc/cut resume of hold %d, seq %d", hold["hold"], seq)

    def _show_hold(self) -> None:
        """The hold prompt and Resume while a cut is held; hidden otherwise (each set only on change)."""
        hold = self.current_hold()
        shown = hold is not None
        set_content(self.hold_prompt, text.hold_html(hold, hold["braking"]) if shown else "")
        for handle in (self.hold_prompt, self.resume_button):
            if handle.visible != shown:
                handle.visible = shown
        if shown:
            gate((self.resume_button,), self.resume_note, self.resume_block(hold))
        elif self.resume_note.visible:
            self.resume_note.visible = False

    def _show_start_note(self) -> None:
        """Start enabled only for a feasible line with nothing blocking it; the reason (or the
        confirmation asked, or that the line is cut already) beside it. Each widget is set only
        when it changes: this runs on every refresh, and every set is a message to every page."""
        reason = self.start_block()
        feasible = bool(self.gizmo is not None and self.gizmo.checked.feasible)
        disabled = reason is not None or not feasible
        if disabled:
            self._confirm_until = -np.inf
        confirming = time.monotonic() <= self._confirm_until
        label = CONFIRM_LABEL if confirming else START_LABEL
        if reason is not None:
            note = block_markdown(reason)
        elif confirming:
            note = _note(
                f"This line is cut already (within {ALREADY_CUT_TOLERANCE_M * 1000:.0f} mm of a cut): "
                f"click again within {CONFIRM_WINDOW_S:.0f} s to cut it again"
            )
        elif feasible and self.line_cut_already():
            note = _note("This line is cut already: Start asks to confirm")
        else:
            note = ""
        if self.start_cut_button.disabled != disabled:
            self.start_cut_button.disabled = disabled
        if self.start_cut_button.label != label:
            self.start_cut_button.label = label
        set_content(self.start_note, note)
        if self.start_note.visible != bool(note):
            self.start_note.visible = bool(note)

    def _on_cut_uv(self, name: str, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # our own echo of a handle drag
        handle = self.cut_start_uv if name == "start" else self.cut_end_uv
        self.gizmo.set_uv(name, handle.value)

    def _on_cut_speed(self, _event) -> None:
        self.gizmo.speed_mps = float(self.cut_speed.value)
        self.gizmo.request_check()

    def _on_feasibility(self, result: Feasibility) -> None:
        self.ctx.cut_line = (tuple(result.start_m), tuple(result.end_m), result.speed_mps, result.feasible)
        self._show_start_note()
        self.preview_button.disabled = not result.feasible
        self._send_overlay()
        length = float(np.linalg.norm(np.subtract(result.end_m, result.start_m)))
        self.cut_status.content = text.feasibility_markdown(result.feasible, length, result.duration_s, result.reason)

    def _line_rgb(self) -> tuple[int, int, int]:
        """The planned line's colour: feasible, pending (not checked yet) or infeasible."""
        feasible = self.gizmo.checked.feasible
        return FEASIBLE_RGB if feasible else PENDING_RGB if feasible is None else INFEASIBLE_RGB

    def _send_overlay(self) -> None:
        """The page's overlay on the camera frames: the planned line (in its feasibility colour), the
        blanket's outline and the cuts so far, on the blanket's outer face (world frame, m)."""
        if self.gizmo is None:
            return  # a first check that finished while the gizmo was being made: sent right after
        blanket = self.ctx.scene_model.blanket
        face = blanket.thickness / 2
        half_u, half_v = blanket.size[0] / 2, blanket.size[1] / 2
        corners = [(-half_u, -half_v), (half_u, -half_v), (half_u, half_v), (-half_u, half_v)]
        outline = [blanket.from_plane(np.array([u, v, face])) for u, v in corners]
        lift = blanket.normal * face
        self.ctx.frames.set_overlay(
            {
                "line": [_rounded(self.gizmo.point(name) + lift) for name in ("start", "end")],
                "line_rgb": list(self._line_rgb()),
                "outline": [_rounded(p) for p in outline],
                "cuts": [[_rounded(p) for p in line] for line in self.ctx.cuts_m],
            }
        )

    def _predict(self) -> None:
        """Ask for the predicted tool view at the ghost as drawn (the preview's pose while it plays),
        with the cuts so far and the planned line in its feasibility colour; renders only on change."""
        ctx, gizmo = self.ctx, self.gizmo
        line = [gizmo.point("start"), gizmo.point("end")]
        ctx.prediction.update(
            ctx.scene.ghost_q,
            ctx.cuts_m,
            line,
            self._line_rgb(),
            tool_in_hand=ctx.scene.ghost_tool,
            flaps=with_angles(ctx.flaps, ctx.ghost_flap_angles),
        )

    # -- preview of the onboard plan on the ghost ----------------------------------------------
    def toggle_preview(self) -> None:
        """Play the checked plan on the ghost arm, or stop playing it."""
        if self.playing():
            self._preview_stop.set()
            return
        plan = self.gizmo.checked.plan
        if plan is not None:
            self.play_on_ghost(plan.keyframes(), float(self.preview_speedup.value))

    def playing(self) -> bool:
        """A preview plays on the ghost now."""
        return self._preview is not None and self._preview.is_alive()

    def play_on_ghost(self, frames, speedup: float, status=None) -> bool:
        """Play ``frames`` ((t s, phase, q rad) in time order: ``CutPlan.keyframes``; or (t s, phase, q rad,
        tool) with the tool on the ghost's flange on the way to each: ``ToolChangePlan.keyframes``; or with
        the flaps' angles too, {id: deg}, turning in step: ``console.flaps.fold_keyframes``) on the
        ghost at ``speedup``, then put it back on the sliders; nothing is sent. ``status``: a markdown handle
        for the progress (default the Operate preview's). False when a preview already plays.
        (``ConsoleContext.play_on_ghost``: the Procedure tab previews a whole procedure through it.)"""
        if self.playing():
            return False
        self._preview_stop.clear()
        args = (list(frames), float(speedup), status or self.preview_status)
        self._preview = threading.Thread(target=self._play_frames, args=args, daemon=True)
        self._preview.start()
        return True

    def _play_frames(self, frames, speedup: float, status) -> None:
        """Step the ghost along the keyframes (joint interpolation) at ``speedup``; then put it back on
        the sliders. Nothing is sent: Start sends the checked plan's line."""
        ctx = self.ctx
        times = np.array([frame[0] for frame in frames])
        qs = np.array([frame[2] for frame in frames])
        self.preview_button.label = "Stop preview"
        was_visible = ctx.ghost_wanted
        ctx.previewing = True
        t0 = time.monotonic()
        try:
            while not self._preview_stop.wait(1.0 / REFRESH_HZ) and not ctx.closing.is_set():
                t = (time.monotonic() - t0) * speedup
                if t > times[-1]:
                    break
                k = int(np.clip(np.searchsorted(times, t, side="right"), 1, len(times) - 1))
                span = max(times[k] - times[k - 1], 1e-9)
                q = qs[k - 1] + (qs[k] - qs[k - 1]) * float(np.clip((t - times[k - 1]) / span, 0.0, 1.0))
                ctx.scene.set_ghost_tool(frames[k][3] if len(frames[k]) > 3 else IN_HAND)
                if len(frames[k]) > 4:  # a fold: the flap turns with the arm
                    share = float(np.clip((t - times[k - 1]) / span, 0.0, 1.0))
                    before, after = frames[k - 1][4], frames[k][4]
                    angles = {i: before.get(i, a) + (a - before.get(i, a)) * share for i, a in after.items()}
                    ctx.ghost_flap_angles = angles
                    ctx.scene.set_ghost_flaps(with_angles(ctx.flaps, angles))
                ctx.scene.set_ghost(q)
                ctx.scene.set_ghost_visible(True)
                set_content(status, text.preview_markdown(frames[k][1], t, times[-1], speedup))
        finally:
            self.preview_button.label = "Preview cut"
            set_content(status, "")
            ctx.scene.set_ghost_tool(IN_HAND)
            ctx.ghost_flap_angles = None
            ctx.scene.set_ghost_flaps(None)
            ctx.scene.set_ghost(ctx.ghost_q)
            ctx.scene.set_ghost_visible(was_visible)
            ctx.previewing = False  # last: whoever reads it false sees the ghost back on the sliders

    def refresh(self, snapshot: Snapshot) -> None:
        ctx = self.ctx
        if self.gizmo is not None:
            self._show_start_note()
        gate((self.abort_button,), self.abort_note, ctx.command_block())
        self._show_hold()
        self._predict()
        self.cut_plots.update(snapshot.wall_s)
        for name, handle in (("start", self.cut_start_uv), ("end", self.cut_end_uv)):
            uv = tuple(round(float(x), 3) for x in self.gizmo.uv(name))
            if tuple(handle.value) != uv:
                handle.value = uv
        blanket = ctx.client.blanket()
        if blanket is not None and blanket["seq"] != self._cuts_seq:
            self._cuts_seq = blanket["seq"]
            ctx.scene.set_cuts([np.array(line) for line in blanket["cuts"] if len(line) >= 2])
            ctx.cuts_m = [line for line in drawable_polylines(blanket["cuts"]) if len(line) >= 2]
            model = ctx.scene_model
            ctx.flaps = telemetered_flaps(blanket, model.blanket.size, len(model.flap_slots.slots))
            ctx.scene.set_flaps(ctx.flaps)
            self._send_overlay()
        if snapshot.text:
            task = ctx.client.task()
            set_content(self.task_status, text.task_markdown(task))
            if task is not None:
                progress = float(np.clip(100.0 * float(task.get("progress", 0.0)), 0.0, 100.0))
                self.task_progress.value = round(progress, 1)

    def close(self) -> None:
        self._preview_stop.set()
        if self._preview is not None:
            self._preview.join(timeout=2.0)  # it puts the ghost back: before viser stops
        if self.gizmo is not None:
            self.gizmo.close()
        self.cut_plots.close()


def _note(words: str) -> str:
    """A line beside Start that is not a block (the confirmation asked, a line cut already)."""
    return f"<div style='color:#f0c060;font-size:13px;padding:0 8px 4px 8px'>{html.escape(words)}</div>"


def lies_along(start_m, end_m, polylines, tolerance_m: float, share: float, samples: int = 21) -> bool:
    """``share`` of ``samples`` points along start -> end lie within ``tolerance_m`` of one of ``polylines``."""
    points = np.linspace(np.asarray(start_m, float), np.asarray(end_m, float), samples)
    near = np.zeros(samples, dtype=bool)
    for line in polylines:
        vertices = np.asarray(line, dtype=float).reshape(-1, 3)
        for a, b in itertools.pairwise(vertices):
            ab = b - a
            t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-18), 0.0, 1.0)
            near |= np.linalg.norm(points - (a + t[:, None] * ab), axis=1) <= tolerance_m
    return bool(near.mean() >= share)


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
