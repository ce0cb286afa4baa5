"""Always in view, under Stop: the commands on their way to the arm, and where the arm will be when they land.

Each command this console sent and the sim has not answered yet gets a line that counts down to
its arrival ("stop on its way: reaches the arm in 1.8 s", from ``TeleopClient.sent_commands``'s
``reaches_arm_s``); once its answer comes down the line says so ("stop reached the arm
(accepted)", or rejected with the reason) and fades after ``ANSWER_SHOWN_S``.

While a command is in flight, a red sphere with a label in the 3D view marks where the blade tip
will be when it arrives (``arrival_tip``): the telemetered tip plus its motion from the telemetry's
stamp to the command's arrival, so over the telemetry's age and the time still to go. The motion:
  * during a cut's ``cutting`` phase, along the line this console sent (``tc/cut`` start), at its
    speed, never past its end: what the onboard planner does in that phase, so the marker is right
    where a straight-line guess from the velocity would overshoot the line's end;
  * otherwise, each joint on at its telemetered rate but not past its telemetered target
    (``arrival_joints``: the arm goes to its target at a limited rate), the tip where the forward
    kinematics put it, anchored on the telemetered tip. A straight line from the tip's velocity
    would overshoot by metres in 5 s when joints stop at their targets within that time.
The marker is the newest in-flight command's; it goes once that command is answered. Another arm's
command (``P/arm/<arm>/tc/<name>``, issue 26) is named with its arm ("holder joints on its way") and its
marker is that arm's tip (the holder's probe tip), from its own joint states, on its own base.
"""

from __future__ import annotations

import html
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from console.panels.base import ConsoleContext, Panel, Snapshot, set_content
from console.scene import ArmPoser
from era_client.client import SentCommand
from era_common.arms import FIRST_ARM, arm_spec
from era_common.kinematics import forward_kinematics

ORDER = 2.5  # after Stop (2), before the tabs (3): a line appearing never moves the Stop button
ANSWER_SHOWN_S = 4.0  # an answered command's line stays this long, fading, then goes
MAX_LINES = 4  # the newest commands shown; older ones are in the Link tab
CUTTING_PHASES = ("cutting",)  # the task phases in which the blade follows the sent line


@dataclass(frozen=True)
class CutLine:
    """The line a ``tc/cut`` start sent: world frame (m), blade-tip speed (m/s)."""

    start_m: np.ndarray
    end_m: np.ndarray
    speed_mps: float


def arrival_tip(
    tip_m: Sequence[float], velocity_mps: Sequence[float], horizon_s: float, line: CutLine | None = None
) -> np.ndarray:
    """Where the blade tip will be ``horizon_s`` after it was at ``tip_m`` (world frame, m).

    Args:
        tip_m: the telemetered tip position.
        velocity_mps: its telemetered velocity (used without ``line``).
        horizon_s: from the telemetry's stamp to the command's arrival (age + time to go), >= 0.
        line: the cut being run, when its blade is on the line: the tip then goes along it at
            ``line.speed_mps`` and stops at ``line.end_m``.
    """
    tip = np.asarray(tip_m, dtype=float)
    horizon_s = max(0.0, float(horizon_s))
    if line is None:
        return tip + np.asarray(velocity_mps, dtype=float) * horizon_s
    axis = np.asarray(line.end_m, float) - np.asarray(line.start_m, float)
    length = float(np.linalg.norm(axis))
    if length < 1e-9:
        return tip
    axis /= length
    done = float(np.dot(tip - line.start_m, axis))  # how far along the line the tip is
    to_go = max(0.0, length - done)
    return tip + axis * min(to_go, line.speed_mps * horizon_s)


def arrival_joints(q_rad, qdot_rad_s, target_rad, horizon_s: float) -> np.ndarray:
    """The joint angles ``horizon_s`` on: each joint at its rate, stopping at its target (rad)."""
    q, qdot, target = (np.asarray(v, dtype=float) for v in (q_rad, qdot_rad_s, target_rad))
    step = qdot * max(0.0, float(horizon_s))
    to_target = target - q
    heading = np.sign(step) == np.sign(to_target)  # moving towards the target: stop on it
    return np.where(heading & (np.abs(step) > np.abs(to_target)), target, q + step)


def arm_of(sent: SentCommand) -> str:
    """The arm a command is for: ``P/arm/<arm>/tc/<name>``'s, else the first arm (``P/tc/<name>``)."""
    head, sep, _name = sent.key.rpartition("/tc/")
    parts = head.split("/")
    return parts[-1] if sep and len(parts) >= 2 and parts[-2] == "arm" else FIRST_ARM


def command_name(sent: SentCommand) -> str:
    """The words for a command: ``stop``, ``joints``, ``cut start``, ``cut abort``; another arm's with its
    name first (``holder joints``, ``holder grapple capture``)."""
    name = sent.key.rsplit("/", 1)[-1]
    action = sent.payload.get("action") if isinstance(sent.payload, dict) else None
    words = f"{name} {action}" if isinstance(action, str) else name
    arm = arm_of(sent)
    return words if arm == FIRST_ARM else f"{arm} {words}"


def command_line(sent: SentCommand, now_s: float) -> str:
    """The line for one command in flight, at Unix time ``now_s``."""
    name = command_name(sent)
    if sent.reaches_arm_s is None:
        return f"{name} on its way (link delays not known yet)"
    to_arm = sent.reaches_arm_s - now_s
    if to_arm > 0:
        return f"{name} on its way: reaches the arm in {to_arm:.1f} s"
    due = (sent.confirmable_s or sent.reaches_arm_s) - now_s
    answer = f"its answer due in {due:.1f} s" if due > 0 else f"no answer yet, {-due:.1f} s overdue"
    return f"{name} at the arm since {-to_arm:.1f} s: {answer}"


def answer_line(sent: SentCommand) -> str:
    """The line for an answered command: accepted, or rejected with the reason."""
    name, answer = command_name(sent), sent.answer or {}
    if answer.get("code") == "accepted":
        return f"{name} reached the arm (accepted)"
    return f"{name} reached the arm (rejected: {answer.get('message', 'no reason given')})"


def in_flight_html(
    in_flight: Sequence[SentCommand], answered: Sequence[tuple[SentCommand, float]], now_s: float
) -> str:
    """The panel: one line per command in flight (counting down), then the answered ones (``(command,
    seconds since its answer came)``), fading over ``ANSWER_SHOWN_S``. Empty when there are none."""
    rows = []
    for sent in in_flight:
        rows.append(
            "<div class='era-in-flight' data-state='in-flight' style='color:#ffd54f'>"
            f"{html.escape(command_line(sent, now_s))}</div>"
        )
    for sent, since_s in answered:
        accepted = (sent.answer or {}).get("code") == "accepted"
        opacity = max(0.25, 1.0 - since_s / ANSWER_SHOWN_S)
        colour, state = ("#9bd39b", "accepted") if accepted else ("#ff7b72", "rejected")
        rows.append(
            f"<div class='era-in-flight' data-state='{state}' style='color:{colour};opacity:{opacity:.2f}'>"
            f"{html.escape(answer_line(sent))}</div>"
        )
    if not rows:
        return "<div id='era-in-flight'></div>"
    return (
        "<div id='era-in-flight' style='font:13px/1.4 ui-monospace,Menlo,Consolas,monospace;padding:4px 8px;"
        "background:rgba(255,255,255,0.05);border-radius:6px'>" + "".join(rows) + "</div>"
    )


class InFlightPanel(Panel):
    """The commands on their way (countdown, then their answer) and the marker of where they land."""

    TAB = None

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        self.status = ctx.gui.add_html(in_flight_html((), (), time.time()), order=ORDER)
        self._world_R_base = ArmPoser(ctx.scene_model).world_T_base[:3, :3]
        self._answered_at: dict[tuple[str, int], float] = {}  # command -> wall s its answer was first seen
        self._started_s = time.time()  # commands sent before this panel was made are not shown
        self._shown: tuple = ()
        #: ``(joint state, position)`` the marker was last placed from and at (one tuple: read whole).
        self.marker_placed: tuple[dict, np.ndarray] | None = None

    def refresh(self, snapshot: Snapshot) -> None:
        now = snapshot.wall_s
        sent = [c for c in self.ctx.client.sent_commands()[-2 * MAX_LINES :] if c.stamp >= self._started_s]
        in_flight = [c for c in sent if c.in_flight]
        answered = []
        for c in sent:
            if c.in_flight:
                continue
            seen = self._answered_at.setdefault((c.key, c.seq), now)
            if now - seen < ANSWER_SHOWN_S:
                answered.append((c, now - seen))
        self._answered_at = {k: v for k, v in self._answered_at.items() if now - v < 10 * ANSWER_SHOWN_S}
        keys = tuple((c.key, c.seq, c.in_flight) for c in in_flight + [c for c, _ in answered])
        if snapshot.text or keys != self._shown:  # a new command or answer shows at once, not at the next text tick
            self._shown = keys
            set_content(self.status, in_flight_html(in_flight[-MAX_LINES:], answered[-MAX_LINES:], now))
        # After the text: viser's page applies a GUI update at once only with no scene update queued
        # ahead of it, and a busy page can take seconds over the 3D frame that draws a new marker.
        self._place_marker(in_flight[-1] if in_flight else None, snapshot)

    def _place_marker(self, sent: SentCommand | None, snapshot: Snapshot) -> None:
        state = snapshot.state
        if sent is not None and arm_of(sent) != FIRST_ARM:
            state = self.ctx.client.state(arm=arm_of(sent))
        if sent is None or sent.reaches_arm_s is None or state is None:
            self.ctx.scene.set_command_marker(None)
            return
        position = self.predicted_tip(sent, state)
        if position is None:
            self.ctx.scene.set_command_marker(None)
            return
        self.marker_placed = (state, position)
        self.ctx.scene.set_command_marker(position, f"{command_name(sent)} lands here")

    def predicted_tip(self, sent: SentCommand, state: dict) -> np.ndarray | None:
        """Where the blade tip will be when ``sent`` reaches the arm, from the joint state ``state``."""
        try:
            tip = np.array(state["tool"]["position"], dtype=float)
            q, qdot, target = (np.array(state[k], dtype=float) for k in ("position", "velocity", "target"))
            stamp = float(state["stamp"])
        except (KeyError, TypeError, ValueError):
            return None
        if not all(np.all(np.isfinite(v)) for v in (tip, q, qdot, target, stamp)):
            return None
        horizon_s = sent.reaches_arm_s - stamp  # the telemetry's age and the time still to go
        arm = arm_of(sent)
        line = self._running_line() if arm == FIRST_ARM else None
        if line is not None:
            return arrival_tip(tip, np.zeros(3), horizon_s, line)
        moved = self._world_tip(arrival_joints(q, qdot, target, horizon_s), arm) - self._world_tip(q, arm)
        return tip + moved

    def _world_tip(self, q: np.ndarray, arm: str = FIRST_ARM) -> np.ndarray:
        # The tip of the tool in hand (another arm's: its grapple probe's, on its base's rotation; the base's
        # offset cancels in a difference).
        if arm == FIRST_ARM:
            return self._world_R_base @ forward_kinematics(q, self.ctx.tool_length_m)[:3, 3]
        spec = arm_spec(arm)
        length_m = 0.0 if spec.grapple is None else spec.grapple.length_m
        return spec.world_T_base()[:3, :3] @ forward_kinematics(q, length_m)[:3, 3]

    def _running_line(self) -> CutLine | None:
        """The line of the cut being run (the last ``tc/cut`` start this console sent), while its
        blade is on the line (``CUTTING_PHASES``); None otherwise."""
        task = self.ctx.client.task()
        if task is None or (task.get("phase") or task.get("state")) not in CUTTING_PHASES:
            return None
        for c in reversed(self.ctx.client.sent_commands()):
            if command_name(c) == "cut start":
                try:
                    p = c.payload
                    return CutLine(np.array(p["start"], float), np.array(p["end"], float), float(p["speed"]))
                except (KeyError, TypeError, ValueError):
                    return None
        return None
