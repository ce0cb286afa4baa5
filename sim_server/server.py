"""The space segment as a program: the arm simulation behind the latency link, on Zenoh.

Threads:
    * physics (``run``): paces ``ArmSimulation`` to wall-clock time x ``speed``, applies
      telecommands as the uplink releases them, runs the cut task, checks safety (``safety``), and queues
      telemetry samples on the downlink;
    * two downlink publishers (telemetry, camera frames): publish what the link releases;
    * the camera rig's feeder (``sim_server.cameras``): hands camera frames to the downlink, rendered
      and JPEG-encoded in a renderer process of its own only when something shown changed;
    * Zenoh's own threads run the subscriber and queryable callbacks, which only queue.

Every telecommand is answered by exactly one ``accepted``/``rejected`` event once it reaches the
arm, whatever it holds: an unexpected error while handling one rejects it (with a logged
traceback) and the loop runs on. ``P/sim/**`` is the simulator's control plane and is not delayed.

Supervision: if a thread the arm needs (physics, a downlink publisher) ends while the server is not
stopping, the server sends a ``server_failed`` event (at once, not through the link), logs it,
and calls ``on_fatal``, so its program exits non-zero and a supervisor restarts it: never a
process that answers queries with a dead arm. A camera failure only turns the cameras off.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import mujoco
import numpy as np
import zenoh

from era_common import protocol
from era_common.cameras import DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX
from era_common.cut import CutInfeasible, plan_cut
from era_common.kinematics import DH_TABLE, JOINT_NAMES
from era_common.link_settings import LinkSettings
from era_common.messages import (
    AuthorityReply,
    AuthorityState,
    BlanketState,
    CameraAttachment,
    CameraInfo,
    DHRow,
    Event,
    EventRef,
    JointInfo,
    JointStates,
    SimInfo,
    TaskStatus,
    Telemetry,
    ToolPose,
)
from era_common.model import SceneModel
from era_common.protocol import Keys, Rejected
from era_common.zenoh_session import ZenohOptions
from sim_server.arm import ArmSimulation
from sim_server.authority import CommandAuthority, sender_label
from sim_server.blanket import BlanketCuts
from sim_server.cameras import CameraFrame, CameraRig
from sim_server.cut import CutTask
from sim_server.link import LatencyLink
from sim_server.safety import SafetyMonitor

log = logging.getLogger("era.sim")

TASK_RATE_HZ = 10.0  # task telemetry while a task runs (contract: >= 5 Hz)
IDLE_RATE_HZ = 1.0  # task and blanket telemetry otherwise
MAX_CATCHUP_S = 0.25  # beyond this lag the loop drops the backlog instead of racing
#: The longest time between two offers of the state to the cameras (s): a frame shows state at most
#: this old. Offers fall on joint-state ticks whenever those come this often (50 Hz: every 20 ms), so
#: every rendered frame's ``sim_time`` is that of a joint state sent: a ground tool pairs the two exactly.
MAX_CAMERA_SNAPSHOT_PERIOD_S = 0.02
MAX_JOINT_OFFSET_RAD = np.radians(10.0)  # a model error to study, not a different arm
EVENT_LOG_LEVELS = {"info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


@dataclass
class ServerConfig:
    """Settings of ``era-sim``; the CLI is built from these fields."""

    link: LinkSettings = field(default_factory=LinkSettings)
    speed: float = 1.0
    state_rate_hz: float = 50.0
    camera_fps: float = 15.0
    camera_width: int = DEFAULT_WIDTH_PX
    camera_height: int = DEFAULT_HEIGHT_PX
    cameras: bool = True
    prefix: str = "era"
    zenoh: ZenohOptions = field(default_factory=lambda: ZenohOptions(mode="peer", listen=["tcp/127.0.0.1:7447"]))
    seed: int | None = None
    #: A deliberate onboard model error (``era-sim --joint-offset``): each joint's link angle minus its
    #: encoder reading (rad), unknown to the ground model (``sim_server.arm``). Zero: none.
    joint_offset_rad: tuple[float, ...] = (0.0,) * 6

    def __post_init__(self):
        if not self.speed > 0:
            raise ValueError(f"speed must be > 0, got {self.speed}")
        if not 0 < self.state_rate_hz <= 500:
            raise ValueError(f"state rate must be within (0, 500] Hz, got {self.state_rate_hz}")
        if not 0 < self.camera_fps <= 60:
            raise ValueError(f"camera fps must be within (0, 60], got {self.camera_fps}")
        offset = np.asarray(self.joint_offset_rad, dtype=float)
        if offset.shape != (6,) or not np.all(np.abs(offset) <= MAX_JOINT_OFFSET_RAD):
            raise ValueError(
                f"joint offsets must be 6 angles within ±{np.degrees(MAX_JOINT_OFFSET_RAD):g}° (rad), "
                f"got {self.joint_offset_rad!r}"
            )


@dataclass(frozen=True)
class _PendingCut:
    """A valid cut start whose plan is being computed off the physics thread."""

    cmd: protocol.CutStartCommand
    future: Future


@dataclass(frozen=True)
class _Uplinked:
    """A telecommand as it travels the uplink: its key as received, its name after ``P/tc/`` (None when
    the key is not under it: the bare ``P/tc``, or a wildcard put), ``payload`` (None when too big to keep)."""

    key: str
    name: str | None
    payload: bytes | None
    size: int


def _contained(what: str):
    """Decorate a Zenoh callback: an unexpected exception is logged (with its traceback), never raised.

    Zenoh would only print it; the sender's input is already rejected by the callback's own checks.
    """

    def wrap(callback):
        @functools.wraps(callback)
        def contained(self, *args):
            try:
                return callback(self, *args)
            except Exception:
                log.exception("%s failed; the input is ignored", what)

        return contained

    return wrap


class SimServer:
    """The sim server. ``start()``, then ``run()`` (blocks) or ``serve_in_thread()``; ``stop()``.

    Args:
        config: the settings (``ServerConfig``).
        scene: the scene model (default: the packaged one).
        on_fatal: called once, from the failing thread, when a thread the arm needs ended
            unexpectedly (``fatal_error`` says which and why); the program should then exit non-zero.
    """

    def __init__(
        self,
        config: ServerConfig | None = None,
        scene: SceneModel | None = None,
        on_fatal: Callable[[], None] | None = None,
    ):
        self.config = config or ServerConfig()
        self.on_fatal = on_fatal
        self.fatal_error: str | None = None
        self.keys = Keys(self.config.prefix)
        self.scene = scene or SceneModel()
        self.sim = ArmSimulation(self.scene, joint_offset_rad=self.config.joint_offset_rad)
        self.safety = SafetyMonitor(self.scene, self.sim)
        self.link = LatencyLink(self.config.link, seed=self.config.seed)
        self.cuts = BlanketCuts(self.scene.blanket)
        self.task: CutTask | None = None
        self.authority = CommandAuthority()
        #: The telecommands this server parses (a test may give it a copy with more).
        self.telecommands = protocol.TELECOMMANDS
        self._planner = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cut-planner")
        self._pending_cut: _PendingCut | None = None
        self._seq: dict[str, int] = {}
        self._tm_lock = threading.Lock()
        self._stop = threading.Event()
        self._reset_requested = threading.Event()
        self._threads: list[threading.Thread] = []
        self._session: zenoh.Session | None = None
        self._declared: list = []
        self._camera_rig: CameraRig | None = None
        self.cameras_active = False
        self.real_time_factor = 0.0
        self._last_task_state = "idle"
        self._published_cuts_version = -1
        self._overflow_reported: dict[str, int] = {}

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        """Open the Zenoh session, declare every key, start publishers and cameras."""
        self._session = self.config.zenoh.open()
        s, k = self._session, self.keys
        self._declared += [
            s.declare_subscriber(k.telecommands, self._on_telecommand),
            s.declare_subscriber(k.sim_link, self._on_link_put),
            s.declare_subscriber(k.sim_reset, self._on_reset_put),
            s.declare_queryable(k.sim_info, lambda q: q.reply(k.sim_info, protocol.dumps(self.info()))),
            s.declare_queryable(k.sim_link, lambda q: q.reply(k.sim_link, protocol.dumps(self.link_json()))),
            s.declare_queryable(k.sim_authority, self._on_authority_query),
        ]
        for queue, name in ((self.link.downlink, "downlink"), (self.link.camera_downlink, "camera-downlink")):
            self._spawn(name, self._publish_loop, queue)
        if self.config.cameras:
            self._start_cameras()
        log.info(
            "sim server up: prefix '%s', zenoh %s listen=%s connect=%s, link up %.3f s down %.3f s",
            k.prefix,
            self.config.zenoh.mode or "peer",
            self.config.zenoh.listen,
            self.config.zenoh.connect,
            self.config.link.up_delay_s,
            self.config.link.down_delay_s,
        )
        offsets = [(n, o) for n, o in zip(JOINT_NAMES, self.config.joint_offset_rad, strict=True) if o]
        if offsets:
            shown = ", ".join(f"{n} {np.degrees(o):+g}°" for n, o in offsets)
            log.warning("model error on purpose: link minus encoder %s (the ground model does not know)", shown)

    def _start_cameras(self) -> None:
        c = self.config
        rig = CameraRig(
            self.scene,
            self._on_camera_frame,
            c.camera_fps,
            c.camera_width,
            c.camera_height,
            polylines=self.cuts.polylines,
            on_failure=self._on_camera_failure,
            cuts_version=lambda: self.cuts.version,
        )
        if rig.start():
            self._camera_rig = rig
            self.cameras_active = True
            log.info("cameras %s at %g fps, %dx%d", ", ".join(rig.names), c.camera_fps, c.camera_width, c.camera_height)
        else:
            # rig.error names MUJOCO_GL and EGL's packages where they could be the cause
            log.warning("cameras unavailable, running without them: %s", rig.error)
            self.event("warning", "camera_unavailable", f"camera rendering unavailable: {rig.error}")

    @property
    def session(self) -> zenoh.Session:
        """The server's open Zenoh session (after ``start()``); ``era-teleop``'s console shares it."""
        if self._session is None:
            raise RuntimeError("the sim server is not started")
        return self._session

    def _on_camera_failure(self, reason: str) -> None:
        self.cameras_active = False
        self.event("warning", "camera_unavailable", f"camera rendering failed, running without cameras: {reason}")

    def _spawn(self, name: str, target: Callable, *args) -> threading.Thread:
        """Start a daemon thread the arm needs: its unexpected end is fatal (``_fail``)."""

        def supervised():
            try:
                target(*args)
            except BaseException as exc:  # logged by _fail with its traceback (or expected, on shutdown)
                if not self._stop.is_set():
                    self._fail(name, f"{type(exc).__name__}: {exc}", exc)
                return
            if not self._stop.is_set():
                self._fail(name, "it returned while the server runs", None)

        t = threading.Thread(target=supervised, name=name, daemon=True)
        t.start()
        self._threads.append(t)
        return t

    def _fail(self, thread: str, reason: str, exc: BaseException | None) -> None:
        """A needed thread died: say so (log, and an event sent at once, not through the link) and call ``on_fatal``."""
        with self._tm_lock:
            if self.fatal_error is not None:
                return
            self.fatal_error = f"the {thread} thread ended: {reason}"
        log.critical("%s; the sim server stops", self.fatal_error, exc_info=exc)
        event = Event(level="error", code="server_failed", message=f"{self.fatal_error}; the sim server stops")
        try:
            with self._tm_lock:
                event = dataclasses.replace(event, seq=self._next_seq(self.keys.events), stamp=time.time())
            self._session.put(
                self.keys.events, protocol.dumps(event.to_json()), encoding=zenoh.Encoding.APPLICATION_JSON
            )
        except Exception:
            log.exception("could not send the server_failed event")
        if self.on_fatal is not None:
            self.on_fatal()

    def stop(self) -> None:
        """Stop every thread and close the session (idempotent).

        Every thread is told first and joined after, so they wind down together: the camera's
        frame in progress (the slowest, a render) overlaps physics and the publishers ending.
        """
        self._stop.set()
        self._planner.shutdown(wait=False, cancel_futures=True)
        for queue in (self.link.downlink, self.link.camera_downlink):
            queue.wake()
        if self._camera_rig is not None:
            self._camera_rig.stop()
        deadline_s = time.monotonic() + 1.0
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=max(0.0, deadline_s - time.monotonic()))
        for handle in self._declared:
            handle.undeclare()
        self._declared.clear()
        if self._session is not None:
            self._session.close()
            self._session = None

    def serve_in_thread(self) -> threading.Thread:
        """Run the physics loop in a supervised background thread (the programs, tests, the launcher)."""
        return self._spawn("physics", self.run)

    def __enter__(self) -> SimServer:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- the physics loop --------------------------------------------------------------------
    def run(self) -> None:
        """Step physics in real time (x ``speed``) until ``stop()``."""
        dt = self.sim.dt_s
        speed = self.config.speed
        state_every = max(1, round(1.0 / (self.config.state_rate_hz * dt)))
        # Offer the cameras the state on joint-state ticks (or, with joint states rarer than
        # MAX_CAMERA_SNAPSHOT_PERIOD_S, that often): at each camera period the rig hands the last
        # frames on unchanged from here (about 0.1 ms) or wakes its feeder to have them rendered in
        # the renderer process.
        snapshot_every = max(1, round(MAX_CAMERA_SNAPSHOT_PERIOD_S / dt))
        camera_every = state_every if state_every <= snapshot_every else snapshot_every
        task_every = round(1.0 / (TASK_RATE_HZ * dt))
        idle_every = round(1.0 / (IDLE_RATE_HZ * dt))
        tick = 0
        wall0 = time.monotonic()
        sim_elapsed = 0.0
        stepped_s = 0.0  # sim time actually simulated (a dropped backlog is not)
        rtf_wall0, rtf_sim0 = wall0, 0.0
        self._publish_task()
        self._publish_blanket()
        while not self._stop.is_set():
            if self._reset_requested.is_set():
                self._reset_requested.clear()
                self._do_reset()
            for item in self.link.uplink.pop_due():
                self._apply(item)
            self._finish_pending_cut()
            wall_elapsed = time.monotonic() - wall0
            target = wall_elapsed * speed
            if target - sim_elapsed > MAX_CATCHUP_S * speed:
                log.warning("physics fell %.3f s behind: dropping the backlog", target - sim_elapsed)
                sim_elapsed = target - dt
            while sim_elapsed < target and not self._stop.is_set():
                self._tick()
                sim_elapsed += dt
                stepped_s += dt
                tick += 1
                if tick % state_every == 0:
                    self._publish_joint_states()
                if tick % camera_every == 0 and self._camera_rig is not None:
                    self._camera_rig.submit_state(self.sim.data.qpos, time.time(), self.sim.data.time)
                if tick % task_every == 0:
                    if self.task is not None and not self.task.finished:
                        self._publish_task()
                    if self.cuts.version != self._published_cuts_version:
                        self._publish_blanket()
                if tick % idle_every == 0:
                    self._publish_blanket()
                    if self.task is None or self.task.finished:
                        self._publish_task()
            now = time.monotonic()
            if now - rtf_wall0 >= 5.0:
                self.real_time_factor = (stepped_s - rtf_sim0) / (now - rtf_wall0)
                report = log.warning if self.real_time_factor < 0.98 * speed else log.debug
                report(
                    "real-time factor %.3f over the last %.0f s (asked %.3g)",
                    self.real_time_factor,
                    now - rtf_wall0,
                    speed,
                )
                rtf_wall0, rtf_sim0 = now, stepped_s
                self._report_overflow()
            next_due = wall0 + (sim_elapsed + dt) / speed
            self._stop.wait(max(0.0, next_due - time.monotonic()))

    def _report_overflow(self) -> None:
        """Say (log and event) when a full link queue dropped new messages since the last report."""
        for name, queue in (
            ("telemetry downlink", self.link.downlink),
            ("camera downlink", self.link.camera_downlink),
            ("uplink", self.link.uplink),
        ):
            dropped = queue.dropped_overflow - self._overflow_reported.get(name, 0)
            if dropped > 0:
                self._overflow_reported[name] = queue.dropped_overflow
                self.event(
                    "warning",
                    "link_overflow",
                    f"{name} full ({len(queue)} queued): dropped the {dropped} newest messages",
                )

    def _tick(self) -> None:
        self.sim.step()
        tip = self.sim.data.site_xpos[self.scene.tool_site]
        self.cuts.update(tip)
        if self.task is not None and self.task.state != self._last_task_state:
            self._on_task_transition()
        self._check_safety()

    def _check_safety(self) -> None:
        """Run the safety monitor; a stop fails the task and is an event."""
        message = self.safety.check()
        if message is None:
            return
        if self.task is not None and not self.task.finished:
            self.task.fail(f"safety stop: {message}")
        self.event("error", "safety_stop", message)

    # -- telecommands ------------------------------------------------------------------------
    @_contained("a telecommand callback")
    def _on_telecommand(self, sample: zenoh.Sample) -> None:
        """Zenoh callback: put the telecommand on the uplink (validation happens on arrival onboard)."""
        key = str(sample.key_expr)
        try:
            name = self.keys.tc_name(key)
        except ValueError:
            name = None  # the bare P/tc, or a wildcard put P/tc/** matched: answered (rejected) like the rest
        raw = sample.payload.to_bytes()
        payload = raw if len(raw) <= protocol.MAX_TELECOMMAND_BYTES else None
        self.link.send_up(_Uplinked(key, name, payload, len(raw)), size=len(payload or b""))

    def _apply(self, item: _Uplinked) -> None:
        """Answer one telecommand that reached the arm: exactly one ``accepted`` or ``rejected`` event
        (a cut start's comes when its planning ends). Nothing a payload holds escapes this method."""
        key = item.key
        label = protocol.shown(key) if item.name is None else f"tc/{protocol.shown(item.name)}"
        cmd = None
        try:
            if item.payload is None:
                raise Rejected(f"payload of {item.size} bytes exceeds the {protocol.MAX_TELECOMMAND_BYTES}-byte limit")
            cmd = protocol.parse_telecommand(
                item.name, item.payload, self.scene.joint_lower_rad, self.scene.joint_upper_rad, self.telecommands
            )
            label = cmd.label
            self.authority.check(cmd)
            message = self._execute(cmd)
            if message is None:
                return  # answered when the work it started finishes
        except Rejected as exc:
            seq = exc.seq if exc.seq is not None or cmd is None else cmd.seq
            self._answer("rejected", f"{label} rejected: {exc}", key, seq, cmd)
            return
        except Exception as exc:  # a bug of ours, not the sender's: reject, keep the loop running
            log.exception("%s: unexpected error while handling it", label)
            reason = f"internal error ({type(exc).__name__}), see the sim server log"
            self._answer("rejected", f"{label} rejected: {reason}", key, None if cmd is None else cmd.seq, cmd)
            return
        self._answer("accepted", message, key, cmd.seq, cmd)

    def _answer(self, code: str, message: str, key: str, seq: int | None, cmd: protocol.Telecommand | None) -> None:
        """Send a telecommand's ``accepted``/``rejected`` event; its ``ref`` names the command and its sender."""
        operator = None if cmd is None else cmd.operator
        if cmd is not None and code == "accepted":
            message = f"{message} (sent by {sender_label(operator)})"
        level = "info" if code == "accepted" else "error"
        self.event(level, code, message, ref=EventRef(key=key, seq=seq, operator=operator))

    @functools.singledispatchmethod
    def _execute(self, cmd: protocol.Telecommand) -> str | None:
        """Act on a valid telecommand; return the acceptance message (None: answered later) or raise ``Rejected``.

        One handler per command class, registered below; a parsed command no handler is registered
        for (a registry with more than this server handles) changes nothing and is rejected.
        """
        raise Rejected(f"unhandled telecommand {cmd.label} ({type(cmd).__name__}): this server does not handle it")

    @_execute.register
    def _execute_joints(self, cmd: protocol.JointsCommand) -> str | None:
        self._supersede_pending_cut(cmd)
        self._cancel_task("cancelled by tc/joints")
        self.sim.set_goal(cmd.position_rad)
        return f"tc/joints accepted: moving to {np.round(cmd.position_rad, 4).tolist()} rad"

    @_execute.register
    def _execute_stop(self, cmd: protocol.StopCommand) -> str | None:
        self._supersede_pending_cut(cmd)
        self._cancel_task("cancelled by tc/stop")
        self.sim.brake()
        return "tc/stop accepted: braking to a hold"

    @_execute.register
    def _execute_cut_abort(self, cmd: protocol.CutAbortCommand) -> str | None:
        if self._supersede_pending_cut(cmd):
            return "tc/cut abort accepted: the cut being planned was cancelled"
        if self.task is None or self.task.finished:
            raise Rejected("no cut is running")
        self.task.abort()
        return "tc/cut abort accepted: retracting"

    @_execute.register
    def _execute_cut_start(self, cmd: protocol.CutStartCommand) -> str | None:
        if self.task is not None and not self.task.finished:
            raise Rejected(f"a cut is already running (state {self.task.state}); abort it first")
        if self._pending_cut is not None:
            raise Rejected("another cut is being planned")
        # Planning takes a few tenths of a second: off the physics thread, answered when done.
        q_now = self.sim.q
        future = self._planner.submit(
            plan_cut, cmd.start_m, cmd.end_m, cmd.speed_mps, scene=self.scene, q_current=q_now
        )
        self._pending_cut = _PendingCut(cmd, future)
        return None

    def _finish_pending_cut(self) -> None:
        """On the physics thread: start the planned cut, or reject it, once its planning is done."""
        pending = self._pending_cut
        if pending is None or not pending.future.done():
            return
        self._pending_cut = None
        cmd = pending.cmd
        try:
            plan = pending.future.result()
            self.task = CutTask(plan, sim=self.sim)
        except CutInfeasible as exc:
            message = f"{cmd.label} rejected: cut infeasible, {exc}"
            self._answer("rejected", message, self.keys.tc(cmd.key), cmd.seq, cmd)
            return
        except Exception as exc:  # a planner bug: this cut is rejected, the arm holds what it was doing
            log.exception("%s: the cut planner failed", cmd.label)
            reason = f"internal error in the cut planner ({type(exc).__name__}), see the sim server log"
            self._answer("rejected", f"{cmd.label} rejected: {reason}", self.keys.tc(cmd.key), cmd.seq, cmd)
            return
        self.sim.start_motion(self.task)
        self._last_task_state = ""
        self._on_task_transition()
        message = f"{cmd.label} accepted: {plan.length_m:.3f} m at {plan.speed_mps:.3f} m/s"
        self._answer("accepted", message, self.keys.tc(cmd.key), cmd.seq, cmd)

    def _supersede_pending_cut(self, cmd: protocol.Telecommand) -> bool:
        """A command that supersedes the cut being planned rejects it, if any; True if there was one."""
        return self._drop_pending_cut(f"superseded by {cmd.label} before its planning finished")

    def _drop_pending_cut(self, reason: str) -> bool:
        """Reject the cut being planned, if any (its answer says ``reason``); True if there was one."""
        pending, self._pending_cut = self._pending_cut, None
        if pending is None:
            return False
        pending.future.cancel()
        cmd = pending.cmd
        self._answer("rejected", f"{cmd.label} rejected: {reason}", self.keys.tc(cmd.key), cmd.seq, cmd)
        return True

    def _cancel_task(self, reason: str) -> None:
        if self.task is not None and not self.task.finished:
            self.task.cancel(reason)
            self._on_task_transition()

    def _on_task_transition(self) -> None:
        state = self.task.state
        if state == self._last_task_state:
            return
        self._last_task_state = state
        self._publish_task()
        if state == "approach":
            self.event("info", "cut_started", "autonomous cut started: approach")
        elif state == "done":
            result = self.task.result()
            self.event("info", "cut_done", f"cut done: {self.task.message}", result=result)
        elif state == "aborted":
            self.event("warning", "cut_aborted", self.task.message)
        elif state == "failed":
            self.event("error", "cut_failed", self.task.message)

    # -- control plane -----------------------------------------------------------------------
    def _on_reset_put(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if key == self.keys.sim_reset:
            self._reset_requested.set()
        else:  # a wildcard put (P/**, P/sim/*) that matched: a reset must be asked for by name
            log.warning("ignored a put on %s: a reset is a put on %s", protocol.shown(key), self.keys.sim_reset)

    @_contained("a sim/link update")
    def _on_link_put(self, sample: zenoh.Sample) -> None:
        try:
            key = str(sample.key_expr)
            if key != self.keys.sim_link:  # a wildcard put that matched: link changes are asked for by name
                raise Rejected(f"a put on {protocol.shown(key)}: link updates are puts on {self.keys.sim_link}")
            update = protocol.parse_link_update(sample.payload.to_bytes())
        except Rejected as exc:
            log.warning("sim/link update rejected: %s", exc)
            ref = EventRef(key=self.keys.sim_link)
            self.event("error", "rejected", f"sim/link update rejected: {exc}", ref=ref)
            return
        settings = self.link.update(**update)
        log.info("link changed: %s", settings.to_json())

    @_contained("a sim/authority request")
    def _on_authority_query(self, query: zenoh.Query) -> None:
        """``P/sim/authority``: without a payload, who holds it; with one, claim or release."""
        key = self.keys.sim_authority
        if query.payload is None:
            query.reply(key, protocol.dumps(self._authority_state().to_json()))
            return
        try:
            request = protocol.parse_authority_request(query.payload.to_bytes())
        except Rejected as exc:
            query.reply(key, protocol.dumps(self._authority_reply(False, str(exc)).to_json()))
            return
        if request.action == "claim":
            granted, message = self.authority.claim(request.operator, request.force)
        else:
            granted, message = self.authority.release(request.operator)
        if granted:
            self.event("info", "authority", message, authority=self._authority_state())
        else:
            log.info("authority request refused: %s", message)
        query.reply(key, protocol.dumps(self._authority_reply(granted, message).to_json()))

    def _authority_state(self) -> AuthorityState:
        return AuthorityState.from_json(self.authority.to_json())

    def _authority_reply(self, granted: bool, message: str) -> AuthorityReply:
        return AuthorityReply.from_json(self.authority.to_json() | {"granted": granted, "message": message})

    def _do_reset(self) -> None:
        self._drop_pending_cut("the simulation was reset")
        dropped = self.link.clear()
        self.task = None
        self._last_task_state = "idle"
        self.sim.reset()
        self.cuts.reset()
        self.safety.reset()
        log.info("reset: arm home, blanket uncut, %d queued messages dropped", dropped)
        self.event("info", "reset", f"simulation reset: arm home, blanket uncut, {dropped} queued messages dropped")
        self._publish_task()
        self._publish_blanket()

    def link_json(self) -> dict:
        return self.link.settings.to_json()

    def info(self) -> dict:
        """The ``P/sim/info`` reply (``SimInfo``)."""
        c = self.config
        cameras = [
            CameraInfo(
                name=name,
                fovy_deg=self.scene.camera_fovy_deg(name),
                width_px=c.camera_width,
                height_px=c.camera_height,
                fps=c.camera_fps,
            )
            for name in self.scene.camera_ids
        ]
        joints = zip(JOINT_NAMES, self.scene.joint_lower_rad, self.scene.joint_upper_rad, strict=True)
        return SimInfo(
            version=protocol.PROTOCOL_VERSION,
            prefix=self.keys.prefix,
            joints=tuple(JointInfo(name=n, lower_rad=float(lo), upper_rad=float(hi)) for n, lo, hi in joints),
            dh=tuple(
                DHRow(theta_offset_rad=r.theta_offset_rad, d_m=r.d_m, a_m=r.a_m, alpha_rad=r.alpha_rad)
                for r in DH_TABLE
            ),
            cameras=tuple(cameras) if self.cameras_active else (),
            blanket=self.scene.blanket.to_json(),
            link=self.link.settings,
            authority=self._authority_state(),
            state_rate_hz=c.state_rate_hz,
            speed=c.speed,
            real_time_factor=self.real_time_factor,
            link_stats=self.link.stats(),
        ).to_json()

    # -- telemetry ---------------------------------------------------------------------------
    def _next_seq(self, key: str) -> int:
        seq = self._seq.get(key, 0)
        self._seq[key] = seq + 1
        return seq

    def _downlink_json(self, key: str, message: Telemetry) -> None:
        """Number, stamp and queue one telemetry message on the downlink."""
        # Events come from Zenoh callback threads too: numbering and queueing happen together.
        with self._tm_lock:
            message = dataclasses.replace(message, seq=self._next_seq(key), stamp=time.time())
            payload = protocol.dumps(message.to_json())
            self.link.send_down((key, payload, "application/json", None), size=len(payload))

    def _publish_joint_states(self) -> None:
        T = self.sim.world_T_tool()
        wxyz = np.empty(4)
        mujoco.mju_mat2Quat(wxyz, T[:3, :3].ravel())
        state = JointStates(
            sim_time_s=float(self.sim.data.time),
            joint_names=JOINT_NAMES,
            position_rad=tuple(self.sim.q.tolist()),
            velocity_rad_s=tuple(self.sim.qdot.tolist()),
            effort_nm=tuple(self.sim.effort.tolist()),
            target_rad=tuple(self.sim.goal.tolist()),
            tool=ToolPose(world_p_tool_m=tuple(T[:3, 3].tolist()), world_q_tool_wxyz=tuple(wxyz.tolist())),
        )
        self._downlink_json(self.keys.joint_states, state)

    def _publish_task(self) -> None:
        state = TaskStatus.idle() if self.task is None else self.task.telemetry()
        self._downlink_json(self.keys.task, state)

    def _publish_blanket(self) -> None:
        self._published_cuts_version = self.cuts.version
        self._downlink_json(self.keys.blanket, BlanketState(cuts_world_m=self.cuts.to_json()))

    def event(self, level: str, code: str, message: str, ref: EventRef | None = None, **fields) -> None:
        """Log an event and send it down on ``P/tm/events``; ``fields``: the code's own (``result``, ``authority``)."""
        log.log(EVENT_LOG_LEVELS[level], "event %s: %s", code, message)
        self._downlink_json(self.keys.events, Event(level=level, code=code, message=message, ref=ref, **fields))

    def _on_camera_frame(self, frame: CameraFrame) -> None:
        attachment = protocol.dumps(
            CameraAttachment(
                seq=frame.seq,
                stamp=frame.stamp,
                sim_time_s=frame.sim_time,
                width_px=frame.width,
                height_px=frame.height,
                unchanged=frame.unchanged,
                world_p_camera_m=frame.position,
                world_q_camera_wxyz=frame.wxyz,
                fovy_deg=frame.fovy_deg,
            ).to_json()
        )
        self.link.send_down(
            (self.keys.camera(frame.camera), frame.jpeg, "image/jpeg", attachment), size=len(frame.jpeg), camera=True
        )

    def _publish_loop(self, queue) -> None:
        encodings = {"application/json": zenoh.Encoding.APPLICATION_JSON, "image/jpeg": zenoh.Encoding.IMAGE_JPEG}
        publishers: dict[str, zenoh.Publisher] = {}
        session = self._session
        try:
            while not self._stop.is_set():
                for key, payload, encoding, attachment in queue.wait_due(0.2):
                    pub = publishers.get(key)
                    if pub is None:
                        # Camera frames may be dropped under congestion (the next one follows); joint
                        # states, events, task and blanket telemetry block this thread instead (never physics).
                        congestion = (
                            zenoh.CongestionControl.DROP if encoding == "image/jpeg" else zenoh.CongestionControl.BLOCK
                        )
                        pub = publishers[key] = session.declare_publisher(
                            key, encoding=encodings[encoding], congestion_control=congestion
                        )
                    pub.put(payload, attachment=attachment)
        finally:
            for pub in publishers.values():
                pub.undeclare()
