"""The telecommands of the arms other than the first (``P/arm/<arm>/tc/<name>``, ``era_common.arms``): checked,
executed and answered on the physics thread, each by exactly one ``accepted``/``rejected`` event whose
message names the arm (``holder tc/joints accepted: …``) and whose ``ref`` is the key as received.

The holder takes ``joints`` (the same ``JointsCommand`` as the first arm's, validated against its own limits),
``stop`` (it brakes to a hold; ``P/tc/stop`` stops every arm, ``sim_server.dispatch``) and ``grapple``
(``capture``: inside the envelope, from rest; ``approach``: onboard, to the fixture and capture,
``sim_server.grapple_approach``; ``release``: not while the first arm runs a task, a cut or a fold above all,
which the held client steadies). Anything else is rejected with the reason and nothing moves:
a key that names no arm ("no arm 'x': arms are era, holder"), the first arm's name (its keys are ``P/tc/``),
a telecommand the arm does not take.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from era_common.arms import ARM_NAMES, FIRST_ARM
from era_common.wire import GrappleCommand, JointsCommand, Keys, Rejected, StopCommand, parse_telecommand
from era_common.wire.common import Seq
from era_common.wire.telecommands import (
    MAX_TELECOMMAND_BYTES,
    UPLINK,
    Telecommand,
    TelecommandRegistry,
    decode_json_object,
)
from era_common.wire.validate import check_value, shown
from sim_server.answers import Answers
from sim_server.arm import ArmSimulation
from sim_server.authority import ArmAuthorities
from sim_server.dispatch import task_kind
from sim_server.grapple_approach import (
    APPROACH_SPEED_MPS,
    PREGRASP_STANDOFF_M,
    ApproachInfeasible,
    GrappleApproach,
    plan_approach,
)
from sim_server.holder import GrappleRefused, HolderArm
from sim_server.task_slot import TaskSlot

log = logging.getLogger("era.sim")

#: The telecommands an arm with a grapple takes, by key name.
HOLDER_COMMANDS = (JointsCommand, StopCommand, GrappleCommand)


def seq_of(payload: bytes | None) -> int | None:
    """The ``seq`` of a payload rejected before its parse (an unknown arm, a telecommand the arm does not take),
    when it has a valid one: its answer then refers to it, as a first arm's command's would."""
    if payload is None:
        return None
    try:
        obj = decode_json_object(payload)
        return check_value(Seq | None, obj.get("seq"), "seq", UPLINK)
    except Rejected:
        return None


class ArmCommands:
    """Receives and executes the other arms' telecommands (the holder's: ``sim.holder``).

    Args:
        keys: the key space (the prefix P).
        sim: the simulation (its ``holder``).
        authorities: command authority per arm.
        tasks: the first arm's task slot (a release waits for its task to end).
        answers: where each answer goes.
        event: ``Downlink.event``: the end of an onboard approach (``grappled``, ``grapple_failed``).
    """

    def __init__(
        self,
        keys: Keys,
        sim: ArmSimulation,
        authorities: ArmAuthorities,
        tasks: TaskSlot,
        answers: Answers,
        event: Callable[..., None] | None = None,
    ):
        if sim.holder is None:
            raise ValueError("the scene has no second arm")
        self._keys, self._sim, self._authorities, self._tasks, self._answers = keys, sim, authorities, tasks, answers
        self._event = event
        #: The onboard approach running or run last (None: none since the start).
        self.approach: GrappleApproach | None = None
        self._holder: HolderArm = sim.holder
        self._head = f"{keys.prefix}/arm/"
        #: The key expression of the other arms' telecommands (subscribed to; not their telemetry, ``P/arm/*/tm``).
        self.key_expr = f"{keys.prefix}/arm/*/tc/**"
        self._names = {c.key for c in HOLDER_COMMANDS}

    def split_key(self, key: str) -> tuple[str, str | None]:
        """``(arm, name)`` of ``P/arm/<arm>/tc/<name>``; name None for a key under ``P/arm/`` that is not a
        telecommand's (arm then whatever follows ``P/arm/``, up to the next ``/``)."""
        rest = key[len(self._head) :] if key.startswith(self._head) else ""
        parts = rest.split("/", 2)
        if len(parts) == 3 and parts[1] == "tc" and parts[2]:
            return parts[0], parts[2]
        return parts[0], None

    def apply(self, item, registry: TelecommandRegistry) -> None:
        """Answer one of the other arms' telecommands that reached the arm (a ``sim_server.uplink.Uplinked``):
        exactly one event. Nothing a payload holds escapes this method."""
        key, arm, name = item.key, item.arm, item.name
        label = f"{shown(arm)} tc/{shown(name)}" if name is not None else shown(key)
        cmd = None
        try:
            if arm not in ARM_NAMES:
                raise Rejected(f"no arm '{shown(arm, 40)}': arms are {', '.join(ARM_NAMES)}")
            if arm == FIRST_ARM:
                raise Rejected(f"the {FIRST_ARM} arm's telecommands are on {self._keys.prefix}/tc/<name>")
            if name is None:
                raise Rejected(f"not a telecommand key; the {arm} arm's are {self._valid(arm)}")
            if name not in self._names:
                raise Rejected(f"arm '{arm}' takes no tc/{shown(name)}; valid: {self._valid(arm)}")
            if item.payload is None:
                raise Rejected(f"payload of {item.size} bytes exceeds the {MAX_TELECOMMAND_BYTES}-byte limit")
            ids = self._holder.ids
            cmd = parse_telecommand(name, item.payload, ids.joint_lower_rad, ids.joint_upper_rad, registry)
            label = f"{arm} {cmd.label}"
            self._authorities.of(arm).check(cmd)
            message = self.execute(cmd)
        except Rejected as exc:
            seq = exc.seq if exc.seq is not None else (cmd.seq if cmd is not None else seq_of(item.payload))
            self._answers.rejected(f"{label} rejected: {exc}", key, seq, cmd)
            return
        except Exception as exc:  # a bug of ours, not the sender's: reject, keep the loop running
            log.exception("%s: unexpected error while handling it", label)
            reason = f"internal error ({type(exc).__name__}), see the sim server log"
            self._answers.rejected(f"{label} rejected: {reason}", key, None if cmd is None else cmd.seq, cmd)
            return
        self._answers.accepted(cmd, f"{label} accepted: {message}", key)

    def _valid(self, arm: str) -> str:
        keys = Keys(f"{self._keys.prefix}/arm/{arm}")
        return ", ".join(keys.tc(c.key) for c in HOLDER_COMMANDS)

    def execute(self, cmd: Telecommand) -> str:
        """Act on a valid command of the holder; return what the acceptance says, or raise ``Rejected``."""
        holder = self._holder
        try:
            if isinstance(cmd, JointsCommand):
                holder.set_goal(cmd.position_rad)
                return f"moving to {np.round(cmd.position_rad, 4).tolist()} rad"
            if isinstance(cmd, StopCommand):
                if holder.holding:
                    return "holding the client on its brakes (nothing to stop)"
                holder.brake()
                return "braking to a hold"
            if isinstance(cmd, GrappleCommand):
                return self._grapple(cmd.grapple_action)
        except GrappleRefused as exc:
            raise Rejected(str(exc)) from None
        raise Rejected(f"unhandled telecommand {cmd.label} for the holder")

    @property
    def approach_phase(self) -> str | None:
        """The onboard approach's phase while it runs (``pregrasp``, ``approach``; its ``capture`` ends it in the
        same tick), else None."""
        approach = self.approach
        return approach.phase if approach is not None and approach.running else None

    def on_reset(self) -> None:
        """A reset (``P/sim/reset``) puts the holder home: an approach running ends with it, without an event
        of its own (the reset's says the holder went home)."""
        self.approach = None

    def tick(self) -> None:
        """On the physics thread, every tick: the onboard approach's next look, and its end as an event."""
        approach = self.approach
        if approach is None or not approach.running:
            return
        approach.tick()
        if not approach.running and self._event is not None:
            if approach.failed:
                self._event("error", "grapple_failed", f"holder grapple approach failed: {approach.result}")
            else:
                self._event("info", "grappled", f"holder grapple approach done: {approach.result}")

    def _grapple(self, action: str) -> str:
        holder = self._holder
        if self.approach is not None and self.approach.running:
            # Its own capture ends it: a capture or release beside it would be undone or refused by it.
            raise Rejected(
                f"an approach of the fixture is running ({self.approach.phase}): it captures at its end; "
                "stop the holder to end it first"
            )
        if action == "approach":
            if holder.holding:
                raise Rejected("the holder holds the fixture already")
            try:
                plan = plan_approach(holder)
            except ApproachInfeasible as exc:
                raise Rejected(str(exc)) from None
            self.approach = GrappleApproach(holder, plan)
            return (
                f"approaching the fixture: to the pre-grasp {PREGRASP_STANDOFF_M * 1e3:.0f} mm out at "
                f"{np.round(plan.q_pregrasp, 3).tolist()} rad, then straight in at {APPROACH_SPEED_MPS * 1e3:g} mm/s, "
                "then capture"
            )
        if action == "capture":
            if holder.moving and not holder.holding:
                raise Rejected("a capture starts from rest and the holder is moving: stop or wait first")
            found = holder.capture()
            return f"grappled the fixture ({found.describe()}): holding the client on the brakes"
        if self._tasks.running:
            task = self._tasks.task
            raise Rejected(
                f"the {FIRST_ARM} arm runs {task_kind(task)} (state {task.state}): the holder keeps the client "
                "steady until it ends; abort it first"
            )
        holder.release()
        return "released the fixture: the holder's joints are under control where they stand"
