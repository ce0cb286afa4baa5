"""The control plane (``P/sim/**``): what a get or put there holds, and how either side checks it.

The sim server answers ``P/sim/info`` with a ``SimInfo``, ``P/sim/authority`` with an
``AuthorityState`` or ``AuthorityReply`` and ``P/sim/link`` with the ``LinkSettings``; it checks the
requests with ``parse_authority_request`` and ``parse_link_update`` (raising ``Rejected``). A reader
checks a reply with ``read_reply(SimInfo, payload)`` (raising ``BadReply``): the one validator
(``era_common.wire.validate``) against the reply's type, and the link's ranges.
"""

from __future__ import annotations

import typing
from dataclasses import dataclass, fields
from typing import Annotated, Any, Literal, TypeVar

from era_common.kinematics import N_JOINTS
from era_common.link_settings import LinkSettings
from era_common.render_settings import MAX_JPEG_QUALITY, MIN_JPEG_QUALITY, Antialias
from era_common.wire.codec import Bounds, Message, from_json, wire
from era_common.wire.common import Name, Pixels, Stamp, Text
from era_common.wire.telecommands import UPLINK, Rejected, decode_json_object, shown
from era_common.wire.validate import Invalid, Reasons, check, check_value
from era_common.wire.validate import decode_json_object as json_object
from era_common.wrench_settings import (
    MAX_LIMIT_FORCE_N,
    MAX_LIMIT_TORQUE_NM,
    MAX_NOISE_FORCE_N,
    MAX_NOISE_TORQUE_NM,
    MAX_RATE_HZ,
    MIN_LIMIT_FORCE_N,
    MIN_LIMIT_TORQUE_NM,
    MIN_RATE_HZ,
)

LINK_FIELDS = tuple(f.name for f in fields(LinkSettings))
#: Largest reply read (bytes): a ``P/sim/info`` with many cameras is a few KiB.
MAX_REPLY_BYTES = 256 * 1024


@dataclass(frozen=True, kw_only=True)
class ArmAuthority(Message):
    """Who holds command authority over one arm (``AuthorityState.arms``)."""

    arm: Name = wire(doc="the arm (P/sim/info arms[].name)")
    holder: Name | None = wire(doc="the operator id, or null when nobody holds it")
    since: Stamp | None = wire(doc="when they took it (Unix s), or null")


@dataclass(frozen=True, kw_only=True)
class AuthorityState(Message):
    """Who holds command authority (``P/sim/authority`` get without payload): ``holder`` and ``since`` are the
    first arm's (``era``), as before there were two; ``arms`` every arm's, the first first."""

    holder: Name | None = wire(doc="the first arm's (era's) operator id, or null when nobody holds it")
    since: Stamp | None = wire(doc="when they took it (Unix s), or null")
    arms: tuple[ArmAuthority, ...] | None = wire(
        doc="every arm's holder, the first first; absent from servers before the second arm", required=False
    )


@dataclass(frozen=True, kw_only=True)
class AuthorityRequest(Message):
    """A ``P/sim/authority`` get with payload: claim or release command authority over one arm."""

    action: Literal["claim", "release"] = wire()
    operator: Name = wire(doc="who claims or releases")
    force: bool | None = wire(doc="claim: take it from its holder (default false)", required=False)
    arm: Name | None = wire(doc="the arm (P/sim/info arms[].name; default era, the first)", required=False)


@dataclass(frozen=True, kw_only=True)
class AuthorityReply(AuthorityState):
    """The ``P/sim/authority`` reply to a request: the holder after it, and whether it was granted."""

    granted: bool = wire()
    message: Text = wire(doc="why, or what changed")


@dataclass(frozen=True, kw_only=True)
class JointInfo(Message):
    """One joint of ``P/sim/info``: its name and the limits the sim enforces (the model's ranges)."""

    name: Name = wire()
    lower_rad: float = wire("lower", "lower limit (rad)")
    upper_rad: float = wire("upper", "upper limit (rad)")


@dataclass(frozen=True, kw_only=True)
class ToolInfo(Message):
    """One tool of ``P/sim/info`` (``era_common.tools``): its name, its slot, its mass, what it can do."""

    name: Name = wire(doc="the wire name (P/tc/tool, P/tm/tool)")
    slot: Name = wire(doc="its slot in the tool box")
    mass_kg: float = wire(doc="its mass (kg)")
    capabilities: tuple[Name, ...] = wire(doc="what it can do: cut, grasp, inspect")


@dataclass(frozen=True, kw_only=True)
class ClientInfo(Message):
    """``P/sim/info``'s ``client``: the client satellite at rest on its docking latch (``era_common.client``).

    A point given at rest (``blanket``, ``P/tm/blanket``'s cuts) is now at ``T_now · T_rest⁻¹ · p``, with
    ``T_now`` the pose ``P/tm/joint_states.client`` telemeters and ``T_rest`` this one.
    """

    world_p_client_m: tuple[float, ...] = wire("position", "client body frame origin at rest, world frame (m)")
    world_q_client_wxyz: tuple[float, ...] = wire("wxyz", "its orientation at rest: unit quaternion, scalar first")
    mass_kg: float = wire(doc="the client's mass (kg)")
    dock_stiffness: tuple[float, ...] = wire(
        doc="the docking latch's stiffness: slides x, y, z (N/m), hinges about x, y, z (N·m/rad), client frame"
    )
    dock_damping: tuple[float, ...] = wire(doc="its damping: slides (N·s/m), hinges (N·m·s/rad)")


@dataclass(frozen=True, kw_only=True)
class DHRow(Message):
    """One row of the arm's standard Denavit-Hartenberg table (``era_common.kinematics.DH_TABLE``)."""

    theta_offset_rad: float = wire("theta_offset", "joint angle offset: theta = q + theta_offset (rad)")
    d_m: float = wire("d", "offset along the previous z (m)")
    a_m: float = wire("a", "length along the new x (m)")
    alpha_rad: float = wire("alpha", "twist about the new x (rad)")


@dataclass(frozen=True, kw_only=True)
class CameraInfo(Message):
    """One camera of ``P/sim/info``: what its frames on ``P/tm/camera/<name>`` are."""

    name: Name = wire(doc="the wire name (P/tm/camera/<name>)")
    fovy_deg: Annotated[float, Bounds(minimum=0.0, maximum=180.0)] = wire("fovy", "vertical field of view (deg)")
    width_px: Pixels = wire("width", "image width (px)")
    height_px: Pixels = wire("height", "image height (px)")
    fps: float = wire(doc="the most frames per second it sends")
    tool: Name | None = wire(
        doc="the tool that carries it (its frames come only while that tool is in hand: P/tm/tool in_hand), or "
        "null for a camera fixed on the end-effector (frames always); absent from servers before tool cameras",
        default=None,
        optional_on_read=True,
    )


@dataclass(frozen=True, kw_only=True)
class RenderInfo(Message):
    """How a renderer process renders and encodes (``P/sim/info`` ``render``: the sim's cameras): the
    GL it found, its settings (``era_common.render_settings.RenderSettings``) and what they resolved to."""

    gl_renderer: Text = wire(doc="GL_RENDERER of its OpenGL context ('unknown' where it could not be read)")
    gl_vendor: Text = wire(doc="GL_VENDOR ('unknown' where it could not be read)")
    gl_version: Text = wire(doc="GL_VERSION ('unknown' where it could not be read)")
    antialias: Antialias = wire(
        doc="the anti-aliasing setting: auto (off on a software GL, on with a GPU), on or off", reads_as=Name
    )
    offsamples: Annotated[int, Bounds(minimum=0)] = wire(
        doc="what it resolved to: multisampling samples per pixel of the offscreen buffer (MuJoCo's "
        "vis.quality.offsamples; 0: no anti-aliasing)"
    )
    jpeg_quality: Annotated[int, Bounds(minimum=MIN_JPEG_QUALITY, maximum=MAX_JPEG_QUALITY)] = wire(
        doc="JPEG quality of every frame (libjpeg's 1..100 scale)"
    )

    def describe(self) -> str:
        """In words, for a log: ``llvmpipe (LLVM 15.0.6, 256 bits) (Mesa/X.org, OpenGL 4.5 (...)):
        antialias auto: off (0 samples), JPEG quality 80``."""
        samples = f"on ({self.offsamples} samples)" if self.offsamples else "off (0 samples)"
        return (
            f"{self.gl_renderer} ({self.gl_vendor}, OpenGL {self.gl_version}): antialias {self.antialias}: "
            f"{samples}, JPEG quality {self.jpeg_quality}"
        )


@dataclass(frozen=True, kw_only=True)
class WrenchInfo(Message):
    """``P/sim/info`` ``wrench``: the wrist force/torque sensor whose samples ``P/tm/wrench`` carries
    (``era_common.wrench_settings``: what each setting means and its default)."""

    frame: Name = wire(doc="the sensor frame force and torque are given in (P/tm/wrench frame)")
    rate_hz: Annotated[float, Bounds(minimum=MIN_RATE_HZ, maximum=MAX_RATE_HZ)] = wire(
        "rate", "P/tm/wrench samples per second it sends (Hz)"
    )
    noise_force_n: Annotated[float, Bounds(minimum=0.0, maximum=MAX_NOISE_FORCE_N)] = wire(
        doc="standard deviation of the Gaussian noise on each force component (N)"
    )
    noise_torque_nm: Annotated[float, Bounds(minimum=0.0, maximum=MAX_NOISE_TORQUE_NM)] = wire(
        doc="standard deviation of the Gaussian noise on each torque component (N·m)"
    )
    limit_force_n: Annotated[float, Bounds(minimum=MIN_LIMIT_FORCE_N, maximum=MAX_LIMIT_FORCE_N)] = wire(
        doc="onboard safety stop when the measured force's norm exceeds this (N)"
    )
    limit_torque_nm: Annotated[float, Bounds(minimum=MIN_LIMIT_TORQUE_NM, maximum=MAX_LIMIT_TORQUE_NM)] = wire(
        doc="onboard safety stop when the measured torque's norm exceeds this (N·m)"
    )


@dataclass(frozen=True, kw_only=True)
class ArmBase(Message):
    """An arm's base (its D-H frame 0) in the world frame."""

    position_m: tuple[float, ...] = wire("position", "its origin, world frame (m)")
    wxyz: tuple[float, ...] = wire(doc="its orientation: unit quaternion, scalar first")


@dataclass(frozen=True, kw_only=True)
class GrappleInfo(Message):
    """An arm's grapple end-effector and the client's fixture it captures (``P/sim/info`` ``arms[].grapple``)."""

    length_m: float = wire(doc="the probe, flange to tip along -x_n (m): the arm's tool_length")
    fixture_position_m: tuple[float, ...] = wire(
        "fixture_position", "the fixture's capture frame at rest, world frame (m)"
    )
    fixture_wxyz: tuple[float, ...] = wire(doc="its orientation at rest: unit quaternion, scalar first")
    envelope_m: float = wire(doc="a capture needs the probe tip's origin this near the fixture's (m)")
    envelope_deg: float = wire(doc="and their frames within this angle (deg)")


@dataclass(frozen=True, kw_only=True)
class ArmInfo(Message):
    """One arm on the servicer (``P/sim/info`` ``arms``): the registry's entry (``era_common.arms``)."""

    name: Name = wire(doc="the arm's name: the authority request's arm")
    joints: Annotated[tuple[JointInfo, ...], Bounds(length=N_JOINTS)] = wire(doc="its joints, D-H order")
    base: ArmBase = wire(doc="its base (D-H frame 0) in the world: the kinematics' world_T_base")
    cameras: tuple[Name, ...] = wire(doc="the cameras it carries (cameras[].name)")
    tools: tuple[Name, ...] = wire(doc="the tools it can take (tools[].name)")
    end_effector: Name = wire(doc="tool (a tool interface) or grapple (a fixed grapple probe)")
    keys: dict[str, Any] = wire(
        doc="its keys, full (prefix included): joint_states, joints, stop (and grapple_state, grapple, with a grapple)"
    )
    grapple: GrappleInfo | None = wire(doc="its grapple and the client's fixture (grapple only)", required=False)


@dataclass(frozen=True, kw_only=True)
class SimInfo(Message):
    """``P/sim/info``: what the sim server runs (a get's reply).

    A replay (``R/sim/info``) adds ``replay``: ``{"file", "original_prefix"}``.
    """

    version: str = wire(doc="the protocol version (docs/protocol.md)")
    prefix: Name = wire(doc="the key prefix P of every key")
    joints: Annotated[tuple[JointInfo, ...], Bounds(length=N_JOINTS)] = wire(doc="joint1..joint6, D-H order")
    dh: Annotated[tuple[DHRow, ...], Bounds(length=N_JOINTS)] = wire(doc="the D-H table, joint1..joint6")
    cameras: tuple[CameraInfo, ...] = wire(doc="the cameras it publishes; empty when they are off")
    blanket: dict[str, Any] = wire(
        doc="the MLI blanket: center, normal, u, v (world frame; m, unit vectors), size [u, v] (m), thickness (m)"
    )
    link: LinkSettings = wire(doc="the link settings (as P/sim/link)")
    authority: AuthorityState = wire(doc="who holds command authority (as P/sim/authority)")
    state_rate_hz: float = wire("state_rate", "joint states per second it sends (Hz)")
    speed: float = wire(doc="sim time per wall time it is asked to keep (1: real time)")
    real_time_factor: float = wire(doc="sim time per wall time it kept, measured (0 until measured)")
    link_stats: dict[str, Any] = wire(
        doc="per queue (uplink, downlink, camera_downlink): queued, queued_bytes, pushed, dropped_loss, "
        "dropped_overflow"
    )
    replay: dict[str, Any] | None = wire(
        doc="only from a replay (era-replay): file (the recording played), original_prefix (its prefix)",
        required=False,
    )
    render: RenderInfo | None = wire(
        doc="how the cameras are rendered (the GL found, the settings and what they resolved to); absent when "
        "the cameras are off, and from servers before it was added",
        required=False,
    )
    wrench: WrenchInfo | None = wire(
        doc="the wrist force/torque sensor (P/tm/wrench): its frame, rate, noise and onboard limit; absent from "
        "servers before it was added",
        required=False,
    )
    tools: tuple[ToolInfo, ...] | None = wire(
        doc="the tools the arm can hold, in slot order; absent from servers before tools", required=False
    )
    tool_in_hand: Name | None = wire(
        doc="the tool on the flange now, or null (none: during a change); absent from servers before tools",
        required=False,
    )
    client: ClientInfo | None = wire(
        doc="the client satellite at rest: its pose (blanket and cuts are given at it), mass and docking latch; "
        "absent from servers before the client moved",
        required=False,
    )
    arms: tuple[ArmInfo, ...] | None = wire(
        doc="the arms on the servicer, the first (era, today's keys) first; absent from servers before the "
        "second arm",
        required=False,
    )


AUTHORITY_ACTIONS = typing.get_args(typing.get_type_hints(AuthorityRequest)["action"])


def parse_authority_request(payload: bytes) -> AuthorityRequest:
    """Validate a ``P/sim/authority`` request: ``{"action": "claim"|"release", "operator", "force"?}``."""
    obj = decode_json_object(payload, "authority request")
    action = obj.get("action")
    if not isinstance(action, str) or action not in AUTHORITY_ACTIONS:
        what = f"'{shown(action, 40)}'" if isinstance(action, str) else type(action).__name__
        raise Rejected(f"unknown authority action {what}; valid: {', '.join(AUTHORITY_ACTIONS)}")
    if obj.get("operator") is None:
        raise Rejected("an authority request needs 'operator'")
    if "force" in obj and type(obj["force"]) is not bool:  # null too: a request says true or false, or nothing
        raise Rejected("'force' must be true or false")
    check(AuthorityRequest, obj, UPLINK)
    return AuthorityRequest(
        action=action, operator=obj["operator"], force=obj.get("force") or False, arm=obj.get("arm") or "era"
    )


def parse_link_update(payload: bytes) -> dict[str, float]:
    """Validate a ``P/sim/link`` put: any subset of the link fields, each in its range."""
    obj = decode_json_object(payload, "link update")
    unknown = sorted(set(obj) - set(LINK_FIELDS))
    if unknown:
        names = ", ".join(f"'{shown(name, 40)}'" for name in unknown[:5])
        raise Rejected(f"unknown link field(s) {names}; valid: {', '.join(LINK_FIELDS)}")
    update = {
        field: float(value)
        for field in LINK_FIELDS
        if (value := check_value(float | None, obj.get(field), field, UPLINK)) is not None
    }
    try:
        LinkSettings(**update)  # the ranges live there
    except ValueError as exc:
        raise Rejected(str(exc)) from None
    return update


class BadReply(Invalid):
    """A control-plane reply that does not fit its type; ``str(exc)`` is the reason (it names the field)."""


#: The ground's words for a reply it refuses.
REPLIES = Reasons(BadReply)

Reply = TypeVar("Reply")


def read_reply(cls: type[Reply], payload: bytes | dict[str, Any]) -> Reply:
    """The typed reply ``cls`` (``SimInfo``, ``AuthorityState``, ``AuthorityReply``, ``LinkSettings``)
    from a reply's bytes (or its parsed JSON object), checked against the type.

    Raises:
        BadReply: not a UTF-8 JSON object (NaN and Infinity are not JSON), or a field that does not
            fit (the reason names it: ``'joints[2].lower' is not finite``), or a link setting out of
            its range.
    """
    if isinstance(payload, bytes | bytearray | memoryview):
        payload = json_object(bytes(payload), MAX_REPLY_BYTES, REPLIES, "reply")
    check(cls, payload, REPLIES)
    try:
        return from_json(cls, payload)
    except ValueError as exc:  # LinkSettings' ranges, where a plain dataclass keeps them
        raise BadReply(str(exc)) from None
