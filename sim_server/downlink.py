"""The sim's side of the downlink: each telemetry message numbered per key, stamped and queued on the
latency link, and the publishers that put on Zenoh what the link releases."""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import NamedTuple

import mujoco
import numpy as np
import zenoh

from era_common.kinematics import JOINT_NAMES
from era_common.wire import (
    BlanketState,
    CameraAttachment,
    ClientPose,
    Event,
    EventRef,
    JointStates,
    Keys,
    TaskStatus,
    Telemetry,
    ToolPose,
    ToolState,
    Wrench,
    dumps,
)
from sim_server.arm import ArmSimulation
from sim_server.blanket import BlanketCuts
from sim_server.cameras import CameraFrame
from sim_server.cut import CutTask
from sim_server.flaps import BlanketFlaps
from sim_server.holder import HolderArm
from sim_server.link import DelayQueue, LatencyLink
from sim_server.tool_interface import ToolInterface
from sim_server.wrist_sensor import WristSensor

log = logging.getLogger("era.sim")

EVENT_LOG_LEVELS = {"info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}
#: ``P/tm/blanket`` is sent again (at the task rate, 10 Hz) once a flap has turned this far (deg).
FLAP_ANGLE_STEP_DEG = 0.5
ENCODINGS = {"application/json": zenoh.Encoding.APPLICATION_JSON, "image/jpeg": zenoh.Encoding.IMAGE_JPEG}


class Downlink:
    """Telemetry (JSON) and camera frames (JPEG) on their way down, through ``link``.

    Every JSON message gets the next ``seq`` of its key (from 0) and its ``stamp`` (Unix time, s) as
    it is queued; numbering and queueing happen together under one lock, because events come from
    Zenoh callback threads too.
    """

    def __init__(self, keys: Keys, link: LatencyLink):
        self.keys = keys
        self.link = link
        self._seq: dict[str, int] = {}
        self._lock = threading.Lock()
        self._published_cuts_version = -1
        self._published_flaps: tuple = (None, ())
        self._published_tool_version = -1
        self._published_grapple: tuple[int, str | None] | None = None  # (holder.version, approach phase) sent last

    def _numbered(self, key: str, message: Telemetry) -> bytes:
        """``message`` with the next ``seq`` of ``key`` and a stamp, encoded; call with the lock held."""
        seq = self._seq.get(key, 0)
        self._seq[key] = seq + 1
        return dumps(dataclasses.replace(message, seq=seq, stamp=time.time()).to_json())

    def send(self, key: str, message: Telemetry) -> None:
        """Number, stamp and queue one telemetry message on the downlink."""
        with self._lock:
            payload = self._numbered(key, message)
            self.link.send_down((key, payload, "application/json", None), size=len(payload))

    def send_at_once(self, session: zenoh.Session, key: str, message: Telemetry) -> None:
        """Number, stamp and put one message on Zenoh now, past the link (the ``server_failed`` event)."""
        with self._lock:
            payload = self._numbered(key, message)
        session.put(key, payload, encoding=zenoh.Encoding.APPLICATION_JSON)

    def event(self, level: str, code: str, message: str, ref: EventRef | None = None, **fields) -> None:
        """Log an event and send it down on ``P/tm/events``; ``fields``: the code's own (``result``, ``authority``)."""
        log.log(EVENT_LOG_LEVELS[level], "event %s: %s", code, message)
        self.send(self.keys.events, Event(level=level, code=code, message=message, ref=ref, **fields))

    def joint_states(self, sim: ArmSimulation) -> None:
        """Send the arm's joint states, tool pose and the client satellite's pose now."""
        arm = _ArmReading(JOINT_NAMES, sim.q, sim.qdot, sim.effort, sim.goal, sim.world_T_tool())
        self.send(self.keys.joint_states, _joint_states(sim, arm))

    def holder_joint_states(self, sim: ArmSimulation) -> None:
        """Send the second arm's joint states (``P/arm/holder/tm/joint_states``): the same message as the first
        arm's, its ``tool`` the grapple probe's tip, its ``client`` the client satellite's pose."""
        holder = sim.holder
        arm = _ArmReading(
            holder.ids.spec.joint_names, holder.q, holder.qdot, holder.effort, holder.goal, holder.world_T_tip()
        )
        self.send(holder.ids.spec.keys(self.keys.prefix).joint_states, _joint_states(sim, arm))

    def wrench(self, sensor: WristSensor) -> None:
        """Send the wrist sensor's latest measured wrench now (``P/tm/wrench``)."""
        self.send(self.keys.tm(Wrench.kind), sensor.telemetry())

    def task(self, task: CutTask | None) -> None:
        """Send the task status (idle without a task)."""
        self.send(self.keys.task, TaskStatus.idle() if task is None else task.telemetry())

    def blanket(self, cuts: BlanketCuts, flaps: BlanketFlaps | None = None) -> None:
        """Send the cuts in the blanket and the flaps they freed."""
        self._published_cuts_version = cuts.version
        states = [] if flaps is None else flaps.telemetry()
        self._published_flaps = (None, ()) if flaps is None else (flaps.version, flaps.angles_deg())
        self.send(self.keys.blanket, BlanketState(cuts_world_m=cuts.to_json(), flaps=states))

    def tool(self, tools: ToolInterface) -> None:
        """Send the tool in hand and the slots (``P/tm/tool``)."""
        self._published_tool_version = tools.version
        self.send(self.keys.tm(ToolState.kind), tools.telemetry())

    def tool_changed(self, tools: ToolInterface) -> bool:
        """Whether the tools changed (a capture, a stow, a reset, a refusal) since they were last sent."""
        return tools.version != self._published_tool_version

    def grapple(self, holder: HolderArm, approach: str | None) -> None:
        """Send the holder's grapple state (``P/arm/holder/tm/grapple``); ``approach``: the onboard approach's phase
        while it runs (``ArmCommands.approach_phase``), else None."""
        self._published_grapple = (holder.version, approach)
        self.send(holder.ids.spec.keys(self.keys.prefix).grapple_state, holder.telemetry(approach))

    def grapple_changed(self, holder: HolderArm, approach: str | None) -> bool:
        """Whether the grapple changed (a capture, a release, a refusal, a reset: ``HolderArm.version``) or the
        approach's phase did since the state was last sent."""
        return self._published_grapple != (holder.version, approach)

    def blanket_changed(self, cuts: BlanketCuts, flaps: BlanketFlaps | None = None) -> bool:
        """Whether the blanket was cut further, a flap formed or turned by ``FLAP_ANGLE_STEP_DEG`` since it
        was last sent."""
        if cuts.version != self._published_cuts_version:
            return True
        if flaps is None:
            return False
        version, angles = self._published_flaps
        now = flaps.angles_deg()
        return version != flaps.version or any(
            abs(a - b) >= FLAP_ANGLE_STEP_DEG for a, b in zip(now, angles, strict=False)
        )

    def camera_frame(self, frame: CameraFrame) -> None:
        """Queue one camera frame on the camera downlink (the camera rig's callback)."""
        attachment = dumps(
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


def publish_released(queue: DelayQueue, session: zenoh.Session, stop: threading.Event) -> None:
    """Put on Zenoh what ``queue`` releases until ``stop`` is set (a publisher thread's body).

    Camera frames may be dropped under congestion (the next one follows); joint states, events, task
    and blanket telemetry block this thread instead (never physics).
    """
    publishers: dict[str, zenoh.Publisher] = {}
    try:
        while not stop.is_set():
            for key, payload, encoding, attachment in queue.wait_due(0.2):
                pub = publishers.get(key)
                if pub is None:
                    congestion = (
                        zenoh.CongestionControl.DROP if encoding == "image/jpeg" else zenoh.CongestionControl.BLOCK
                    )
                    pub = publishers[key] = session.declare_publisher(
                        key, encoding=ENCODINGS[encoding], congestion_control=congestion
                    )
                pub.put(payload, attachment=attachment)
    finally:
        for pub in publishers.values():
            pub.undeclare()


class _ArmReading(NamedTuple):
    """One arm's joints now (rad, rad/s, N·m, the goal in rad) and its end's pose (4x4, world frame)."""

    joint_names: tuple[str, ...]
    q: np.ndarray
    qdot: np.ndarray
    effort: np.ndarray
    goal: np.ndarray
    world_T_end: np.ndarray


def _joint_states(sim: ArmSimulation, arm: _ArmReading) -> JointStates:
    """The joint-states message of ``arm``, at the sim's time, with the client satellite's pose."""
    T = arm.world_T_end
    client_p, client_q = sim.client.pose(sim.data)
    wxyz = np.empty(4)
    mujoco.mju_mat2Quat(wxyz, T[:3, :3].ravel())
    return JointStates(
        sim_time_s=float(sim.data.time),
        joint_names=tuple(arm.joint_names),
        position_rad=tuple(arm.q.tolist()),
        velocity_rad_s=tuple(arm.qdot.tolist()),
        effort_nm=tuple(arm.effort.tolist()),
        target_rad=tuple(arm.goal.tolist()),
        tool=ToolPose(world_p_tool_m=tuple(T[:3, 3].tolist()), world_q_tool_wxyz=tuple(wxyz.tolist())),
        client=ClientPose(world_p_client_m=tuple(client_p.tolist()), world_q_client_wxyz=tuple(client_q.tolist())),
    )
