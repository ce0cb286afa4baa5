"""Command authority: one operator at a time commands each arm; anyone may watch.

While nobody holds authority every sender's telecommands are accepted (the plain contract).
Once an operator holds it, telecommands that do not carry that operator's id are rejected, except
``tc/stop``: a stop only makes the arm safer, so anyone may send one at any time. Claims and
releases go through ``P/sim/authority`` (control plane, immediate). Each arm has its own
(``ArmAuthorities``: the request's ``arm``, default the first): the holder of one arm cannot command the
other; a stop is from anyone, and ``P/tc/stop`` stops every arm.
"""

from __future__ import annotations

import threading
import time

from era_common.wire import Rejected
from era_common.wire.telecommands import Telecommand


class CommandAuthority:
    """Thread-safe holder of the arm's command authority. ``arm``: the arm it is over, named in its messages
    (None: the first arm's, whose messages are as before there were two arms)."""

    def __init__(self, arm: str | None = None):
        self.arm = arm
        self._what = "command authority" if arm is None else f"command authority over arm '{arm}'"
        self._claim_hint = "claim it on P/sim/authority" + ("" if arm is None else f" with arm '{arm}'")
        self._lock = threading.Lock()
        self._holder: str | None = None
        self._since: float | None = None

    @property
    def holder(self) -> str | None:
        with self._lock:
            return self._holder

    def to_json(self) -> dict:
        with self._lock:
            return {"holder": self._holder, "since": self._since}

    def claim(self, operator: str, force: bool = False) -> tuple[bool, str]:
        """Take authority; return (granted, message). ``force`` takes it from another holder."""
        with self._lock:
            previous = self._holder
            if previous not in (None, operator) and not force:
                what = "authority" if self.arm is None else self._what
                return False, f"{what} is held by '{previous}' (use force to take it over)"
            if previous != operator:
                self._holder, self._since = operator, time.time()
            if previous is None or previous == operator:
                return True, f"'{operator}' holds {self._what}"
            return True, f"'{operator}' took {self._what} from '{previous}'"

    def release(self, operator: str) -> tuple[bool, str]:
        """Give authority up; only its holder can."""
        with self._lock:
            if self._holder is None:
                return True, f"nobody held {self._what}"
            if self._holder != operator:
                what = "authority" if self.arm is None else self._what
                return False, f"{what} is held by '{self._holder}', not '{operator}'"
            self._holder, self._since = None, None
            return True, f"'{operator}' released {self._what}"

    def check(self, cmd: Telecommand) -> None:
        """Raise ``Rejected`` unless ``cmd``'s sender may give it now (``cmd.needs_authority``)."""
        holder = self.holder
        if cmd.needs_authority and holder is not None and cmd.operator != holder:
            sender = sender_label(cmd.operator)
            raise Rejected(f"{self._what} is held by '{holder}', not {sender}: {self._claim_hint}")


def sender_label(operator: str | None) -> str:
    """How event messages name the sender of a telecommand."""
    return f"'{operator}'" if operator else "a sender without an operator id"


class ArmAuthorities:
    """Command authority per arm (``era_common.arms``): one ``CommandAuthority`` each, one operator may hold
    each. The first arm's is the one the rest of the server has always used (``first``)."""

    def __init__(self, arm_names: tuple[str, ...]):
        self.by_arm = {name: CommandAuthority(None if i == 0 else name) for i, name in enumerate(arm_names)}
        self.first = self.by_arm[arm_names[0]]

    def of(self, arm: str) -> CommandAuthority:
        """The authority over ``arm``; ``Rejected`` naming the arms for an unknown one."""
        found = self.by_arm.get(arm)
        if found is None:
            raise Rejected(f"no arm '{arm}': arms are {', '.join(self.by_arm)}")
        return found

    def to_json(self) -> dict:
        """``AuthorityState``'s JSON: the first arm's ``holder`` and ``since``, and every arm's under ``arms``."""
        arms = [{"arm": name, **a.to_json()} for name, a in self.by_arm.items()]
        return self.first.to_json() | {"arms": arms}
