"""Every key of the contract (docs/protocol.md) under one prefix ``P``: ``Keys("era").joint_states``."""

from __future__ import annotations

import typing
from dataclasses import dataclass

if typing.TYPE_CHECKING:
    from era_common.wire.telecommands import TelecommandMessage

#: The protocol version ``P/sim/info`` reports (docs/protocol.md).
PROTOCOL_VERSION = "1.0"


@dataclass(frozen=True)
class Keys:
    """Every key of the contract under one prefix ``P``."""

    prefix: str = "era"

    def __post_init__(self):
        if not self.prefix or any(c in self.prefix for c in "*$?#") or self.prefix.endswith("/"):
            raise ValueError(f"invalid key prefix {self.prefix!r}: use a plain key like 'era' or 'fleet/arm1'")

    def tm(self, kind: str) -> str:
        """``P/tm/<kind>`` of a telemetry message (its ``kind``: ``Keys().tm(JointStates.kind)``)."""
        return f"{self.prefix}/tm/{kind}"

    @property
    def joint_states(self) -> str:
        return f"{self.prefix}/tm/joint_states"

    def camera(self, name: str) -> str:
        return f"{self.prefix}/tm/camera/{name}"

    @property
    def cameras(self) -> str:
        return f"{self.prefix}/tm/camera/*"

    @property
    def grapple_state(self) -> str:
        """``P/tm/grapple`` under an arm's keys: the holder's ``P/arm/holder/tm/grapple`` (``GrappleState``)."""
        return f"{self.prefix}/tm/grapple"

    @property
    def task(self) -> str:
        return f"{self.prefix}/tm/task"

    @property
    def blanket(self) -> str:
        return f"{self.prefix}/tm/blanket"

    @property
    def events(self) -> str:
        return f"{self.prefix}/tm/events"

    @property
    def telemetry(self) -> str:
        return f"{self.prefix}/tm/**"

    def tc(self, command: str | type[TelecommandMessage]) -> str:
        """``P/tc/<key>`` of a registered telecommand (its class or its key name, ``"joints"``)."""
        from era_common.wire.telecommands import TELECOMMANDS  # the registry imports Keys' module

        name = command if isinstance(command, str) else command.key
        if name not in TELECOMMANDS.names:
            raise ValueError(f"unknown telecommand {name!r}; valid: {', '.join(TELECOMMANDS.names)}")
        return f"{self.prefix}/tc/{name}"

    @property
    def telecommands(self) -> str:
        return f"{self.prefix}/tc/**"

    @property
    def sim_info(self) -> str:
        return f"{self.prefix}/sim/info"

    @property
    def sim_link(self) -> str:
        return f"{self.prefix}/sim/link"

    @property
    def sim_reset(self) -> str:
        return f"{self.prefix}/sim/reset"

    @property
    def sim_authority(self) -> str:
        return f"{self.prefix}/sim/authority"

    @property
    def replay_control(self) -> str:
        """A replay's control key (``era-replay``): pause, resume, speed, seek."""
        return f"{self.prefix}/replay/control"

    @property
    def replay_status(self) -> str:
        """A replay's status queryable (``era-replay``)."""
        return f"{self.prefix}/replay/status"

    def tc_name(self, key: str) -> str:
        """``joints`` for ``P/tc/joints``; raises ``ValueError`` for keys outside ``P/tc/``."""
        head = f"{self.prefix}/tc/"
        if not key.startswith(head):
            raise ValueError(f"{key!r} is not a telecommand key under {head}")
        return key[len(head) :]
