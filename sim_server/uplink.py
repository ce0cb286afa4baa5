"""The telecommands' way in: from Zenoh onto the latency link's uplink and, as the link releases each one
onboard, its parse, authority check and dispatch, answered by exactly one ``accepted``/``rejected`` event.

The first arm's telecommands come on ``P/tc/<name>``; another arm's on ``P/arm/<arm>/tc/<name>``
(``era_common.arms``), parsed against that arm's joint limits, checked against that arm's authority and
executed by its own executor (``sim_server.holder_commands``). A key under ``P/arm/`` that names no arm of
the registry, or is no telecommand key, is rejected with the reason, and nothing moves."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import zenoh

from era_common.model import SceneModel
from era_common.wire import TELECOMMANDS, Keys, Rejected, TelecommandRegistry, parse_telecommand
from era_common.wire.telecommands import MAX_TELECOMMAND_BYTES
from era_common.wire.validate import shown
from sim_server.answers import Answers
from sim_server.authority import CommandAuthority
from sim_server.dispatch import CommandDispatcher
from sim_server.holder_commands import ArmCommands
from sim_server.link import LatencyLink
from sim_server.zenoh_callbacks import contained

log = logging.getLogger("era.sim")


@dataclass(frozen=True)
class Uplinked:
    """A telecommand as it travels the uplink: its key as received, its name after ``P/tc/`` (None when
    the key is not under it: the bare ``P/tc``, or a wildcard put), ``payload`` (None when too big to keep),
    ``arm``: for a key under ``P/arm/``, the arm it names (``P/arm/<arm>/tc/<name>``), as received; None for the
    first arm's own keys (``P/tc/<name>``)."""

    key: str
    name: str | None
    payload: bytes | None
    size: int
    arm: str | None = None


@dataclass(eq=False)
class CommandUplink:
    """Receives telecommands (``declare``) and applies the ones the link releases (``apply_released``).

    Attributes:
        keys: the key space (``P/tc/*`` is subscribed to).
        link: the latency link whose uplink carries them.
        scene: the joint limits commands are checked against.
        authority: who may command the arm.
        dispatcher: what a valid command does.
        answers: where each answer goes.
        telecommands: the telecommands parsed (a test may give it a copy with more).
    """

    keys: Keys
    link: LatencyLink
    scene: SceneModel
    authority: CommandAuthority
    dispatcher: CommandDispatcher
    answers: Answers
    telecommands: TelecommandRegistry = field(default_factory=lambda: TELECOMMANDS)
    #: The other arms' telecommands (``P/arm/<arm>/tc/<name>``): None in a server without them.
    arms: ArmCommands | None = None

    def declare(self, session: zenoh.Session) -> list:
        """Subscribe to the telecommands (the first arm's, and every other arm's); return the handles to undeclare."""
        handles = [session.declare_subscriber(self.keys.telecommands, self._on_telecommand)]
        if self.arms is not None:
            handles.append(session.declare_subscriber(self.arms.key_expr, self._on_arm_telecommand))
        return handles

    @contained("an arm's telecommand callback")
    def _on_arm_telecommand(self, sample: zenoh.Sample) -> None:
        """Zenoh callback: another arm's telecommand (``P/arm/<arm>/tc/<name>``) onto the uplink."""
        key = str(sample.key_expr)
        arm, name = self.arms.split_key(key)
        raw = sample.payload.to_bytes()
        payload = raw if len(raw) <= MAX_TELECOMMAND_BYTES else None
        self.link.send_up(Uplinked(key, name, payload, len(raw), arm=arm), size=len(payload or b""))

    @contained("a telecommand callback")
    def _on_telecommand(self, sample: zenoh.Sample) -> None:
        """Zenoh callback: put the telecommand on the uplink (validation happens on arrival onboard)."""
        key = str(sample.key_expr)
        try:
            name = self.keys.tc_name(key)
        except ValueError:
            name = None  # the bare P/tc, or a wildcard put P/tc/** matched: answered (rejected) like the rest
        raw = sample.payload.to_bytes()
        payload = raw if len(raw) <= MAX_TELECOMMAND_BYTES else None
        self.link.send_up(Uplinked(key, name, payload, len(raw)), size=len(payload or b""))

    def apply_released(self) -> None:
        """On the physics thread: apply every telecommand the uplink releases now, in order."""
        for item in self.link.uplink.pop_due():
            self.apply(item)

    def apply(self, item: Uplinked) -> None:
        """Answer one telecommand that reached the arm: exactly one ``accepted`` or ``rejected`` event (a cut
        start's comes when its planning ends; a heartbeat's acceptance is silent). Nothing a payload holds
        escapes this method."""
        if item.arm is not None:
            self.arms.apply(item, self.telecommands)
            return
        key = item.key
        label = shown(key) if item.name is None else f"tc/{shown(item.name)}"
        cmd = None
        try:
            if item.payload is None:
                raise Rejected(f"payload of {item.size} bytes exceeds the {MAX_TELECOMMAND_BYTES}-byte limit")
            cmd = parse_telecommand(
                item.name, item.payload, self.scene.joint_lower_rad, self.scene.joint_upper_rad, self.telecommands
            )
            label = cmd.label
            self.authority.check(cmd)
            message = self.dispatcher.execute(cmd)
            if message is None:
                return  # answered when the work it started finishes
        except Rejected as exc:
            seq = exc.seq if exc.seq is not None or cmd is None else cmd.seq
            self.answers.rejected(f"{label} rejected: {exc}", key, seq, cmd)
            return
        except Exception as exc:  # a bug of ours, not the sender's: reject, keep the loop running
            log.exception("%s: unexpected error while handling it", label)
            reason = f"internal error ({type(exc).__name__}), see the sim server log"
            self.answers.rejected(f"{label} rejected: {reason}", key, None if cmd is None else cmd.seq, cmd)
            return
        if cmd.answered:
            self.answers.accepted(cmd, message, key)
