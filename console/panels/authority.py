"""The Authority tab: who holds command authority, Take command, Release command.

It is the one writer of ``ConsoleContext.authority`` (every arm's holder, ``AuthorityState.arms``): from
the replies to its requests, from ``P/sim/info`` and from ``authority`` events (another operator took or
released it). Authority is per arm: Take and Release act on the selected arm (``ConsoleContext.arm``, the
always-in-view Arm selector), the first arm's exactly as before there were two.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Mapping

import viser

from console import text
from console.panels.base import ConsoleContext, Panel, Snapshot, gate, set_content
from console.panels.events import EVENT_ROWS
from era_common.arms import FIRST_ARM
from era_common.wire import AuthorityState, SimInfo

log = logging.getLogger("era.console")


class AuthorityPanel(Panel):
    TAB = "Authority"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self._events_seen = 0  # the client's event count when last looked at
        self._arm = ctx.arm  # the arm the status and the buttons are about (ConsoleContext.arm, as last taken)
        self.status = gui.add_markdown(self._markdown())
        self.take_button = gui.add_button(
            "Take command",
            icon=viser.Icon.STEERING_WHEEL,
            hint="claim command authority (takes it from another operator)",
        )
        self.take_button.on_click(lambda _e: self.request(self._claim()))
        self.release_button = gui.add_button("Release command", icon=viser.Icon.HAND_OFF)
        self.release_button.on_click(lambda _e: self.request(self._release()))
        self.command_note = gui.add_html("", visible=False)  # why Take and Release are disabled

    def _claim(self) -> Callable[[], Mapping]:
        """Take command of the selected arm (from another operator too)."""
        client, arm = self.ctx.client, self.ctx.arm
        if arm == FIRST_ARM:
            return functools.partial(client.claim_authority, force=True)
        return functools.partial(client.claim_authority, force=True, arm=arm)

    def _release(self) -> Callable[[], Mapping]:
        """Release command of the selected arm."""
        client, arm = self.ctx.client, self.ctx.arm
        return client.release_authority if arm == FIRST_ARM else functools.partial(client.release_authority, arm=arm)

    def request(self, request: Callable[[], Mapping]) -> None:
        """Send an authority request (``client.claim_authority``, ...) and show its reply; a timeout
        (sim down) is said and changes nothing; nothing is sent while the selected arm's ``arm_block``
        holds (the first arm's: ``command_block``)."""
        reason = self.ctx.arm_block(self.ctx.arm)
        if reason is not None:
            set_content(self.status, self._markdown(f"not sent: {reason}"))
            return
        try:
            self._take_reply(request())
        except TimeoutError as exc:
            set_content(self.status, self._markdown(str(exc)))

    def _take_reply(self, reply: Mapping) -> None:
        """A reply or an event's ``authority``: ``holder``, ``since`` and maybe ``granted``, ``message``."""
        if reply.get("granted") is False:
            log.warning("authority request refused: %s", reply.get("message"))
        self._show(AuthorityState.from_json(dict(reply)), reply.get("message"))

    def _show(self, state: AuthorityState, note: str | None = None) -> None:
        self.ctx.authority = state
        set_content(self.status, self._markdown(note))

    def _markdown(self, note: str | None = None) -> str:
        ctx = self.ctx
        if self._arm == FIRST_ARM:
            return text.authority_markdown(ctx.authority.holder, ctx.client.operator, note)
        return text.arm_authority_markdown(self._arm, ctx.arm_holder(self._arm), ctx.client.operator, note)

    def refresh_info(self, info: SimInfo) -> None:
        if info.authority is not None and info.authority != self.ctx.authority:
            self._show(info.authority)

    def refresh(self, snapshot: Snapshot) -> None:
        if self.ctx.arm != self._arm:
            self._arm = self.ctx.arm
            set_content(self.status, self._markdown())
        gate((self.take_button, self.release_button), self.command_note, self.ctx.arm_block(self._arm))
        if not snapshot.text:
            return
        # New events by the client's count of arrivals, not by seq: a replay seeking backwards sends
        # older seqs again, and they are news all the same.
        client = self.ctx.client
        count = client.event_count
        new = min(count - self._events_seen, EVENT_ROWS)
        self._events_seen = count
        for event in client.events(EVENT_ROWS)[-new:] if new > 0 else ():
            if event.get("code") == "authority":
                self._take_reply(event["authority"])
