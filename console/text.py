"""The console's text and markup: pure functions of what they show, no viser, no client.

Each returns the markdown or HTML one widget shows (the panels in ``console/panels/`` send it
only when it changed). Telemetered strings are HTML-escaped here, whatever the sender put in them.
"""

from __future__ import annotations

import html
import math
import re
import time
from collections.abc import Iterable, Mapping, Sequence

from console.plot_ticks import MILLIMETRES, deviation_unit
from console.units import RADIANS, AngleUnit
from era_common.wire.telemetry import shown_key

EVENT_COLOURS = {"info": "#9bd39b", "warning": "#f0c060", "error": "#ff7b72"}
CUT_LINE_HINT = "Drag the two handles on the blanket to set the cut line."


def number(value: float, digits: int = 2) -> str:
    """A telemetered value for a table: fixed point, or exponent form when absurdly large."""
    return f"{value:+.{digits}f}" if abs(value) < 1e6 else f"{value:+.3e}"


def clock(stamp) -> str:
    """``HH:MM:SS`` local time of a Unix stamp, ``--:--:--`` when no clock can show it."""
    try:
        return time.strftime("%H:%M:%S", time.localtime(float(stamp)))
    except (OverflowError, OSError, ValueError, TypeError):
        return "--:--:--"


def eta(seconds: float) -> str:
    """A time from now (s; negative: past) as ``in 1.2 s`` or ``0.3 s ago``."""
    return f"in {seconds:.1f} s" if seconds > 0 else f"{-seconds:.1f} s ago"


def command_words(holder: str | None, operator: str) -> str:
    """Who holds command authority, as the banner says it to ``operator``."""
    if holder is None:
        return "Command: open to anyone"
    return "Command: you" if holder == operator else f"Command: {holder} (yours are rejected)"


def banner_html(
    age_s: float | None,
    since_s: float | None,
    command: str,
    replay: Mapping | None = None,
    waiting: str | None = None,
) -> str:
    """The banner: telemetry live (its age, s) or lost (None; ``since_s``: since the last joint
    state, None if none came yet), and ``command`` (``command_words``). In a replay (``replay``: the
    sim info's ``replay``, with the last ``R/replay/status`` under ``"status"`` once one came) a
    REPLAY line first: the file, the time in the recording, the speed, playing or paused. ``waiting``
    (``waiting_words``): what the arm waits for the ground on, a line of its own under the command."""
    command = html.escape(command)
    if waiting is not None:
        command += f"<div id='era-waiting' style='font-weight:600;color:#ffd27a'>{html.escape(waiting)}</div>"
    top = "" if replay is None else replay_line(replay)
    if age_s is None:
        detail = "no telemetry yet" if since_s is None else f"no telemetry for {since_s:.1f} s"
        state, colour = ("replay", "#5b3a99") if replay is not None else ("lost", "#b3261e")
        cause = "the replay sends none here" if replay is not None else "sim server down or unreachable"
        return _banner(state, colour, f"{top}NO TELEMETRY — {detail}: {cause}.", command, bold=True)
    state, colour = ("replay", "#5b3a99") if replay is not None else ("live", "#1e6b34")
    what = "Recorded telemetry" if replay is not None else "Telemetry live"
    return _banner(state, colour, f"{top}{what} · age {age_s:.2f} s", command, bold=False)


def _banner(state: str, colour: str, body: str, command: str, *, bold: bool) -> str:
    """The banner's element: ``data-state`` for tests, the colour, the body (bold when telemetry is
    missing) and the command line under it (escaped already)."""
    weight, small = ("font-weight:600", "font-weight:400;font-size:12px") if bold else ("", "font-size:12px")
    style = f"background:{colour};color:white;padding:8px;border-radius:6px" + (f";{weight}" if weight else "")
    return f"<div id='era-banner' data-state='{state}' style='{style}'>{body}<div style='{small}'>{command}</div></div>"


def replay_line(replay: Mapping) -> str:
    """The banner's REPLAY line: file, ``position / duration``, speed, playing or paused."""
    name = html.escape(str(replay.get("file", "?")).rsplit("/", 1)[-1])
    status = replay.get("status")
    if status is None:
        detail = "asking the replay where it is…"
    else:
        state = {"paused": "PAUSED"}.get(str(status.get("state")), html.escape(str(status.get("state"))))
        detail = (
            f"{float(status['position_s']):.1f} / {float(status['duration_s']):.1f} s · "
            f"×{float(status['speed']):g} · {state}"
        )
    return (
        "<div id='era-replay-banner' style='font-weight:700;font-size:15px;letter-spacing:0.5px'>"
        f"REPLAY · {name} · {detail}"
        "<div style='font-weight:400;font-size:12px'>a recording, not the arm: every command control is off</div>"
        "</div>"
    )


def authority_markdown(holder: str | None, operator: str, note: str | None = None) -> str:
    """The Authority tab's status: who holds command (``holder``, None: nobody), as ``operator`` sees it,
    and ``note`` (the last reply's message, or why there was none) under it."""
    if holder is None:
        text = f"Nobody holds command authority: anyone may command. You are `{operator}`."
    elif holder == operator:
        text = f"**You hold command authority** (`{operator}`)."
    else:
        text = f"Command authority: **`{html.escape(holder)}`**. Your commands will be rejected until you take it."
    return text + (f"  \n{html.escape(note)}" if note else "")


def arm_authority_markdown(arm: str, holder: str | None, operator: str, note: str | None = None) -> str:
    """The Authority tab's status with an arm other than the first selected: who holds command over ``arm``
    (``holder``, None: nobody), as ``operator`` sees it, and ``note`` under it (``authority_markdown``'s)."""
    name = html.escape(arm)
    if holder is None:
        text = f"Nobody holds command authority over the **{name}** arm: anyone may command it. You are `{operator}`."
    elif holder == operator:
        text = f"**You hold command authority over the {name} arm** (`{operator}`)."
    else:
        text = (
            f"Command authority over the **{name}** arm: **`{html.escape(holder)}`**. Its controls are off "
            "until you take it."
        )
    return text + (f"  \n{html.escape(note)}" if note else "")


def task_markdown(task: Mapping | None) -> str:
    """A ``P/tm/task`` body: state and phase as one ("approach · plunge"), then the two fractions, named apart."""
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
        # The deviation plot's unit: µm while the largest is under a millimetre (0.01 mm reads 10 µm).
        unit = deviation_unit(task["deviation_max_m"])
        rms, most = (unit.per_m * task[k] for k in ("deviation_rms_m", "deviation_max_m"))
        digits = 2 if unit is MILLIMETRES else 1
        lines.append(
            f"blade path {1000 * task['cut_length_m']:.0f} mm · deviation RMS "
            f"{rms:.{digits}f} {unit.symbol}, max {most:.{digits}f} {unit.symbol}"
        )
    band = task.get("cut_force_band")
    if task.get("cut_force") is not None and isinstance(band, list | tuple) and len(band) == 2:
        lines.append(f"cutting force {task['cut_force']:.2f} N · detector's band {band[0]:.2f}–{band[1]:.2f} N")
    return "  \n".join(lines)


#: What the console calls each reason a cut holds for (``P/tm/task`` ``hold`` ``reason``).
HOLD_REASONS = {"force_high": "force above its band", "force_low": "force below its band"}
#: What each proposal means on this page.
HOLD_PROPOSALS = {
    "abort": "<b>Abort cut</b> (retract along the normal and hold)",
    "resume": "<b>Resume cut</b> (go on along the line)",
}


def hold_html(hold: Mapping, braking: bool) -> str:
    """The prompt for a held cut (``P/tm/task`` ``hold``): what was felt and where, what the arm proposes,
    and what each answer does. ``braking``: the arm is still coming to rest (Resume waits for it)."""
    reason = str(hold.get("reason", ""))
    proposal = str(hold.get("proposal", ""))
    title = f"Cut held · hold {int(hold['hold'])} · {html.escape(HOLD_REASONS.get(reason, reason))}"
    state = "braking to rest on the line" if braking else "holding on the line, waiting for you"
    proposed = HOLD_PROPOSALS.get(proposal, f"<b>{html.escape(proposal)}</b>")
    return (
        "<div class='era-hold' style='border:2px solid #f0a030;border-radius:6px;padding:6px 8px;"
        "margin:4px 8px;color:#f5d9a8;font-size:13px'>"
        "<div style='font-weight:600;color:#f0a030'><span style='background:#f0a030;color:#202020;"
        f"border-radius:3px;padding:0 4px;margin-right:6px'>HELD</span>{title}</div>"
        f"<div>{html.escape(str(hold.get('message', '')))}</div>"
        f"<div style='margin-top:4px'>The arm is {state}. It proposes {proposed}. <b>Resume cut</b> goes "
        "on along the line; a hard point, climbing on, holds again.</div>"
        "</div>"
    )


def procedure_markdown(status: Mapping | None) -> str:
    """``P/tm/procedure`` as the Procedure tab shows it: name, state and autonomy, then each step with its
    state and its planned and actual times (s)."""
    if status is None:
        return "**Procedure:** no procedure telemetry yet"
    if status.get("name") is None:
        return "**Procedure:** none loaded"
    head = (
        f"**Procedure:** {html.escape(str(status['name']))} · `{html.escape(str(status['state']))}` · autonomy "
        f"`{html.escape(str(status.get('autonomy')))}`"
    )
    rows = ["| # | step | state | planned | actual |", "|---|---|---|---|---|"]
    for i, step in enumerate(status.get("steps") or []):
        state = str(step.get("state", ""))
        here = " ◀" if i == status.get("step") and status.get("state") in ("running", "held") else ""
        gate = " (gate)" if step.get("gated") else ""
        actual = step.get("actual_s")
        rows.append(
            f"| {i} | {html.escape(str(step.get('what', '')))}{gate} | {html.escape(state)}{here} | "
            f"{float(step.get('planned_s', 0.0)):.1f} s | {'' if actual is None else f'{float(actual):.1f} s'} |"
        )
    message = f"  \n{html.escape(str(status['message']))}" if status.get("message") else ""
    return head + message + "\n\n" + "\n".join(rows)


def waiting_words(procedure: Mapping | None, task: Mapping | None, now_s: float) -> str | None:
    """What the arm waits for the ground on (the banner's line), or None: a held procedure, else a held cut."""
    if procedure is not None and procedure.get("state") == "held" and isinstance(procedure.get("hold"), Mapping):
        hold = procedure["hold"]
        what = f"procedure '{procedure.get('name')}' held at step {procedure.get('step')} (hold {hold.get('hold')})"
    elif task is not None and task.get("state") == "held" and isinstance(task.get("hold"), Mapping):
        hold = task["hold"]
        what = f"cut held (hold {hold.get('hold')})"
    else:
        return None
    since = max(0.0, now_s - float(hold.get("since", now_s)))
    return f"The arm waits for the ground: {what} since {since:.1f} s — {hold.get('reason')}"


def procedure_hold_html(hold: Mapping, now_s: float, round_trip_s: float) -> str:
    """The Procedure tab's prompt: why it waits and since when, what the arm proposes, what an answer costs."""
    since = max(0.0, now_s - float(hold.get("since", now_s)))
    proposal = html.escape(str(hold.get("proposal", "")))
    return (
        "<div class='era-procedure-hold' style='border:2px solid #f0a030;border-radius:6px;padding:6px 8px;"
        "margin:4px 8px;color:#f5d9a8;font-size:13px'>"
        "<div style='font-weight:600;color:#f0a030'><span style='background:#f0a030;color:#202020;"
        f"border-radius:3px;padding:0 4px;margin-right:6px'>WAITING</span>hold {int(hold['hold'])} · "
        f"{html.escape(str(hold.get('reason', '')))} · waiting for the ground since {since:.1f} s</div>"
        f"<div>{html.escape(str(hold.get('message', '')))}</div>"
        f"<div style='margin-top:4px'>The arm proposes <b>{proposal}</b>. Each answer costs one round trip "
        f"({round_trip_s:.1f} s) before the arm acts on it.</div>"
        "</div>"
    )


def feasibility_markdown(feasible: bool | None, length_m: float, duration_s: float, reason: str) -> str:
    """The cut line's verdict: feasible (its length, m, and planned duration, s), being checked
    (``feasible`` None: a handle moved) or why not."""
    if feasible is None:
        return f"<span style='color:#c8a032'>**Checking**</span>: {length_m:.3f} m line, planning it as onboard…"
    if feasible:
        return (
            f"<span style='color:#28c850'>**Feasible**</span>: {length_m:.3f} m line, "
            f"planned {duration_s:.1f} s onboard."
        )
    return f"<span style='color:#e63228'>**Infeasible**</span>: {reason}"


def preview_markdown(phase: str, t_s: float, total_s: float, speedup: float) -> str:
    """The preview's progress: the plan's phase at plan time ``t_s`` of ``total_s`` (s), played ``speedup`` x."""
    return f"Preview: **{phase}** · {t_s:.1f} of {total_s:.1f} s planned ({speedup:g}×)"


def limit_markdown(warnings: Iterable[str]) -> str:
    """The Joints tab's limit warnings (``console.workspace.limit_warnings``), one line each."""
    return "".join(f"⚠ {w}  \n" for w in warnings)


def slider_label(joint: str, unit: AngleUnit) -> str:
    return f"{joint} ({unit.symbol.strip()})"


def slider_hint(joint: str, lower_rad: float, upper_rad: float, unit: AngleUnit) -> str:
    return f"{joint} target, {unit.show(lower_rad)} .. {unit.show(upper_rad)} (limits from P/sim/info)"


#: Which pose is whose, above the joint table: the sliders' is the ghost's, not sent until Apply.
GHOST_NOTE = "Sliders = the amber **ghost** (not sent: Apply sends it; live mode sends as you drag)."


def joint_table(state: Mapping | None, unit: AngleUnit) -> str:
    """The telemetered angles of a ``P/tm/joint_states`` body and the arm's target (what was sent and
    taken onboard), as a markdown table in ``unit``, under ``GHOST_NOTE``."""
    if state is None:
        return "Telemetered joints: —"
    head = unit.symbol.strip()
    rows = [
        GHOST_NOTE,
        "",
        f"| joint | telemetered ({head}) | arm's target ({head}, sent) |",
        "|---|---|---|",
    ]
    for name, q, t in zip(state["name"], state["position"], state["target"], strict=True):
        shown = (number(angle * unit.per_rad, unit.digits) for angle in (q, t))
        rows.append(f"| {html.escape(name)} | {' | '.join(shown)} |")
    return "\n".join(rows)


def link_markdown(age_s: float | None, in_flight: Sequence, now_s: float) -> str:
    """The Link tab's status: the measured telemetry age (s) and the commands in flight
    (``TeleopClient.sent_commands(in_flight_only=True)`` entries), their times from ``now_s`` (Unix s)."""
    lines = [f"Measured telemetry age: **{age_s:.2f} s**" if age_s is not None else "Measured telemetry age: —", ""]
    if in_flight:
        lines.append("| command | seq | reaches arm | confirmation |")
        lines.append("|---|---|---|---|")
        for cmd in in_flight:
            reach = "?" if cmd.reaches_arm_s is None else eta(cmd.reaches_arm_s - now_s)
            confirm = "?" if cmd.confirmable_s is None else eta(cmd.confirmable_s - now_s)
            lines.append(f"| {cmd.key.rsplit('/', 1)[-1]} | {cmd.seq} | {reach} | {confirm} |")
    else:
        lines.append("No command in flight.")
    return "\n".join(lines)


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
#: The sim's angles in its event texts (docs/protocol.md: the wire speaks radians): a number then "rad",
#: a list then "rad", and the limits reason "... (rad): joint1=2 not in [-1.571, 1.571]; joint3=...".
_RAD_VALUE = re.compile(rf"({_NUMBER}) rad\b")
_RAD_LIST = re.compile(rf"\[((?:{_NUMBER}, )*{_NUMBER})\] rad\b")
_JOINT_RANGE = re.compile(rf"(joint\d+)=({_NUMBER}) not in \[({_NUMBER}), ({_NUMBER})\]")
_RAD_LIMITS = re.compile(rf"\(rad\): ((?:joint\d+={_NUMBER} not in \[{_NUMBER}, {_NUMBER}\](?:; )?)+)")


def angles_in(message: str, unit: AngleUnit) -> str:
    """``message`` (an event text from the sim, angles in radians) with its angles in ``unit``.

    Only the shapes the sim writes are converted (``_RAD_VALUE``, ``_RAD_LIST``, ``_RAD_LIMITS``);
    anything else is left as it came."""
    if unit.per_rad == RADIANS.per_rad:
        return message
    symbol = unit.symbol.strip()

    def angle(text: str) -> str:
        return f"{float(text) * unit.per_rad:.{unit.precision}f}"  # the sim writes 4 digits: no more here

    def limits(m: re.Match) -> str:
        return f"({symbol}): " + _JOINT_RANGE.sub(
            lambda j: f"{j[1]}={angle(j[2])} not in [{angle(j[3])}, {angle(j[4])}]", m[1]
        )

    message = _RAD_LIMITS.sub(limits, message)
    message = _RAD_LIST.sub(lambda m: "[" + ", ".join(angle(v) for v in m[1].split(", ")) + "]" + symbol, message)
    return _RAD_VALUE.sub(lambda m: angle(m[1]) + symbol, message)


def events_html(events: Sequence[Mapping], unit: AngleUnit = RADIANS) -> str:
    """The event list, newest first, of ``P/tm/events`` bodies given oldest first, angles in ``unit``
    (the sim's text as it came in the row's tooltip)."""
    rows = []
    for event in reversed(events):
        stamp = clock(event.get("stamp", 0))
        colour = EVENT_COLOURS.get(event.get("level"), "#ccc")
        message = str(event.get("message"))
        shown = angles_in(message, unit)
        tip = f" title='{html.escape(message, quote=True)}'" if shown != message else ""
        rows.append(
            f"<div class='era-event' style='font-family:monospace;font-size:11px;color:{colour}'{tip}>{stamp} "
            f"<b>{html.escape(str(event.get('code')))}</b> {html.escape(shown)}</div>"
        )
    return "".join(rows) or "<div style='font-size:11px'>No events yet.</div>"


def rejected_html(bad: Mapping) -> str:
    """'Telemetry rejected': one line per key whose samples the client dropped
    (``TeleopClient.bad_samples()``: key → entry), the key escaped as ``shown_key`` does; empty when none."""
    if not bad:
        return ""
    rows = ["<div id='era-rejected' style='font-size:12px;color:#f0c060'><b>Telemetry rejected</b></div>"]
    for key, entry in sorted(bad.items()):
        rows.append(
            "<div class='era-rejected-key' style='font-family:monospace;font-size:11px;color:#f0c060'>"
            f"{html.escape(shown_key(key))}: {entry.count} dropped, last at {clock(entry.last_s)}: "
            f"{html.escape(entry.last_reason)}</div>"
        )
    return "".join(rows)


#: The blade tip within this of the blanket's surface (mm), inside its outline, reads "on the blanket".
NEAR_BLANKET_MM = 100.0


def reach_markdown(reached: bool, short_m: float, short_rad: float, at_limit: Sequence[str], held: str = "") -> str:
    """What the last Cartesian move of the ghost reached: all of it, or where it stopped and why
    (``at_limit``: the joints on a limit, by name; ``held``: what the fixture kept, if anything)."""
    if reached:
        note = f" ({html.escape(held)})" if held else ""
        return f"<span style='color:#9bd39b'>Ghost: reached{note}.</span>"
    why = (
        f"{', '.join(at_limit)} at {'its limit' if len(at_limit) == 1 else 'their limits'}"
        if at_limit
        else "out of reach"
    )
    return (
        "<span style='color:#f0c060'><b>Ghost stopped</b> at the last reachable pose, "
        f"{short_m * 1e3:.1f} mm and {math.degrees(short_rad):.2f}° short: {html.escape(why)}.</span>"
    )


def tool_readout_markdown(
    world_p_tip_m: Sequence[float],
    uvn_mm: Sequence[float],
    depth_mm: float,
    square_deg: float,
    arm_to_ghost: tuple[float, float] | None,
    on_outline: bool = True,
) -> str:
    """The ghost's blade tip: in the world (m), on the blanket (u, v in mm; depth below the outer
    surface in mm; ``on_outline``: within its sides) and its blade's angle from square, or how far
    off the blanket it is; and how far a send would move the tip (``arm_to_ghost``: mm, deg from the
    telemetered tip; None before telemetry)."""
    x, y, z = (f"{c:+.4f}" for c in world_p_tip_m)
    u, v = (f"{c:+.1f}" for c in uvn_mm[:2])
    near = abs(depth_mm) <= NEAR_BLANKET_MM and on_outline
    blanket = (
        f"On the blanket: u {u} mm, v {v} mm, depth {depth_mm:+.2f} mm; blade {square_deg:.2f}° from square"
        if near
        else f"Off the blanket: {-depth_mm / 1e3:+.3f} m from its surface{'' if on_outline else ', beside its outline'}"
    )
    lines = [f"Ghost tip (world): {x}, {y}, {z} m", blanket]
    if arm_to_ghost is not None:
        lines.append(f"Arm tip → ghost: {arm_to_ghost[0]:.1f} mm, {arm_to_ghost[1]:.2f}°")
    return "<div style='font-size:13px;line-height:1.5'>" + "<br>".join(lines) + "</div>"


def wrench_markdown(body: Mapping | None, info) -> str:
    """The latest reading (a ``P/tm/wrench`` body) against the limits of ``info`` (``SimInfo.wrench``,
    None: the sim has no wrist sensor)."""
    if info is None:
        return "<div style='font-size:13px'>Wrist sensor: none on this arm (no <code>P/tm/wrench</code>).</div>"
    if body is None:
        return f"<div style='font-size:13px'>Wrist sensor ({html.escape(info.frame)}): no reading yet.</div>"
    f, t = math.hypot(*body["force"]), math.hypot(*body["torque"])
    warn = f > 0.8 * info.limit_force_n or t > 0.8 * info.limit_torque_nm
    colour = "#f0c060" if warn else "inherit"
    return (
        f"<div style='font-size:13px;color:{colour}'>Wrist: |F| {f:.1f} N of {info.limit_force_n:g}, "
        f"|τ| {t:.2f} N·m of {info.limit_torque_nm:g} (onboard limits) · {html.escape(str(body['frame']))}, "
        f"{info.rate_hz:g} Hz, noise σ {info.noise_force_n:g} N</div>"
    )


def tool_option(name: str, label: str, capabilities: Sequence[str]) -> str:
    """The Change tool dropdown's words for a tool: ``blanket tool (gripper): grasp``."""
    return f"{label} ({name}): {', '.join(capabilities) or 'nothing'}"


def tool_box_html(tool: Mapping | None, tools: Sequence[Mapping]) -> str:
    """``P/tm/tool`` as the Change tool panel shows it: the tool in hand, each slot of the tool box and
    what it holds, and the last capture's misalignment. ``tools``: ``{name, label, slot, mass_kg,
    capabilities}`` of each tool (``P/sim/info`` ``tools``, the registry's labels)."""
    if tool is None:
        return "<div style='font-size:13px;padding:0 8px'><i>No tool telemetry yet (P/tm/tool).</i></div>"
    by_name = {str(t["name"]): t for t in tools}

    def what(name) -> str:
        spec = by_name.get(str(name))
        if spec is None:
            return html.escape(str(name))
        caps = ", ".join(spec["capabilities"]) or "nothing"
        return f"<b>{html.escape(str(spec['label']))}</b> ({html.escape(str(name))}) · {html.escape(caps)}"

    in_hand = tool.get("in_hand")
    hand = what(in_hand) if in_hand is not None else "<i>none</i> (a change in progress, or the flange empty)"
    rows = []
    slots = tool.get("slots") if isinstance(tool.get("slots"), Mapping) else {}
    for slot, held in slots.items():
        owner = next((n for n, t in by_name.items() if t["slot"] == slot), None)
        if held is not None:
            cell = what(held)
        elif owner is not None and owner == in_hand:
            cell = f"<i>empty: the {html.escape(owner)} is in hand</i>"
        else:
            cell = "<i>empty</i>"
        rows.append(f"<tr><td style='padding-right:8px'>{html.escape(str(slot))}</td><td>{cell}</td></tr>")
    lines = [f"<div>In hand: {hand}</div>", f"<table style='font-size:13px'>{''.join(rows)}</table>"]
    last = tool.get("misalignment")
    if isinstance(last, Mapping):
        verdict = "inside the envelope" if last.get("within") else "outside the envelope: refused"
        lines.append(
            f"<div style='color:#aaa'>Last {html.escape(str(last.get('action')))} of the "
            f"{html.escape(str(last.get('tool')))}: {1e3 * float(last.get('position_m', 0.0)):.1f} mm, "
            f"{float(last.get('angle_deg', 0.0)):.2f}°, {verdict}</div>"
        )
    return f"<div style='font-size:13px;padding:0 8px'>{''.join(lines)}</div>"


def tool_change_markdown(task: Mapping | None) -> str:
    """The last tool change as ``P/tm/task`` says it (``task`` ``tool_change``): state, phase, message and
    the share of its planned time; "none since the last cut" while the last task was another."""
    if task is None or task.get("state") == "idle":  # idle: no task since the start or a reset
        return "**Tool change:** none yet"
    if task.get("task") != "tool_change":
        return f"**Tool change:** none since the last {html.escape(str(task.get('task')))}"
    return task_markdown(task).replace("**Task:**", "**Tool change:**", 1)


def fold_markdown(task: Mapping | None) -> str:
    """The last fold as ``P/tm/task`` says it (``task`` ``fold``): state, phase, message and the share of
    its planned time; "none since the last cut" while the last task was another."""
    if task is None or task.get("state") == "idle":
        return "**Fold:** none yet"
    if task.get("task") != "fold":
        return f"**Fold:** none since the last {html.escape(str(task.get('task')).replace('_', ' '))}"
    return task_markdown(task).replace("**Task:**", "**Fold:**", 1)


def flap_option(flap_id: int, length_m: float, width_m: float, angle_deg: float | None = None) -> str:
    """A flap in words: ``flap 0: 0.30 × 0.15 m`` (the Fold dropdown), ``…, at 0°`` with its angle (the list)."""
    words = f"flap {flap_id}: {length_m:.2f} × {width_m:.2f} m"
    return words if angle_deg is None else f"{words}, at {angle_deg:.0f}°"


def flaps_markdown(lines: list[str]) -> str:
    """The flaps on the blanket, one line each (``flap_option``'s words), or why there are none."""
    if not lines:
        return "**Flaps:** none yet: three cuts around a rectangle free one (the Procedure tab's Standard flap)"
    return "**Flaps:**  \n" + "  \n".join(html.escape(line) for line in lines)


#: An arm's grapple in words while no ``P/arm/<arm>/tm/grapple`` has come (an older sim sends none).
GRAPPLE_NOT_TELEMETERED = "not telemetered"


def grapple_words(state: Mapping | None) -> str:
    """An arm's grapple state (a ``P/arm/<arm>/tm/grapple`` body) in words: ``holding the client``, or ``free · 759 mm,
    18.3° from the fixture`` (the probe tip's misalignment, onboard), with the onboard approach's phase while it runs;
    ``GRAPPLE_NOT_TELEMETERED`` without one."""
    if state is None:
        return GRAPPLE_NOT_TELEMETERED
    if state["holding"]:
        return "holding the client"
    off = state["misalignment"]
    words = f"free · {off['position_m'] * 1e3:.0f} mm, {off['angle_deg']:.1f}° from the fixture"
    return words if state.get("approach") is None else f"{words} · approaching ({state['approach']})"


def arm_line_html(
    arm: str,
    *,
    selected: bool,
    since_s: float | None,
    live: bool,
    moving: bool | None,
    holder: str | None,
    operator: str,
    grapple: str | None = None,
) -> str:
    """One arm's state in one line (the always-in-view Arms list): its name (bold and marked ▶ when the
    controls act on it), its joint states live or not (``since_s``: since the last one, None: none yet),
    moving or still (``moving``: None when unknown), who holds command over it as ``operator`` sees it, and
    ``grapple`` (its grapple's state in words, for an arm with one). ``data-*`` attributes for tests."""
    if live:
        heard = "joint states live"
    elif since_s is None:
        heard = "no joint states yet"
    else:
        heard = f"no joint states for {since_s:.0f} s"
    parts = [heard]
    if moving is not None and live:
        parts.append("moving" if moving else "still")
    who = "nobody" if holder is None else ("you" if holder == operator else holder)
    parts.append(f"command: {who}")
    if grapple is not None:
        parts.append(f"grapple: {grapple}")
    mark, weight = ("▶ ", "700") if selected else ("", "400")
    colour = "#e8e8e8" if live else "#ff9b93"
    data = (
        f"data-arm='{html.escape(arm)}' data-selected='{int(selected)}' data-live='{int(live)}' "
        f"data-moving='{'' if moving is None else int(moving)}' data-holder='{html.escape(holder or '')}'"
    )
    return (
        f"<div class='era-arm' {data} style='font-size:12px;padding:1px 8px;color:{colour}'>"
        f"<b style='font-weight:{weight}'>{mark}{html.escape(arm)}</b> · {html.escape(' · '.join(parts))}</div>"
    )


def arm_absent_html(arm: str) -> str:
    """The Arms list's line of an arm this console draws and the sim does not have (``P/sim/info`` ``arms``)."""
    return (
        f"<div class='era-arm' data-arm='{html.escape(arm)}' data-absent='1' style='font-size:12px;padding:1px 8px;"
        f"color:#a8adb5'><b style='font-weight:400'>{html.escape(arm)}</b> · not on this sim</div>"
    )


def arm_sliders_html(arm: str, joints_key: str) -> str:
    """The Joints tab's line while the sliders act on an arm other than the first: which, and its key."""
    return (
        f"<div id='era-sliders-arm' data-arm='{html.escape(arm)}' style='font-size:13px;padding:0 8px 4px 8px;"
        f"color:#f3c969'>The sliders, the ghost and Apply act on the <b>{html.escape(arm)}</b> arm "
        f"(<code>{html.escape(joints_key)}</code>).</div>"
    )
