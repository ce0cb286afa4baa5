"""``P/sim/**``, the simulator's control plane, answered at once (never through the latency link): reset
requests, link changes and settings, command authority, and the ``P/sim/info`` description."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
import zenoh

from era_common.kinematics import DH_TABLE, JOINT_NAMES
from era_common.model import WRIST_SITE, SceneModel
from era_common.tools import TOOLS
from era_common.wire import (
    PROTOCOL_VERSION,
    ArmBase,
    ArmInfo,
    AuthorityReply,
    AuthorityState,
    CameraInfo,
    ClientInfo,
    DHRow,
    EventRef,
    GrappleInfo,
    JointInfo,
    Keys,
    Rejected,
    RenderInfo,
    SimInfo,
    ToolInfo,
    WrenchInfo,
    dumps,
    parse_authority_request,
    parse_link_update,
)
from era_common.wire.validate import shown
from sim_server.authority import ArmAuthorities
from sim_server.config import ServerConfig
from sim_server.link import LatencyLink
from sim_server.zenoh_callbacks import contained

log = logging.getLogger("era.sim")


@dataclass(eq=False)
class ControlPlane:
    """Declares and answers ``P/sim/reset``, ``P/sim/link``, ``P/sim/authority`` and ``P/sim/info``.

    A reset is only recorded here (``take_reset_request``): the physics thread carries it out.

    Attributes:
        config: the server's settings (``P/sim/info`` reports the cameras', the rate and the speed).
        keys: the key space.
        scene: the scene model (joint limits, cameras, blanket).
        link: the latency link (its settings are read and changed here).
        authority: who may command each arm (claimed and released here, per arm: the request's ``arm``).
        event: ``Downlink.event``, for the events of link rejections and authority changes.
        cameras_active: whether the cameras render now (``P/sim/info`` lists them only then).
        render_info: how their renderer renders (``P/sim/info`` ``render``, while they render), or None.
        real_time_factor: the physics loop's last measured real-time factor.
    """

    config: ServerConfig
    keys: Keys
    scene: SceneModel
    link: LatencyLink
    authority: ArmAuthorities
    event: Callable[..., None]
    cameras_active: Callable[[], bool]
    render_info: Callable[[], RenderInfo | None]
    real_time_factor: Callable[[], float]
    #: The tool on the flange now, or None (``P/sim/info`` ``tool_in_hand``).
    tool_in_hand: Callable[[], str | None] = lambda: None
    _reset_requested: threading.Event = field(default_factory=threading.Event, init=False, repr=False)

    def declare(self, session: zenoh.Session) -> list:
        """Declare the control plane's subscribers and queryables; return the handles to undeclare."""
        k = self.keys
        return [
            session.declare_subscriber(k.sim_link, self._on_link_put),
            session.declare_subscriber(k.sim_reset, self._on_reset_put),
            session.declare_queryable(k.sim_info, lambda q: q.reply(k.sim_info, dumps(self.info()))),
            session.declare_queryable(k.sim_link, lambda q: q.reply(k.sim_link, dumps(self.link_json()))),
            session.declare_queryable(k.sim_authority, self._on_authority_query),
        ]

    # -- reset -------------------------------------------------------------------------------
    def take_reset_request(self) -> bool:
        """Whether a reset was asked for since the last call (which then clears the request)."""
        if not self._reset_requested.is_set():
            return False
        self._reset_requested.clear()
        return True

    def _on_reset_put(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if key == self.keys.sim_reset:
            self._reset_requested.set()
        else:  # a wildcard put (P/**, P/sim/*) that matched: a reset must be asked for by name
            log.warning("ignored a put on %s: a reset is a put on %s", shown(key), self.keys.sim_reset)

    # -- link --------------------------------------------------------------------------------
    def link_json(self) -> dict:
        """The ``P/sim/link`` reply: the link's settings."""
        return self.link.settings.to_json()

    @contained("a sim/link update")
    def _on_link_put(self, sample: zenoh.Sample) -> None:
        try:
            key = str(sample.key_expr)
            if key != self.keys.sim_link:  # a wildcard put that matched: link changes are asked for by name
                raise Rejected(f"a put on {shown(key)}: link updates are puts on {self.keys.sim_link}")
            update = parse_link_update(sample.payload.to_bytes())
        except Rejected as exc:
            log.warning("sim/link update rejected: %s", exc)
            ref = EventRef(key=self.keys.sim_link)
            self.event("error", "rejected", f"sim/link update rejected: {exc}", ref=ref)
            return
        settings = self.link.update(**update)
        log.info("link changed: %s", settings.to_json())

    # -- authority ---------------------------------------------------------------------------
    @contained("a sim/authority request")
    def _on_authority_query(self, query: zenoh.Query) -> None:
        """``P/sim/authority``: without a payload, who holds it; with one, claim or release."""
        key = self.keys.sim_authority
        if query.payload is None:
            query.reply(key, dumps(self._authority_state().to_json()))
            return
        try:
            request = parse_authority_request(query.payload.to_bytes())
        except Rejected as exc:
            query.reply(key, dumps(self._authority_reply(False, str(exc)).to_json()))
            return
        try:
            authority = self.authority.of(request.arm)
        except Rejected as exc:
            query.reply(key, dumps(self._authority_reply(False, str(exc)).to_json()))
            return
        if request.action == "claim":
            granted, message = authority.claim(request.operator, request.force)
        else:
            granted, message = authority.release(request.operator)
        if granted:
            self.event("info", "authority", message, authority=self._authority_state())
        else:
            log.info("authority request refused: %s", message)
        query.reply(key, dumps(self._authority_reply(granted, message).to_json()))

    def _authority_state(self) -> AuthorityState:
        return AuthorityState.from_json(self.authority.to_json())

    def _authority_reply(self, granted: bool, message: str) -> AuthorityReply:
        return AuthorityReply.from_json(self.authority.to_json() | {"granted": granted, "message": message})

    # -- info --------------------------------------------------------------------------------
    def info(self) -> dict:
        """The ``P/sim/info`` reply (``SimInfo``)."""
        c, scene = self.config, self.scene
        cameras = [
            CameraInfo(
                name=name,
                fovy_deg=scene.camera_fovy_deg(name),
                width_px=c.camera_width,
                height_px=c.camera_height,
                fps=c.camera_fps,
                tool=scene.camera_tool(name),
            )
            for name in scene.camera_ids
        ]
        joints = zip(JOINT_NAMES, scene.joint_lower_rad, scene.joint_upper_rad, strict=True)
        return SimInfo(
            version=PROTOCOL_VERSION,
            prefix=self.keys.prefix,
            joints=tuple(JointInfo(name=n, lower_rad=float(lo), upper_rad=float(hi)) for n, lo, hi in joints),
            dh=tuple(
                DHRow(theta_offset_rad=r.theta_offset_rad, d_m=r.d_m, a_m=r.a_m, alpha_rad=r.alpha_rad)
                for r in DH_TABLE
            ),
            cameras=tuple(cameras) if self.cameras_active() else (),
            blanket=scene.blanket.to_json(),
            link=self.link.settings,
            authority=self._authority_state(),
            state_rate_hz=c.state_rate_hz,
            speed=c.speed,
            real_time_factor=self.real_time_factor(),
            link_stats=self.link.stats(),
            render=self.render_info() if self.cameras_active() else None,
            wrench=self._wrench_info(),
            tools=tuple(
                ToolInfo(name=t.name, slot=t.slot, mass_kg=t.mass_kg, capabilities=t.capabilities) for t in TOOLS
            ),
            tool_in_hand=self.tool_in_hand(),
            client=self._client_info(),
            arms=self._arms_info(),
        ).to_json()

    def _arms_info(self) -> tuple[ArmInfo, ...]:
        """``P/sim/info`` ``arms``: every arm the scene has, from the registry (``era_common.arms``)."""
        found = []
        for ids in self.scene.arms.values():
            spec = ids.spec
            keys = spec.keys(self.keys.prefix)
            joints = zip(spec.joint_names, ids.joint_lower_rad, ids.joint_upper_rad, strict=True)
            names = ["joints", "stop"] + (["grapple"] if spec.grapple is not None else [])
            grapple = None
            if spec.grapple is not None:
                g = spec.grapple
                grapple = GrappleInfo(
                    length_m=g.length_m,
                    fixture_position_m=g.fixture_world_m,
                    fixture_wxyz=g.fixture_world_wxyz,
                    envelope_m=g.envelope_m,
                    envelope_deg=g.envelope_deg,
                )
            found.append(
                ArmInfo(
                    name=spec.name,
                    joints=tuple(JointInfo(name=n, lower_rad=float(lo), upper_rad=float(hi)) for n, lo, hi in joints),
                    base=ArmBase(position_m=spec.base_position_m, wxyz=spec.base_wxyz),
                    cameras=spec.cameras,
                    tools=spec.tools,
                    end_effector=spec.end_effector,
                    keys={"joint_states": keys.joint_states}
                    | ({"grapple_state": keys.grapple_state} if spec.grapple is not None else {})
                    | {n: keys.tc(n) for n in names},
                    grapple=grapple,
                )
            )
        return tuple(found)

    def _client_info(self) -> ClientInfo:
        """``P/sim/info`` ``client``: the client satellite at rest, its mass and docking latch."""
        client = self.scene.client
        wxyz = np.empty(4)
        mujoco.mju_mat2Quat(wxyz, client.world_T_client_rest[:3, :3].ravel())
        return ClientInfo(
            world_p_client_m=tuple(client.world_T_client_rest[:3, 3].tolist()),
            world_q_client_wxyz=tuple(wxyz.tolist()),
            mass_kg=client.mass_kg,
            dock_stiffness=tuple(client.stiffness.tolist()),
            dock_damping=tuple(client.damping.tolist()),
        )

    def _wrench_info(self) -> WrenchInfo | None:
        """``P/sim/info`` ``wrench``: the wrist sensor's frame and settings (None when it is off)."""
        w = self.config.wrench
        if w is None:
            return None
        return WrenchInfo(frame=WRIST_SITE, **w.to_json())
