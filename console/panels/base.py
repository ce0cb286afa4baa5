"""What every console panel shares: the context it is built in, the snapshot it refreshes from, its base class.

A panel builds its widgets in its constructor (inside its tab, which ``ConsoleApp`` opens), and
the app's refresh thread calls ``refresh(snapshot)`` ``REFRESH_HZ`` times a second and
``refresh_info(info)`` on each new ``P/sim/info`` reply. What one panel tells another goes
through the ``ConsoleContext`` (one field per fact, one writer each), never through the other panel.
"""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import viser

from console.flaps import ShownFlap
from console.frame_channel import FrameHub
from console.front_door import Handler
from console.frustums import CameraFrustums
from console.prediction import PredictedView
from console.scene import ConsoleScene
from console.units import DEGREES, AngleUnit
from console.workspace import WorkspaceCloud
from era_client import SentCommand, TeleopClient
from era_common.arms import ARM_NAMES, FIRST_ARM, arm_keys, arm_spec
from era_common.model import SceneModel
from era_common.rest import RestWatch
from era_common.tools import tool_length_m
from era_common.wire import AuthorityState, SimInfo

REFRESH_HZ = 20.0  # scene updates (coalesced to the latest pose)
TEXT_EVERY = 4  # text panels every 4th refresh (5 Hz): readable, and no layout churn
#: A command unanswered this long (s) after its answer was due (its round trip) holds no gate any more: it may
#: be lost (the link's ``loss``). Long beside a plan's time onboard (a cut's, a tool change's: seconds).
LOST_AFTER_S = 15.0


@dataclass(frozen=True)
class Snapshot:
    """What one refresh sees, read once for every panel."""

    tick: int
    text: bool  # the text panels are due (every ``TEXT_EVERY``-th tick)
    wall_s: float  # Unix time of the refresh (s)
    state: dict | None  # the latest ``P/tm/joint_states`` body
    since_joint_states_s: float | None  # since the last one arrived (s), None before the first


@dataclass
class ConsoleContext:
    """The console's shared parts and shared state, handed to every panel.

    The parts (client to ``workspace``) are made and closed by ``ConsoleApp``. The state fields
    below them each have one writer, named in its comment; anyone may read them.
    """

    client: TeleopClient
    server: viser.ViserServer
    scene_model: SceneModel
    scene: ConsoleScene
    frames: FrameHub
    prediction: PredictedView
    frustums: CameraFrustums
    workspace: WorkspaceCloud
    closing: threading.Event = field(default_factory=threading.Event)  # set by ConsoleApp.close
    lock: threading.Lock = field(default_factory=threading.Lock)  # around ghost_q
    unit: AngleUnit = DEGREES  # how angles are shown (Joints)
    ghost_q: np.ndarray | None = None  # the sliders' pose, rad: the commanded ghost (Joints)
    drawn_q: np.ndarray | None = None  # the telemetered arm as drawn, rad (AlwaysInView)
    ghost_wanted: bool = True  # the operator wants the ghost arm shown (Joints)
    previewing: bool = False  # the ghost plays the cut plan (Operate)
    cuts_m: list[list] = field(default_factory=list)  # the cuts so far, world frame, m (Operate)
    #: The flaps of P/tm/blanket that can be drawn (``console.flaps.telemetered_flaps``) (Operate).
    flaps: tuple[ShownFlap, ...] = ()
    #: A preview's flap angles, deg by flap id, on the ghost and in the predicted view; None: the flaps' own
    #: (Operate: the ghost's player).
    ghost_flap_angles: dict[int, float] | None = None
    #: The cut line as last checked by the local planner: (start, end) world m, speed m/s, feasible (Operate).
    cut_line: tuple[tuple[float, ...], tuple[float, ...], float, bool | None] | None = None
    round_trip_s: float = 0.0  # the link delays shown, up + down (s) (Link)
    authority: AuthorityState = field(default_factory=lambda: AuthorityState(holder=None, since=None))  # (Authority)
    on_stop: list[Callable[[], None]] = field(default_factory=list)  # run after a Stop is sent
    replay: dict | None = None  # the sim info's ``replay`` (file, original_prefix): a replay's prefix (Replay)
    replay_status: dict | None = None  # the replay's last R/replay/status, None before one (Replay)
    telemetry_live: bool = False  # joint states arrive (AlwaysInView)
    tool_in_hand: str | None = "cutter"  # the tool on the flange, as P/tm/tool says; None: none (AlwaysInView)
    #: Put the ghost (and the sliders) on joint angles, rad, as an edit not sent yet (Joints).
    pose_ghost: Callable[[np.ndarray], None] = lambda _q: None
    #: Put an arm's ghost (and the sliders, when they show that arm) on joint angles, rad, exactly: Apply sends
    #: them unrounded while the sliders still show them (Joints).
    pose_arm_ghost: Callable[[str, np.ndarray], None] = lambda _arm, _q: None
    #: Send the ghost's joints as ``tc/joints``; its ``seq``, None while commands are blocked (Joints).
    send_ghost: Callable[[], int | None] = lambda: None
    #: Play keyframes ((t s, phase, q rad), ...) on the ghost at a speed-up, a markdown handle for the
    #: progress; False when a preview already plays (Operate: the one player of the ghost's previews).
    play_on_ghost: Callable[..., bool] = lambda _frames, _speedup, _status=None: False
    #: The arm the sliders, Take command and the grapple act on (``era_common.arms`` name) (Arms).
    arm: str = FIRST_ARM
    #: The arms other than the first whose joint states arrive, by name (Arms); the first's: ``telemetry_live``.
    others_live: dict[str, bool] = field(default_factory=dict)
    #: The other arms' ghosts (their sliders' pose, rad), by name; the first arm's is ``ghost_q`` (Joints).
    other_ghost_q: dict[str, np.ndarray] = field(default_factory=dict)
    #: Each arm's rest as every one of its joint states shows it, by name (``rest_block``); fed on the client's
    #: thread by ``observe_rest``, the one writer (a client listener, ConsoleApp).
    rest: dict[str, RestWatch] = field(default_factory=lambda: {name: RestWatch() for name in ARM_NAMES})

    def __post_init__(self) -> None:
        if self.ghost_q is None:
            self.ghost_q = self.scene_model.home_qpos.copy()

    def observe_rest(self, kind: str, body: dict) -> None:
        """Every joint state of every arm into its ``RestWatch``: a ``TeleopClient`` listener (its thread: quick)."""
        if kind == "joint_states":
            self.rest[FIRST_ARM].observe(body)
        elif kind.startswith("arm/") and kind.endswith("/joint_states"):
            watch = self.rest.get(kind.split("/")[1])
            if watch is not None:
                watch.observe(body)

    @property
    def gui(self) -> viser.GuiApi:
        return self.server.gui

    @property
    def tool_length_m(self) -> float:
        """``tool_length_m`` of the kinematics with the tool in hand (m): where the ghost's tip is, for
        its inverse kinematics, the Tool tab's jogs and handle and what a ``tc/tool_pose`` names."""
        return tool_length_m(self.tool_in_hand)

    def command_block(self) -> str | None:
        """Why no command may be sent from this console now (None: they may): every command control
        (Apply, live mode, Start, Abort, Stop, Take/Release, link delays) is disabled with this reason
        beside it, and their handlers send nothing while it holds. A replay first (nothing is executed
        there), then no telemetry (a command into the dark: nobody would see what it does)."""
        if self.replay is not None:
            name = str(self.replay.get("file", "a recording")).rsplit("/", 1)[-1]
            return f"replay of {name}: nothing is commanded here, the arm is a recording"
        if not self.telemetry_live:
            return "no telemetry: commands wait until the arm is heard from"
        return None

    def arm_live(self, arm: str) -> bool:
        """Whether ``arm``'s joint states arrive (the first arm's: ``telemetry_live``)."""
        return self.telemetry_live if arm == FIRST_ARM else self.others_live.get(arm, False)

    def arm_holder(self, arm: str) -> str | None:
        """Who holds command authority over ``arm`` (``AuthorityState.arms``; the first arm's: ``holder``)."""
        if arm == FIRST_ARM:
            return self.authority.holder
        return next((a.holder for a in self.authority.arms or () if a.arm == arm), None)

    def arm_block(self, arm: str) -> str | None:
        """Why nothing may be sent about ``arm`` now (its commands, its authority requests): the first arm's
        is ``command_block``; another's a replay first, then no joint states of its own."""
        if arm == FIRST_ARM or self.replay is not None:
            return self.command_block()
        if not self.arm_live(arm):
            return f"no telemetry from the {arm} arm: commands wait until it is heard from"
        return None

    def selected_block(self) -> str | None:
        """Why the selected arm (``arm``) may not be commanded now: ``arm_block``; for an arm other than the
        first also its command authority held by another operator (the server would reject the command; the
        first arm's controls stay as they always were, the server says it)."""
        reason = self.arm_block(self.arm)
        if reason is not None or self.arm == FIRST_ARM:
            return reason
        holder = self.arm_holder(self.arm)
        if holder is not None and holder != self.client.operator:
            return f"command authority over arm '{self.arm}' is held by '{holder}': Take command in the Authority tab"
        return None

    def first_arm_block(self) -> str | None:
        """Why the first arm's own controls (its tasks: cut, tool change, fold, procedure; its jogs) do not
        apply now: another arm is selected (None while the first is)."""
        if self.arm == FIRST_ARM:
            return None
        what = "a grapple probe" if arm_spec(self.arm).end_effector == "grapple" else "no tool interface"
        return f"the {self.arm} arm carries {what}, no cutter nor tools: select {FIRST_ARM} in Arm, at the top"

    def rest_block(self, arm: str, what: str) -> str | None:
        """Why ``arm`` may not be at rest when ``what`` (a command that starts from rest: "a straight line",
        "a capture"), sent now, lands: this console's last command to ``arm`` still unanswered, or answered after
        the arm's last joint state was sampled (its motion not in the telemetry yet); or the joint states not still
        over the last ``era_common.rest.REST_HOLD_S`` of sim time (one still sample is not rest)."""
        state = self.client.state(arm=arm)
        tc_prefix = arm_keys(arm, self.client.keys.prefix).prefix + "/tc/"
        sent = [c for c in self.client.sent_commands() if c.key.startswith(tc_prefix)]
        if sent and _may_move_arm(sent[-1], state, time.time()):
            return f"a command is on its way: {what} starts from rest, once it is done"
        watch = self.rest[arm]
        if state is not None and not watch.at_rest():
            return f"the {arm} arm is moving: {what} starts from rest (wait, or Stop)"
        return None

    def stop_block(self) -> str | None:
        """Why Stop may not be sent: only in a replay (nothing moves there, and the replay rejects it).
        With no telemetry Stop stays: a stop sent blind is harmless, one withheld from an arm that is
        there but unheard is not."""
        return self.command_block() if self.replay is not None else None

    def telemetered_q(self, arm: str = FIRST_ARM) -> np.ndarray | None:
        """``arm``'s telemetered joint angles (rad) within its joint limits, as the arm is (odd telemetry
        must not send the planner astray); None before its first joint state."""
        state = self.client.state() if arm == FIRST_ARM else self.client.state(arm=arm)
        if state is None:
            return None
        if arm == FIRST_ARM:
            lower, upper = self.scene_model.joint_lower_rad, self.scene_model.joint_upper_rad
        else:
            ids = self.scene_model.arms[arm]
            lower, upper = ids.joint_lower_rad, ids.joint_upper_rad
        return np.clip(np.array(state["position"]), lower, upper)


def _may_move_arm(last: SentCommand, state: dict | None, now_s: float) -> bool:
    """Whether the arm may be about to move on ``last``, the last command sent to it: unanswered (but for
    ``LOST_AFTER_S`` past its round trip: lost on the link, and the in-flight line says it is overdue), or
    answered after the arm's last joint state ``state`` was sampled (its motion not in the telemetry yet)."""
    if last.in_flight:
        answer_due_s = last.stamp if last.confirmable_s is None else last.confirmable_s
        return now_s < answer_due_s + LOST_AFTER_S
    return state is None or float(last.answer.get("stamp", 0)) > state["stamp"]


class Panel:
    """A part of the console's GUI. Subclasses build their widgets in ``__init__(ctx)``.

    ``TAB`` is the tab it goes in (None: always in view, above the tabs); panels naming the same tab
    share it, in the order of ``ConsoleApp.PANELS``.
    """

    TAB: str | None = None

    def __init__(self, ctx: ConsoleContext):
        self.ctx = ctx

    @property
    def info_settled(self) -> bool:
        """False while the panel waits for a first ``P/sim/info`` (the app then asks every second, not 5)."""
        return True

    def routes(self) -> dict[str, Handler]:
        """The panel's own routes on the console's front door (path under ``/era/`` -> handler)."""
        return {}

    def refresh_info(self, info: SimInfo) -> None:
        """A ``P/sim/info`` reply came (about every 5 s)."""

    def refresh(self, snapshot: Snapshot) -> None:
        """One refresh (``REFRESH_HZ``): send what changed, and only that."""

    def close(self) -> None:
        """Stop what the panel runs (threads, plots), before viser stops."""


#: ``P/tm/task`` states that end a task: another may be sent after them.
ENDED_STATES = frozenset({"idle", "done", "aborted", "failed"})


def running_task(task: dict | None) -> str | None:
    """A task that runs (``P/tm/task``), in words: ``a tool change is running (changing)``; None when none runs."""
    if task is None or str(task.get("state")) in ENDED_STATES:
        return None
    what = {"tool_change": "tool change", "fold": "fold"}.get(str(task.get("task")), "cut")
    return f"a {what} is running ({task.get('state')})"


def gate(handles, note, reason: str | None) -> None:
    """Disable ``handles`` while ``reason`` holds (enable them when it is None) and show it in the
    markdown ``note`` beside them (hidden while there is none); sends only what changed."""
    for handle in handles:
        if handle.disabled != (reason is not None):
            handle.disabled = reason is not None
    set_content(note, "" if reason is None else block_markdown(reason))
    if note.visible != (reason is not None):
        note.visible = reason is not None


def show_task_progress(panel, task_name: str, markdown: Callable[[dict | None], str]) -> None:
    """A task panel's progress from ``P/tm/task``: its line (``markdown`` of the status), its bar while
    the last task is ``task_name``, and its Abort while that task runs (gated by the command block).

    ``panel`` has ``ctx``, ``progress_status``, ``progress`` (a progress bar, 0..100), ``abort_button`` and
    ``abort_note``; only what changed is sent.
    """
    task = panel.ctx.client.task()
    mine = task is not None and task.get("task") == task_name
    running = mine and running_task(task) is not None
    set_content(panel.progress_status, markdown(task))
    if panel.progress.visible != mine:
        panel.progress.visible = mine
    if mine:
        value = round(max(0.0, min(100.0, 100.0 * float(task.get("progress", 0.0)))), 1)
        if panel.progress.value != value:
            panel.progress.value = value
    if panel.abort_button.visible != running:
        panel.abort_button.visible = running
    gate((panel.abort_button,), panel.abort_note, panel.ctx.command_block() if running else None)


def block_markdown(reason: str) -> str:
    """The line beside a disabled command control: why it is disabled."""
    return (
        "<div class='era-block' style='color:#f0c060;font-size:13px;padding:0 8px 4px 8px'>"
        f"<b>Disabled</b>: {html.escape(reason)}</div>"
    )


def set_content(handle, content: str) -> None:
    """Send a markdown/HTML element only when its text changed."""
    if handle.content != content:
        handle.content = content
