"""The Joints tab's Grapple folder: Capture and Release of the selected arm's grapple (the holder's, issue 26).

Shown only while the selected arm (``ConsoleContext.arm``) has a grapple end-effector (``ArmSpec.grapple``);
with the first arm selected the tab is as it always was. **Capture fixture** sends ``P/arm/<arm>/tc/grapple``
``capture``, **Release fixture** ``release`` (``TeleopClient.grapple``). Each is off, with the reason beside
it, when the server would refuse it or no command may go (``gate``):

* both: the selected arm's ``ConsoleContext.selected_block`` (a replay, no joint states of its own, its
  command authority held by another operator);
* Capture: the grapple holding already (its ``P/arm/<arm>/tm/grapple`` ``holding``), its onboard approach
  running (``approach``: it captures at its end, and the server refuses a capture beside it), the arm moving (a capture
  starts from rest), or its probe outside the capture envelope of the fixture: by the onboard misalignment
  (``P/arm/<arm>/tm/grapple`` ``misalignment``, the client where it really is) once it came; before (an older
  sim), as the arm's telemetry puts them on the ground: the probe tip's pose (``P/arm/<arm>/tm/joint_states``
  ``tool``) against the fixture's, which rides the client (its rest pose, ``P/sim/info`` ``arms[].grapple``,
  moved as the telemetered ``client`` moved from rest); the distance of the two origins (mm) and the angle
  between the frames (deg), against the envelope, as onboard (``sim_server.holder``);
* Release: the grapple holding nothing (``holding`` false; not judged before a grapple state came), a task of
  the first arm running (the held client steadies it: the server refuses until it ends).

**Ghost to the fixture** (sends nothing) puts the arm's ghost, and the sliders, on the grasp: inverse
kinematics on the ground (``era_common.kinematics.inverse_kinematics`` on the arm's base, its probe's length)
of the fixture's capture frame where the telemetered client holds it, from the ghost. The sliders show it
to their 0.1° step, some millimetres at the tip; Apply sends the solution itself while they still show it
(``ConsoleContext.pose_arm_ghost``), so the probe arrives inside the envelope.

The folder says the grapple's state (``console.text.grapple_words``: holding or free, "not telemetered" while
no ``P/arm/<arm>/tm/grapple`` has come), the probe tip to the fixture, and the last answer to a grapple command
(an ``accepted``/``rejected`` event whose ``ref`` is the arm's grapple key), whoever sent it.
"""

from __future__ import annotations

import html
import logging
import math

import numpy as np
import viser

from console import text
from console.panels.base import ConsoleContext, Panel, Snapshot, gate, running_task, set_content
from era_common.arms import FIRST_ARM, GrappleSpec, arm_spec, world_T_from
from era_common.client import pose_from_wxyz
from era_common.kinematics import inverse_kinematics
from era_common.rotations import rotation_angle
from era_common.wire import SimInfo

log = logging.getLogger("era.console")

EVENTS_LOOKED_AT = 50  # the last answer to a grapple command is looked for among this many events


class GrapplePanel(Panel):
    TAB = "Joints"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self._arm: str | None = None  # the arm the folder is shown for (None: hidden)
        self._capture_block: str | None = None  # Capture's reason as last gated (the status follows its changes)
        #: The fixture's capture frame at rest (4x4, world) and the envelope, by arm: P/sim/info's once it came,
        #: the registry's until then (the same numbers: the sim's registry is the console's).
        self._fixture: dict[str, tuple[np.ndarray, float, float]] = {}
        for name, ids in ctx.scene_model.arms.items():
            if ids.spec.grapple is not None:
                g: GrappleSpec = ids.spec.grapple
                self._fixture[name] = (
                    world_T_from(g.fixture_world_m, g.fixture_world_wxyz),
                    g.envelope_m,
                    g.envelope_deg,
                )
        self.folder = gui.add_folder("Grapple", visible=False)
        with self.folder:
            self.status = gui.add_html("")
            self.to_fixture_button = gui.add_button(
                "Ghost to the fixture",
                icon=viser.Icon.TARGET,
                hint="put the ghost and the sliders on the grasp of the fixture (solved on the ground; sends nothing: "
                "Apply joint targets sends it)",
            )
            self.to_fixture_button.on_click(lambda _e: self.ghost_to_fixture())
            self.to_fixture_note = gui.add_html("", visible=False)
            self.capture_button = gui.add_button(
                "Capture fixture",
                icon=viser.Icon.HAND_GRAB,
                hint="weld the probe to the client's grapple fixture where it stands (inside the envelope, from rest)",
            )
            self.capture_button.on_click(lambda _e: self.send("capture"))
            self.capture_note = gui.add_html("", visible=False)
            self.release_button = gui.add_button(
                "Release fixture", icon=viser.Icon.HAND_OFF, hint="let go of the client: the arm's joints under control"
            )
            self.release_button.on_click(lambda _e: self.send("release"))
            self.release_note = gui.add_html("", visible=False)

    # -- what may be sent ------------------------------------------------------------------------
    def world_T_fixture(self, arm: str, state: dict | None) -> np.ndarray:
        """The fixture's capture frame (4x4, world) where ``arm``'s telemetry (``state``'s ``client``) puts the
        client; at rest without it."""
        world_T_fixture, _, _ = self._fixture[arm]
        client = None if state is None else state.get("client")
        if client is None:
            return world_T_fixture
        world_T_client = pose_from_wxyz(client["position"], client["wxyz"])
        return self.ctx.scene_model.client.moved_from_rest(world_T_client) @ world_T_fixture

    def misalignment(self, arm: str, state: dict | None) -> tuple[float, float] | None:
        """``(distance m, angle deg)`` of ``arm``'s probe tip from the fixture: the onboard one
        (``P/arm/<arm>/tm/grapple``) once it came, else the ground's estimate from ``state`` (its joint states);
        None without either."""
        if arm not in self._fixture:
            return None
        grapple = self.ctx.client.grapple_state(arm=arm)
        if grapple is not None:
            off = grapple["misalignment"]
            return float(off["position_m"]), float(off["angle_deg"])
        if state is None:
            return None
        world_T_tip = pose_from_wxyz(state["tool"]["position"], state["tool"]["wxyz"])
        world_T_fixture = self.world_T_fixture(arm, state)
        distance_m = float(np.linalg.norm(world_T_tip[:3, 3] - world_T_fixture[:3, 3]))
        return distance_m, math.degrees(rotation_angle(world_T_tip[:3, :3], world_T_fixture[:3, :3]))

    def capture_block(self) -> str | None:
        """Why Capture may not be sent now (None: it may): module docstring."""
        ctx, arm = self.ctx, self.ctx.arm
        reason = ctx.selected_block()
        if reason is not None:
            return reason
        grapple = ctx.client.grapple_state(arm=arm)
        if grapple is not None and grapple["holding"]:
            return f"holding already: the {arm} arm holds the client (Release it first)"
        if grapple is not None and grapple.get("approach"):
            return f"the {arm} arm's onboard approach runs ({grapple['approach']}): it captures at its end"
        state = ctx.client.state(arm=arm)
        if state is None:
            return f"no telemetry from the {arm} arm yet"
        moving = ctx.rest_block(arm, "a capture")
        if moving is not None:
            return moving
        off = self.misalignment(arm, state)
        _, envelope_m, envelope_deg = self._fixture[arm]
        if off is not None and (off[0] > envelope_m or off[1] > envelope_deg):
            return (
                f"the probe is outside the envelope ({envelope_m * 1e3:g} mm, {envelope_deg:g}°) of the fixture: "
                f"move the {arm} arm onto it first"
            )
        return None

    def release_block(self) -> str | None:
        """Why Release may not be sent now (None: it may): module docstring."""
        ctx = self.ctx
        reason = ctx.selected_block()
        if reason is not None:
            return reason
        grapple = ctx.client.grapple_state(arm=ctx.arm)
        if grapple is not None and not grapple["holding"]:
            return f"the {ctx.arm} holds nothing: there is nothing to release"
        running = running_task(ctx.client.task())
        if running is not None:
            return (
                f"the {FIRST_ARM} arm runs a task ({running}): the {ctx.arm} arm keeps the client steady until "
                "it ends; abort it first"
            )
        return None

    def send(self, action: str) -> int | None:
        """Send the selected arm's ``tc/grapple`` ``action``; its ``seq``, None (nothing sent) while blocked."""
        reason = self.capture_block() if action == "capture" else self.release_block()
        if reason is not None or self.ctx.arm not in self._fixture:
            log.info("tc/grapple %s not sent: %s", action, reason or "the selected arm has no grapple")
            return None
        seq = self.ctx.client.grapple(action, arm=self.ctx.arm)
        log.info("sent %s tc/grapple %s seq %d", self.ctx.arm, action, seq)
        return seq

    def ghost_to_fixture(self) -> np.ndarray | None:
        """Put the selected arm's ghost on the grasp of the fixture (module docstring); the joints (rad), None
        when none was found (the note says why). Sends nothing."""
        ctx, arm = self.ctx, self.ctx.arm
        if arm not in self._fixture:
            return None
        spec = arm_spec(arm)
        state = ctx.client.state(arm=arm)
        ids = ctx.scene_model.arms[arm]
        with ctx.lock:
            seed = ctx.other_ghost_q.get(arm, np.asarray(spec.home_rad, dtype=float)).copy()
        try:
            q = inverse_kinematics(
                self.world_T_fixture(arm, state),
                q0=seed,
                tool_length_m=spec.grapple.length_m,
                world_T_base=spec.world_T_base(),
            )
        except (ValueError, RuntimeError) as exc:
            self._say_to_fixture(f"no grasp of the fixture found from the ghost: {exc}")
            return None
        if np.any(q < ids.joint_lower_rad) or np.any(q > ids.joint_upper_rad):
            self._say_to_fixture("the grasp of the fixture found lies outside the joint limits")
            return None
        self._say_to_fixture("")
        ctx.pose_arm_ghost(arm, q)
        log.info("%s ghost on the fixture's grasp: %s rad", arm, np.round(q, 4).tolist())
        return q

    def _say_to_fixture(self, words: str) -> None:
        set_content(
            self.to_fixture_note, f"<div style='font-size:13px;padding:0 8px;color:#f0c060'>{html.escape(words)}</div>"
        )
        if self.to_fixture_note.visible != bool(words):
            self.to_fixture_note.visible = bool(words)

    # -- what is shown ---------------------------------------------------------------------------
    def refresh_info(self, info: SimInfo) -> None:
        for arm in info.arms or ():
            if arm.grapple is not None and arm.name in self._fixture:
                g = arm.grapple
                self._fixture[arm.name] = (
                    world_T_from(g.fixture_position_m, g.fixture_wxyz),
                    float(g.envelope_m),
                    float(g.envelope_deg),
                )

    def _last_answer(self, arm: str) -> dict | None:
        key = arm_spec(arm).keys(self.ctx.client.keys.prefix).tc("grapple")
        for event in reversed(self.ctx.client.events(EVENTS_LOOKED_AT)):
            ref = event.get("ref") or {}
            if ref.get("key") == key and event.get("code") in ("accepted", "rejected"):
                return event
        return None

    def _status_html(self, arm: str) -> str:
        grapple = self.ctx.client.grapple_state(arm=arm)
        off = self.misalignment(arm, self.ctx.client.state(arm=arm))
        _, envelope_m, envelope_deg = self._fixture[arm]
        if off is None:
            where = "probe tip to fixture: no telemetry yet"
        else:
            inside = off[0] <= envelope_m and off[1] <= envelope_deg
            where = (
                f"probe tip to fixture {off[0] * 1e3:.1f} mm, {off[1]:.2f}° "
                f"({'inside' if inside else 'outside'} the {envelope_m * 1e3:g} mm, {envelope_deg:g}° envelope; "
                f"{'onboard' if grapple is not None else 'estimated on the ground'})"
            )
        answer = self._last_answer(arm)
        last = "none yet" if answer is None else f"{answer['code']}: {answer.get('message', '')}"
        return (
            f"<div id='era-grapple' data-arm='{html.escape(arm)}' style='font-size:12px;padding:0 8px 2px 8px'>"
            f"Grapple: <b>{html.escape(text.grapple_words(grapple))}</b> · {html.escape(where)}<br>"
            f"Last grapple answer: {html.escape(last)}</div>"
        )

    def refresh(self, snapshot: Snapshot) -> None:
        arm = self.ctx.arm
        shown = arm if arm in self._fixture else None
        if shown != self._arm:
            self._arm = shown
            self.folder.visible = shown is not None
            if shown is not None:
                set_content(self.status, self._status_html(shown))
        if shown is None:
            return
        capture_block = self.capture_block()
        gate((self.capture_button,), self.capture_note, capture_block)
        gate((self.release_button,), self.release_note, self.release_block())
        # The status at the text panels' rate, and at once when Capture turns on or off: a Capture on
        # beside "outside the envelope" from the refresh before would contradict it.
        if snapshot.text or capture_block != self._capture_block:
            set_content(self.status, self._status_html(shown))
        self._capture_block = capture_block
