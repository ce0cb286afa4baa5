"""The space segment as a program: the arm simulation behind the latency link, on Zenoh.

``SimServer`` composes its parts and runs them:
    * ``sim_server.uplink``: telecommands from Zenoh onto the uplink, applied as it releases them and
      answered (``sim_server.answers``), each by its executor (``sim_server.dispatch``);
    * ``sim_server.downlink``: telemetry numbered per key and queued on the downlink, and its publishers;
    * ``sim_server.control_plane``: ``P/sim/**`` (reset, link, authority, info), not delayed;
    * ``sim_server.task_slot``: the cut task that runs, and the telemetry and events of its changes.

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

import logging
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from era_common.cli import ShutdownSteps
from era_common.kinematics import JOINT_NAMES
from era_common.model import SceneModel
from era_common.wire import Event, EventRef, Keys, TelecommandRegistry
from sim_server.answers import Answers
from sim_server.arm import ArmSimulation
from sim_server.authority import ArmAuthorities
from sim_server.blanket import BlanketCuts
from sim_server.blanket_features import check_on, describe
from sim_server.cameras import CameraFrame, CameraRig
from sim_server.config import ServerConfig
from sim_server.control_plane import ControlPlane
from sim_server.cut import CutTask
from sim_server.dispatch import CommandDispatcher
from sim_server.downlink import Downlink, publish_released
from sim_server.holder_commands import ArmCommands
from sim_server.link import LatencyLink
from sim_server.safety import SafetyMonitor
from sim_server.task_slot import TaskSlot
from sim_server.uplink import CommandUplink
from sim_server.wrist_sensor import WristSensor

log = logging.getLogger("era.sim")

TASK_RATE_HZ = 10.0  # task telemetry while a task runs (contract: >= 5 Hz)
IDLE_RATE_HZ = 1.0  # task and blanket telemetry otherwise
MAX_CATCHUP_S = 0.25  # beyond this lag the loop drops the backlog instead of racing
#: The longest time between two offers of the state to the cameras (s): a frame shows state at most
#: this old. Offers fall on joint-state ticks whenever those come this often (50 Hz: every 20 ms), so
#: every rendered frame's ``sim_time`` is that of a joint state sent: a ground tool pairs the two exactly.
MAX_CAMERA_SNAPSHOT_PERIOD_S = 0.02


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
        for feature in self.config.blanket_features:
            check_on(feature, self.scene.blanket)
        self.sim = ArmSimulation(
            self.scene,
            joint_offset_rad=self.config.joint_offset_rad,
            blanket_material=self.config.blanket_material,
            blanket_features=self.config.blanket_features,
            tool_misalign=self.config.tool_misalign,
        )
        wrench = self.config.wrench
        #: The wrist force/torque sensor (None when ``config.wrench`` is None).
        self.wrist = None if wrench is None else WristSensor(self.scene, self.sim.data, wrench, seed=self.config.seed)
        self.safety = SafetyMonitor(self.scene, self.sim, wrench)
        self.link = LatencyLink(self.config.link, seed=self.config.seed)
        self.cuts = BlanketCuts(self.scene.blanket)
        #: Command authority per arm (``era_common.arms``); ``authority`` is the first arm's, as always.
        self.authorities = ArmAuthorities(tuple(self.scene.arms))
        self.authority = self.authorities.first
        self.cameras_active = False
        self.real_time_factor = 0.0
        self._downlink = Downlink(self.keys, self.link)
        self._tasks = TaskSlot(self._downlink)
        answers = Answers(self.keys, self._downlink.event)
        monitor = None if self.wrist is None else self.config.cut_monitor
        self._dispatcher = CommandDispatcher(
            self.scene,
            self.sim,
            self._tasks,
            answers,
            self._downlink,
            self.wrist,
            monitor,
            self.authority,
            self.config.lost_ground_s,
            cuts=self.cuts,
        )
        #: The other arms' telecommands (``P/arm/<arm>/tc/<name>``): None in a scene with the first arm alone.
        self._arm_commands = (
            None
            if self.sim.holder is None
            else ArmCommands(self.keys, self.sim, self.authorities, self._tasks, answers, self._downlink.event)
        )
        self._uplink = CommandUplink(
            self.keys, self.link, self.scene, self.authority, self._dispatcher, answers, arms=self._arm_commands
        )
        self._control = ControlPlane(
            self.config,
            self.keys,
            self.scene,
            self.link,
            self.authorities,
            self._downlink.event,
            cameras_active=lambda: self.cameras_active,
            render_info=lambda: None if self._camera_rig is None else self._camera_rig.render_info,
            real_time_factor=lambda: self.real_time_factor,
            tool_in_hand=lambda: self.sim.tools.in_hand,
        )
        self._fail_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._session: zenoh.Session | None = None
        self._declared: list = []
        self._camera_rig: CameraRig | None = None
        self._overflow_reported: dict[str, int] = {}

    # -- what other programs and tests read --------------------------------------------------
    @property
    def session(self) -> zenoh.Session:
        """The server's open Zenoh session (after ``start()``); ``era-teleop``'s console shares it."""
        if self._session is None:
            raise RuntimeError("the sim server is not started")
        return self._session

    @property
    def camera_rig(self) -> CameraRig | None:
        """The camera rig, once it started rendering (after ``start()``); None without cameras."""
        return self._camera_rig

    @property
    def task(self) -> CutTask | None:
        """The task (a cut, a tool change) the arm runs or ran last (None: none since the start or the last reset)."""
        return self._tasks.task

    @property
    def telecommands(self) -> TelecommandRegistry:
        """The telecommands this server parses (a test may give it a copy with more)."""
        return self._uplink.telecommands

    @telecommands.setter
    def telecommands(self, registry: TelecommandRegistry) -> None:
        self._uplink.telecommands = registry

    def info(self) -> dict:
        """The ``P/sim/info`` reply (``SimInfo``)."""
        return self._control.info()

    def link_json(self) -> dict:
        """The ``P/sim/link`` reply: the link's settings."""
        return self._control.link_json()

    def event(self, level: str, code: str, message: str, ref: EventRef | None = None, **fields) -> None:
        """Log an event and send it down on ``P/tm/events``; ``fields``: the code's own (``result``, ``authority``)."""
        self._downlink.event(level, code, message, ref, **fields)

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        """Open the Zenoh session, declare every key, start publishers and cameras."""
        self._session = self.config.zenoh.open()
        self._declared += self._uplink.declare(self._session)
        self._declared += self._control.declare(self._session)
        for queue, name in ((self.link.downlink, "downlink"), (self.link.camera_downlink, "camera-downlink")):
            self._spawn(name, publish_released, queue, self._session, self._stop)
        if self.config.cameras:
            self._start_cameras()
        log.info(
            "sim server up: prefix '%s', zenoh %s listen=%s connect=%s, link up %.3f s down %.3f s",
            self.keys.prefix,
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
        if self.config.blanket_features:
            shown = "; ".join(describe(f) for f in self.config.blanket_features)
            log.warning("blanket features onboard (the ground does not know): %s", shown)
        if self.config.tool_misalign is not None:
            m = self.config.tool_misalign
            log.warning(
                "model error on purpose: the tool box's slots %.1f mm and %.2f° off (seed %d; unknown to the ground)",
                m.offset_m * 1e3,
                np.degrees(m.angle_rad),
                m.seed,
            )

    def _start_cameras(self) -> None:
        c = self.config
        rig = CameraRig(
            self.scene,
            self._on_camera_frame,
            c.camera_fps,
            c.camera_width,
            c.camera_height,
            render=c.camera_render,
            polylines=self.cuts.polylines,
            on_failure=self._on_camera_failure,
            cuts_version=lambda: (self.cuts.version, self.sim.flaps.version),
            flaps=lambda: self.sim.flaps.formed,
            in_hand=lambda: self.sim.tools.in_hand,  # the inspector's camera only while it is held
        )
        if rig.start():
            self._camera_rig = rig
            self.cameras_active = True
            log.info("cameras %s at %g fps, %dx%d", ", ".join(rig.names), c.camera_fps, c.camera_width, c.camera_height)
            log.info("cameras rendered by %s", rig.render_info.describe())
        else:
            # rig.error names MUJOCO_GL and EGL's packages where they could be the cause
            log.warning("cameras unavailable, running without them: %s", rig.error)
            self.event("warning", "camera_unavailable", f"camera rendering unavailable: {rig.error}")

    def _on_camera_frame(self, frame: CameraFrame) -> None:
        """The camera rig's frame callback (looked up when the cameras start: a benchmark wraps it)."""
        self._downlink.camera_frame(frame)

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
        with self._fail_lock:
            if self.fatal_error is not None:
                return
            self.fatal_error = f"the {thread} thread ended: {reason}"
        log.critical("%s; the sim server stops", self.fatal_error, exc_info=exc)
        event = Event(level="error", code="server_failed", message=f"{self.fatal_error}; the sim server stops")
        try:
            self._downlink.send_at_once(self._session, self.keys.events, event)
        except Exception:
            log.exception("could not send the server_failed event")
        if self.on_fatal is not None:
            self.on_fatal()

    def stop(self) -> None:
        """Stop every thread and close the session (idempotent).

        Every thread is told first and joined after, so they wind down together: the camera's
        frame in progress (the slowest, a render) overlaps physics and the publishers ending.
        """
        steps = ShutdownSteps("sim", log)
        self._stop.set()
        with steps("dispatcher"):
            self._dispatcher.shutdown()
        for queue in (self.link.downlink, self.link.camera_downlink):
            queue.wake()
        if self._camera_rig is not None:
            with steps("cameras"):
                self._camera_rig.stop()
        with steps("threads"):
            deadline_s = time.monotonic() + 1.0
            for t in self._threads:
                if t is not threading.current_thread():
                    t.join(timeout=max(0.0, deadline_s - time.monotonic()))
        with steps("session"):
            for handle in self._declared:
                handle.undeclare()
            self._declared.clear()
            if self._session is not None:
                self._session.close()
                self._session = None
        steps.done()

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
        wrench_every = 0 if self.wrist is None else max(1, round(1.0 / (self.config.wrench.rate_hz * dt)))
        task_every = round(1.0 / (TASK_RATE_HZ * dt))
        idle_every = round(1.0 / (IDLE_RATE_HZ * dt))
        tick = 0
        wall0 = time.monotonic()
        sim_elapsed = 0.0
        stepped_s = 0.0  # sim time actually simulated (a dropped backlog is not)
        rtf_wall0, rtf_sim0 = wall0, 0.0
        self._tasks.publish()
        self._downlink.blanket(self.cuts, self.sim.flaps)
        self._downlink.tool(self.sim.tools)
        self._grapple_state(always=True)
        while not self._stop.is_set():
            if self._control.take_reset_request():
                self._reset()
            self._uplink.apply_released()
            self._dispatcher.finish_pending()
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
                    self._downlink.joint_states(self.sim)
                    if self.sim.holder is not None:
                        self._downlink.holder_joint_states(self.sim)
                if wrench_every and tick % wrench_every == 0:
                    self._downlink.wrench(self.wrist)
                if tick % camera_every == 0 and self._camera_rig is not None:
                    self._camera_rig.submit_state(self.sim.data.qpos, time.time(), self.sim.data.time)
                if tick % task_every == 0:
                    if self._tasks.running:
                        self._tasks.publish()
                    self._form_flaps()
                    if self._downlink.blanket_changed(self.cuts, self.sim.flaps):
                        self._downlink.blanket(self.cuts, self.sim.flaps)
                    if self._downlink.tool_changed(self.sim.tools):
                        self._downlink.tool(self.sim.tools)
                    self._grapple_state()
                if tick % idle_every == 0:
                    self._downlink.blanket(self.cuts, self.sim.flaps)
                    self._downlink.tool(self.sim.tools)
                    self._grapple_state(always=True)
                    if not self._tasks.running:
                        self._tasks.publish()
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
        self.cuts.update(self.sim.tip_in_blanket())  # in the blanket's own frame: the client moves
        if self.wrist is not None:
            self.wrist.read()
        self._tasks.report()
        if self._arm_commands is not None:
            self._arm_commands.tick()
        self._check_safety()

    def _grapple_state(self, always: bool = False) -> None:
        """Send the holder's grapple state (``P/arm/holder/tm/grapple``) when it changed (``Downlink.grapple_changed``)
        or ``always`` (the 1 Hz one); nothing in a scene without the holder."""
        if self._arm_commands is None:
            return
        holder, phase = self.sim.holder, self._arm_commands.approach_phase
        if always or self._downlink.grapple_changed(holder, phase):
            self._downlink.grapple(holder, phase)

    def _form_flaps(self) -> None:
        """Flaps the cuts freed since the last look (once a cut has ended): placed, and each an event."""
        for flap in self.sim.flaps.update(self.cuts):
            (u0, v0), (u1, v1) = flap.edge
            self.event(
                "info",
                "flap_formed",
                f"flap {flap.id} cut free: {flap.length_m:.3f} x {flap.width_m:.3f} m, its free edge "
                f"[[{u0:.3f}, {v0:.3f}], [{u1:.3f}, {v1:.3f}]] (blanket u, v)",
            )

    def _check_safety(self) -> None:
        """Run the safety monitor (contacts, then the measured wrench); a stop fails the task and is an
        event, carrying the wrench measured on that tick when the sensor is on."""
        message = self.safety.check()
        if message is None and self.wrist is not None:
            message = self.safety.check_wrench(self.wrist.force_n, self.wrist.torque_nm)
        if message is None:
            return
        self._dispatcher.procedure.on_safety_stop(message)
        self._tasks.fail(f"safety stop: {message}")
        wrench = {} if self.wrist is None else {"wrench": self.wrist.reading()}
        self.event("error", "safety_stop", message, **wrench)

    def _reset(self) -> None:
        """``P/sim/reset``, on the physics thread: arm home, blanket uncut, no task, the link's queues empty."""
        self._dispatcher.drop_pending("the simulation was reset")
        self._dispatcher.procedure.on_reset()
        if self._arm_commands is not None:
            self._arm_commands.on_reset()
        dropped = self.link.clear()
        self._tasks.clear()
        self.sim.reset()
        self.cuts.reset()
        self.safety.reset()
        log.info("reset: arm home, blanket uncut, %d queued messages dropped", dropped)
        holder = "" if self.sim.holder is None else "the holder home, its grapple released, "
        self.event(
            "info",
            "reset",
            f"simulation reset: arm home, every tool in its slot but the cutter, in hand, blanket uncut, no flaps, "
            f"{holder}{dropped} queued messages dropped",
        )
        self._tasks.publish()
        self._downlink.blanket(self.cuts, self.sim.flaps)
        self._downlink.tool(self.sim.tools)
        self._grapple_state(always=True)
