"""Always in view, whatever tab is open: the status banner, Stop (and Esc), the arm and the camera panes.

The camera panes are the page script's (``console/static/console.js``, loaded by
``BOOTSTRAP_HTML``, fed by ``console.frame_channel``); this panel feeds them the sim's camera
settings, says on a tool camera's pane when its tool is not in hand (the pane then holds no picture:
``FrameHub.set_note``), and draws the telemetered arm in the 3D view.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import viser

from console import text
from console.page import BOOTSTRAP_HTML
from console.panels.base import ConsoleContext, Panel, Snapshot, gate, set_content
from console.prediction import camera_settings
from era_common.cameras import not_in_hand_words
from era_common.client import pose_from_wxyz
from era_common.tools import TOOL_NAMES
from era_common.wire import SimInfo

log = logging.getLogger("era.console")

TELEMETRY_LOST_S = 2.0  # no joint state for this long (beyond the delay) raises the banner
POSE_RESOLUTION_RAD = 1e-5  # 0.05 mm at the 5 m tip: smaller changes are not drawn
#: The client satellite's motion on its latch (m or rad) below which it is not drawn again: a tenth of a
#: millimetre is no pixel in the 3D view; a cut's reaction moves it about that much (bench_client.py).
CLIENT_RESOLUTION = 1e-4


class AlwaysInView(Panel):
    """Banner (telemetry live or lost, who holds command), Stop, the telemetered arm, the camera panes."""

    TAB = None

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self._lost: bool | None = None
        self._unshown_cameras: set = set()  # cameras the sim has and this console has no pane for
        self._client_drawn: np.ndarray | None = None  # the client pose drawn: position (3) and wxyz (4)
        self.banner = gui.add_html(self._banner_html(None), order=0)
        gui.add_html(BOOTSTRAP_HTML, order=1)  # loads console/static/console.js: camera panes, keys
        self.stop_button = gui.add_button(
            "Stop (Esc)",
            icon=viser.Icon.HAND_STOP,
            color="red",
            hint="hold every arm where it is and cancel any task (P/tc/stop); accepted from any operator",
            order=2,
        )
        self.stop_button.on_click(lambda event: self.stop_arm(event))
        self.stop_note = gui.add_html("", visible=False, order=2.1)  # why Stop is disabled (a replay)
        self.stop_command = gui.add_command(
            "Stop the arm", description="hold every arm where it is; cancels any task", hotkey="escape"
        )
        self.stop_command.on_trigger(lambda event: self.stop_arm(event))
        self.show_tool_cameras(ctx.tool_in_hand)

    def show_tool_cameras(self, in_hand: str | None) -> None:
        """Each tool camera's pane live while its tool is ``in_hand`` (``P/tm/tool``), else blank with a
        note saying where the camera is: its frames stop with the tool's release, and the last one
        must not stay on screen as if it were live."""
        for camera in self.ctx.scene_model.cameras:
            if camera.tool is None:
                continue
            if camera.mounted(in_hand):
                self.ctx.frames.set_note(camera.name, "")
            else:
                self.ctx.frames.set_note(camera.name, not_in_hand_words(camera), blank=True)

    def stop_arm(self, event=None) -> None:
        """Stop (button or Esc): accepted from any operator; the event names who sent it. Nothing in a
        replay (``ConsoleContext.stop_block``)."""
        reason = self.ctx.stop_block()
        if reason is not None:
            log.info("Stop not sent: %s", reason)
            return
        seq = self.ctx.client.stop()
        who = getattr(getattr(event, "client", None), "client_id", None)
        log.info("sent tc/stop seq %d (browser client %s)", seq, who)
        for hook in self.ctx.on_stop:
            hook()

    def _banner_html(self, age_s: float | None, since_s: float | None = None) -> str:
        ctx = self.ctx
        command = text.command_words(ctx.authority.holder, ctx.client.operator)
        command += f" · tool in hand: {ctx.tool_in_hand or 'none (changing)'}"
        replay = None if ctx.replay is None else ctx.replay | {"status": ctx.replay_status}
        waiting = text.waiting_words(ctx.client.procedure(), ctx.client.task(), time.time())
        return text.banner_html(age_s, since_s, command, replay, waiting)

    def refresh_info(self, info: SimInfo) -> None:
        ctx = self.ctx
        panes = {c.name for c in ctx.scene_model.cameras}
        unshown = {c.name for c in info.cameras or ()} - panes - self._unshown_cameras
        if unshown:  # a sim with cameras this console's model lacks: say so once, not drop them silently
            self._unshown_cameras |= unshown
            log.warning("the sim has cameras %s that this console has no pane for", sorted(unshown, key=str))
        settings = camera_settings(info, ctx.prediction.camera)
        if settings:
            ctx.prediction.configure(**settings)  # the sim's camera size, field of view and rendering

    def _draw_client(self, client: dict | None) -> None:
        """Pose the client satellite (and its blanket) where ``P/tm/joint_states`` ``client`` says, once it
        moved more than ``CLIENT_RESOLUTION`` from where it was drawn (validated by the client library)."""
        if client is None:
            return
        pose = np.array([*client["position"], *client["wxyz"]], dtype=float)
        if self._client_drawn is not None and np.abs(pose - self._client_drawn).max() <= CLIENT_RESOLUTION:
            return
        self._client_drawn = pose
        self.ctx.scene.set_client(pose_from_wxyz(pose[:3], pose[3:]))

    def refresh(self, snapshot: Snapshot) -> None:
        ctx, since = self.ctx, snapshot.since_joint_states_s
        tool = ctx.client.latest("tool")
        in_hand = None if tool is None else tool.get("in_hand")
        # Only a tool this console's model has (a stranger's P/tm/tool may name anything).
        if tool is not None and in_hand != ctx.tool_in_hand and (in_hand is None or in_hand in TOOL_NAMES):
            ctx.tool_in_hand = in_hand
            ctx.scene.set_tool_in_hand(in_hand)  # drawn on the flange, the others in their slots
            self.show_tool_cameras(in_hand)
        lost = snapshot.state is None or since is None or since > TELEMETRY_LOST_S
        ctx.telemetry_live = not lost
        if snapshot.text or lost != self._lost:
            self._lost = lost
            set_content(self.banner, self._banner_html(None if lost else ctx.client.telemetry_age(), since))
        gate((self.stop_button,), self.stop_note, ctx.stop_block())
        if snapshot.state is not None:
            q = np.array(snapshot.state["position"])
            if ctx.drawn_q is None or np.abs(q - ctx.drawn_q).max() > POSE_RESOLUTION_RAD:
                # Only a visible change costs a scene update (a still arm sends none).
                ctx.drawn_q = q
                ctx.scene.set_arm(q)
            self._draw_client(snapshot.state.get("client"))
        ctx.frustums.update(snapshot.wall_s)
