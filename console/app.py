"""The ground operator's console: a viser web app over ``TeleopClient`` (no private channel).

Layout (one shared GUI: every browser tab shows the same state, units included), one panel class
each (``console/panels/``), in the order of ``ConsoleApp.PANELS``:
    * always in view, whatever tab is open (``AlwaysInView``): the status banner (telemetry live /
      lost, age, who holds command), the Stop button (also the Esc key, from any tab: every arm), and the
      camera panes over the 3D view (``console/static/console.js``, fed outside viser: ``console.frame_channel``);
      under Stop the Arm selector and each arm's state in a line (``ArmsPanel``: the Joints sliders, the
      ghost, Take command and the Grapple folder act on the arm selected; the first arm's tasks need it);
    * in a replay only (``ReplayPanel``): play/pause, speed and a timeline, under Stop;
    * tabs: **Operate** (task state and phase, cut line, Start autonomous cut, Abort; the wrist
      force/torque sensor: ``WrenchPanel``), **Joints** (the holder's Capture and Release while it is
      selected: ``GrapplePanel``;
      six sliders in degrees or radians beside the telemetered angles; the translucent ghost arm
      follows them at once: the predictive display), **Tool** (the tool box and Change tool, with its
      preview on the ghost: ``ToolsPanel``; the flaps and Fold, with its preview: ``FoldPanel``;
      Cartesian jogs, keys and a handle that move the ghost's
      tool tip in the tool camera's, the tool's, the blanket's or the world's frame; a virtual fixture
      on the blanket; send as a joint move or a straight line), **Procedure**
      (build, check, upload and supervise a servicing procedure: ``ProcedurePanel``), **Link**
      (editable delays, telemetry age, commands in flight, telemetry dropped as malformed),
      **Events** (and the flight recorder: ``console.record_panel``), **Authority**.

The page is served through ``console.front_door`` (one public port: viser behind it on a private
loopback port, the console's own routes under ``/era/``). A refresh thread (``REFRESH_HZ``)
drives the scene and the widgets from the client's latest state, one ``Snapshot`` for every panel,
so viser's batching never sees more than one update per node per frame. Text and markup are
``console.text``'s; viser's and websockets' internals, ``console.viser_compat``'s.
"""

from __future__ import annotations

import contextlib
import io
import logging
import threading
import time

import viser

from console.frame_channel import FrameHub
from console.front_door import FrontDoor
from console.frustums import CameraFrustums
from console.page import page_routes
from console.panels.always import TELEMETRY_LOST_S, AlwaysInView
from console.panels.arms import ArmsPanel
from console.panels.authority import AuthorityPanel
from console.panels.base import REFRESH_HZ, TEXT_EVERY, ConsoleContext, Panel, Snapshot
from console.panels.events import EventsPanel
from console.panels.fold import FoldPanel
from console.panels.grapple import GrapplePanel
from console.panels.in_flight import InFlightPanel
from console.panels.joints import JointsPanel
from console.panels.link import LinkPanel
from console.panels.operate import OperatePanel
from console.panels.procedure import ProcedurePanel
from console.panels.replay import ReplayPanel
from console.panels.tool import ToolPanel
from console.panels.tools import ToolsPanel
from console.panels.wrench import WrenchPanel
from console.prediction import PREDICTED_NAME, PredictedView
from console.scene import ConsoleScene
from console.tab_cost import TAB_GL_PATH, TabCost
from console.text import joint_table
from console.units import DEGREES, RADIANS
from console.viser_compat import cut_off_browsers
from console.workspace import WorkspaceCloud
from era_client import BadReply, TeleopClient
from era_common.cli import ShutdownSteps
from era_common.model import SceneModel

__all__ = [
    "DEGREES",
    "RADIANS",
    "REFRESH_HZ",
    "TELEMETRY_LOST_S",
    "ConsoleApp",
    "joint_table",
]

log = logging.getLogger("era.console")

VISER_STOP_WAIT_S = 0.5  # how long close() waits for viser's own stop
PREDICT_PERIOD_S = 0.2  # the predicted view renders at most 5 times a second (each render ~25 ms of CPU)
TABS_ORDER = 3  # the tabs come after the banner (0), the page script's loader (1) and Stop (2)
INFO_PERIOD_S = 5.0  # P/sim/info is asked for this often (every second while a panel waits for a first)


class ConsoleApp:
    """The console on a viser server.

    Args:
        client: the ground client (the console's only link to the sim).
        host, port: where viser serves (default loopback only).
        scene_model: the MJCF scene (the same the sim loads).
    """

    #: The panels, in the order they are built: the always-in-view one, then the tabs' (a tab's panels
    #: in their order). A new panel is one module in console/panels/ and one line here.
    PANELS: tuple[type[Panel], ...] = (
        AlwaysInView,
        ArmsPanel,
        InFlightPanel,
        ReplayPanel,
        OperatePanel,
        WrenchPanel,
        GrapplePanel,
        JointsPanel,
        ToolsPanel,
        FoldPanel,
        ToolPanel,
        ProcedurePanel,
        LinkPanel,
        EventsPanel,
        AuthorityPanel,
    )

    def __init__(
        self, client: TeleopClient, host: str = "127.0.0.1", port: int = 8080, scene_model: SceneModel | None = None
    ):
        self.client = client
        self.scene_model = scene_model or SceneModel()
        # viser on a private loopback port; the public one is the front door's (console.front_door).
        with contextlib.redirect_stdout(io.StringIO()):  # viser prints its private address: not the user's
            self.server = viser.ViserServer(host="127.0.0.1", port=0, label="ERA teleop console", verbose=False)
        self.frames = FrameHub(client, tuple(c.name for c in self.scene_model.cameras), local=(PREDICTED_NAME,))
        predicted_pane = {"name": PREDICTED_NAME, "label": "tool camera, predicted", "predicted": True}
        routes = page_routes(self.frames, self.scene_model.cameras, (predicted_pane,))
        self.tab_cost = TabCost(self.server)
        routes[TAB_GL_PATH] = self.tab_cost.serve
        try:
            self.front_door = FrontDoor(host, port, ("127.0.0.1", self.server.get_port()), routes)
        except OSError:
            self.frames.close()
            self.server.stop()
            raise
        self.server.gui.configure_theme(
            show_share_button=False, control_width="large", dark_mode=True, brand_color=(212, 160, 50)
        )
        self.scene = ConsoleScene(self.server, self.scene_model)
        # The tool camera as it will see the scene at the ghost pose, rendered in a process of its own.
        prediction = PredictedView(
            self.scene_model,
            lambda meta, jpeg: self.frames.put_frame(PREDICTED_NAME, meta, jpeg),
            on_error=lambda reason: self.frames.set_note(PREDICTED_NAME, f"no prediction: {reason}"),
            min_interval_s=PREDICT_PERIOD_S,  # the first change after a quiet spell renders at once
        )
        self.ctx = ConsoleContext(
            client=client,
            server=self.server,
            scene_model=self.scene_model,
            scene=self.scene,
            frames=self.frames,
            prediction=prediction,
            # Off by default: each thumbnail is a scene update, and with software WebGL each costs a 3D frame.
            frustums=CameraFrustums(self.server, client, self.scene_model, visible=False),
            workspace=WorkspaceCloud(self.server, self.scene_model),
        )
        client.add_listener(self.ctx.observe_rest)
        self.panels = self._build_panels()
        for panel in self.panels:
            for path, handler in panel.routes().items():
                self.front_door.add_route(path, handler)
        self.always: AlwaysInView = self.panel(AlwaysInView)
        self.arms: ArmsPanel = self.panel(ArmsPanel)
        self.grapple: GrapplePanel = self.panel(GrapplePanel)
        self.operate: OperatePanel = self.panel(OperatePanel)
        self.joints: JointsPanel = self.panel(JointsPanel)
        self.tool: ToolPanel = self.panel(ToolPanel)
        self.tools: ToolsPanel = self.panel(ToolsPanel)
        self.fold: FoldPanel = self.panel(FoldPanel)
        self.procedure: ProcedurePanel = self.panel(ProcedurePanel)
        self.wrench: WrenchPanel = self.panel(WrenchPanel)
        self.link: LinkPanel = self.panel(LinkPanel)
        self.events: EventsPanel = self.panel(EventsPanel)
        self.authority: AuthorityPanel = self.panel(AuthorityPanel)
        self.replay: ReplayPanel = self.panel(ReplayPanel)
        self._tick = 0
        self._thread = threading.Thread(target=self._refresh_loop, name="console-refresh", daemon=True)
        self._thread.start()

    def _build_panels(self) -> list[Panel]:
        """Each panel of ``PANELS``: the always-in-view ones above the tab group, the others in their tab."""
        panels = [cls(self.ctx) for cls in self.PANELS if cls.TAB is None]
        tab_group = self.server.gui.add_tab_group(order=TABS_ORDER)
        tabs: dict[str, viser.GuiTabHandle] = {}
        for cls in self.PANELS:
            if cls.TAB is None:
                continue
            if cls.TAB not in tabs:
                tabs[cls.TAB] = tab_group.add_tab(cls.TAB)
            with tabs[cls.TAB]:
                panels.append(cls(self.ctx))
        return panels

    def panel(self, cls: type[Panel]) -> Panel:
        """The console's panel of class ``cls``."""
        return next(p for p in self.panels if isinstance(p, cls))

    @property
    def port(self) -> int:
        """The public web port (the front door's)."""
        return self.front_door.port

    @property
    def url(self) -> str:
        host = self.front_door.host
        return f"http://{f'[{host}]' if ':' in host else host}:{self.port}"

    @property
    def is_running(self) -> bool:
        """The refresh thread runs (until ``close``: no sample, however odd, ends it)."""
        return self._thread.is_alive()

    # The widgets scripts and tests read most, by their old names.
    banner = property(lambda self: self.always.banner)
    gizmo = property(lambda self: self.operate.gizmo)
    task_progress = property(lambda self: self.operate.task_progress)
    sliders = property(lambda self: self.joints.sliders)
    joint_readout = property(lambda self: self.joints.joint_readout)
    rejected_log = property(lambda self: self.link.rejected_log)
    event_log = property(lambda self: self.events.event_log)
    authority_status = property(lambda self: self.authority.status)

    def close(self) -> None:
        """Stop the refresh thread, the panels and viser: well under a second, browsers open."""
        steps = ShutdownSteps("console", log)
        self.ctx.closing.set()
        with contextlib.suppress(ValueError):  # (closed before)
            self.ctx.client.remove_listener(self.ctx.observe_rest)  # the client can outlive this console
        with steps("refresh thread"):
            self._thread.join(timeout=2.0)
        with steps("panels"):
            for panel in self.panels:
                panel.close()
        for name, part in (
            ("prediction", self.ctx.prediction),
            ("frustums", self.ctx.frustums),
            ("workspace", self.ctx.workspace),
            ("frames", self.frames),
            ("front door", self.front_door),
            ("tab cost", self.tab_cost),
        ):
            with steps(name):
                part.close()
        with steps("browsers"):
            cut_off_browsers(self.server)
        # viser's stop can still wait seconds on a socket the cut-off could not reach (a browser's
        # half-open one): give it VISER_STOP_WAIT_S, then leave the rest to the process exit (its
        # threads are daemons; the sockets close with the process).
        with steps("viser"):
            stopper = threading.Thread(target=self.server.stop, name="viser-stop", daemon=True)
            stopper.start()
            stopper.join(timeout=VISER_STOP_WAIT_S)
        if stopper.is_alive():
            log.info("viser still closing browser connections after %.1f s: left to the exit", VISER_STOP_WAIT_S)
        steps.done()

    # -- refresh -----------------------------------------------------------------------------
    def _refresh_loop(self) -> None:
        period = 1.0 / REFRESH_HZ
        next_info = 0.0
        while not self.ctx.closing.wait(period):
            try:
                now = time.monotonic()
                if now >= next_info:
                    next_info = now + (INFO_PERIOD_S if all(p.info_settled for p in self.panels) else 1.0)
                    self._refresh_info()
                self._refresh()
            except Exception:  # the refresh thread must survive anything a sample holds
                log.exception("console refresh failed")

    def _refresh_info(self) -> None:
        try:
            info = self.client.sim_info(timeout=0.5)
        except TimeoutError:
            return
        except BadReply as exc:  # a stranger's answer on P/sim/info: never shown as the sim's
            log.warning("P/sim/info reply ignored: %s", exc)
            return
        for panel in self.panels:
            panel.refresh_info(info)

    def _refresh(self) -> None:
        self._tick += 1
        snapshot = Snapshot(
            tick=self._tick,
            text=self._tick % TEXT_EVERY == 0,
            wall_s=time.time(),
            state=self.client.state(),
            since_joint_states_s=self.client.since_last("joint_states"),
        )
        for panel in self.panels:
            panel.refresh(snapshot)
