"""The telecommands' way in: from Zenoh onto the latency link's uplink and, as the link releases each one
onboard, its parse, authority check and dispatch, answered by exactly one ``accepted``/``rejected`` event."""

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
from sim_server.link import LatencyLink
from sim_server.zenoh_callbacks import contained

log = logging.getLogger("era.sim")


@dataclass(frozen=True)
class Uplinked:
    """A telecommand as it travels the uplink: its key as received, its name after ``P/tc/`` (None when
    the key is not under it: the bare ``P/tc``, or a wildcard put), ``payload`` (None when too big to keep)."""

    key: str
    name: str | None
    payload: bytes | None
    size: int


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

    def declare(self, session: zenoh.Session) -> list:
        """Subscribe to the telecommands; return the handle to undeclare."""
        return [session.declare_subscriber(self.keys.telecommands, self._on_telecommand)]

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
