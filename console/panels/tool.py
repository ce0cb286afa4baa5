"""The Tool tab: say where the tool tip goes, in the tool's, the tool camera's, the blanket's or the world's terms.

The tip is that of the tool in hand (``ConsoleContext.tool_length_m``, from ``P/tm/tool``: the cutter's
blade tip, the gripper's jaws, the inspector's lens), as onboard: a ``P/tc/tool_pose`` names that tip.
Three ways to move the ghost's tool tip (``console.jog`` holds the geometry): a 6-DOF handle at
the tip in the 3D view (its axes are the chosen jog frame's), jog buttons, and the keyboard while
the jog pad has focus (``console/static/console.js``: arrows and PageUp/PageDown move, with Shift
they turn, 1/2/3 pick the step; no key reaches viser's camera). Each solves inverse kinematics on
the ground from the ghost's joints (continuous with it), within the joint limits, and says what it
reached. The virtual fixture holds every move on the blanket at a depth, the blade square.

Nothing moves the arm until a send: **Send joint move** sends the ghost's joints as ``P/tc/joints``
(the arm goes exactly where the ghost is), **Send straight line** the ghost's tip pose as
``P/tc/tool_pose`` with ``path: "line"`` (from rest). The ghost itself is the Joints tab's: this
panel puts it on a new pose through ``ConsoleContext.pose_ghost``, and the sliders follow.
The jogs are the first arm's (its tool tip): with another arm selected they move the first arm's ghost
only, and both sends are off with the reason (``ConsoleContext.first_arm_block``).
"""

from __future__ import annotations

import json
import logging
import socket
import threading
from urllib.parse import parse_qs

import numpy as np
import viser

from console import text
from console.front_door import Handler, Request, drain_request, send_response
from console.jog import (
    JOG_FRAMES,
    JOG_STEPS,
    JOGS,
    JogFrames,
    Reach,
    jog_label,
    jogged,
    on_fixture,
    reach,
    square_error_rad,
)
from console.panels.base import ConsoleContext, Panel, Snapshot, gate, set_content
from era_common.arms import FIRST_ARM
from era_common.cut.params import MAX_SPEED_MPS, MIN_SPEED_MPS
from era_common.kinematics import JOINT_NAMES, forward_kinematics
from era_common.rotations import matrix_to_wxyz, rotation_angle, wxyz_to_matrix

log = logging.getLogger("era.console")

JOG_PATH = "/era/jog"
MOVE_ORDER = ("-x", "+x", "-y", "+y", "-z", "+z")
TURN_ORDER = ("-rx", "+rx", "-ry", "+ry", "-rz", "+rz")
STEP_LABELS = tuple(f"{m * 1e3:g} mm · {np.degrees(r):g}°" for m, r in JOG_STEPS)
HANDLE_SCALE = 0.25  # the handle's arrows (m)
HANDLE_FOLLOW_M, HANDLE_FOLLOW_RAD = 1e-5, 1e-5  # the handle is re-posed when the ghost moves this much
DEFAULT_LINE_SPEED_MPS = 0.02
DEFAULT_DEPTH_MM = 3.0  # the blanket's mid-plane (6 mm thick): where the autonomous cut runs

#: The jog pad: a focusable box; console.js turns its keys into ``JOG_PATH`` requests.
JOG_PAD_HTML = (
    "<div id='era-jogpad' tabindex='0' style='border:1px dashed #888;border-radius:6px;padding:6px 8px;"
    "font-size:12px;outline-offset:2px;cursor:pointer'>"
    "<b>Jog pad</b>: click here, then ←/→ x, ↑/↓ y, PgUp/PgDn z (Shift: turn), 1/2/3 step, Esc stops."
    "</div>"
)


class ToolPanel(Panel):
    TAB = "Tool"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self.frames = JogFrames(ctx.scene_model)
        self.blanket = ctx.scene_model.blanket
        self._lock = threading.RLock()  # one move of the ghost at a time (buttons, keys, handle)
        self._dragging = False
        self._handle_R: np.ndarray | None = None  # the handle's orientation as last posed (world)
        self._handle_tool_R: np.ndarray | None = None  # the ghost's tool orientation then
        self.last_reach: Reach | None = None
        self.reach_note = gui.add_html(text.reach_markdown(True, 0.0, 0.0, ()))
        self.readout = gui.add_html("")
        self.frame = gui.add_dropdown(
            "Jog frame",
            JOG_FRAMES,
            initial_value=JOG_FRAMES[0],
            hint="tool camera: as in its predicted picture (x right, y up, z out of it); tool: the blade-tip "
            "frame (the blade's edge along -x); blanket: u, v, normal; world: the arm base's",
        )
        self.frame.on_update(lambda _e: self._on_frame())
        self.step = gui.add_dropdown("Step", STEP_LABELS, initial_value=STEP_LABELS[1], hint="one jog's size")
        self.move = gui.add_button_group("Move", self._labels(MOVE_ORDER))
        self.move.on_click(lambda _e: self._on_button(self.move, MOVE_ORDER))
        self.turn = gui.add_button_group("Turn", self._labels(TURN_ORDER))
        self.turn.on_click(lambda _e: self._on_button(self.turn, TURN_ORDER))
        self.pad = gui.add_html(JOG_PAD_HTML)
        self.fixture = gui.add_checkbox(
            "Fixture: on the blanket",
            False,
            hint="every move keeps the blade tip on the blanket at the depth below, the blade square to it",
        )
        self.fixture.on_update(lambda _e: self._on_fixture())
        self.depth_mm = gui.add_number(
            "Depth (mm)",
            DEFAULT_DEPTH_MM,
            min=-200.0,
            max=round(self.blanket.thickness * 1e3, 3),
            step=0.1,
            hint="below the blanket's outer surface, positive into the material (negative: a stand-off)",
        )
        self.depth_mm.on_update(lambda _e: self._on_fixture())
        self.show_handle = gui.add_checkbox("Tool handle", True, hint="drag the ghost's blade tip in the 3D view")
        self.show_handle.on_update(lambda _e: setattr(self.handle, "visible", bool(self.show_handle.value)))
        self.send_joints = gui.add_button(
            "Send joint move",
            icon=viser.Icon.SEND,
            hint="P/tc/joints with the ghost's joints: the arm goes where it is",
        )
        self.send_joints.on_click(lambda _e: self.send_joint_move())
        self.line_speed_mm_s = gui.add_number(
            "Line speed (mm/s)",
            DEFAULT_LINE_SPEED_MPS * 1e3,
            min=MIN_SPEED_MPS * 1e3,
            max=MAX_SPEED_MPS * 1e3,
            step=1.0,
        )
        self.send_line = gui.add_button(
            "Send straight line",
            icon=viser.Icon.ARROW_RIGHT,
            hint="P/tc/tool_pose, path line: the blade tip straight to the ghost's, from rest",
        )
        self.send_line.on_click(lambda _e: self.send_line_move())
        self.line_note = gui.add_html("", visible=False)  # why only the line is disabled (the arm moves)
        self.command_note = gui.add_html("", visible=False)  # why both sends are disabled
        world_T_tool = self._fk(ctx.ghost_q)
        self.handle = ctx.server.scene.add_transform_controls(
            "/tool_handle", scale=HANDLE_SCALE, depth_test=False, position=world_T_tool[:3, 3]
        )
        self.handle.on_update(self._on_handle)
        self._pose_handle(world_T_tool)

    def _fk(self, q) -> np.ndarray:
        """``world_T_tool`` at ``q`` (rad): the tip of the tool in hand (``ConsoleContext.tool_length_m``)."""
        return forward_kinematics(q, self.ctx.tool_length_m)

    # -- what the operator asks for ------------------------------------------------------------
    def _labels(self, order) -> tuple[str, ...]:
        return tuple(jog_label(self.frame.value, JOGS[n]) for n in order)

    def _on_frame(self) -> None:
        self.move.options = self._labels(MOVE_ORDER)
        self.turn.options = self._labels(TURN_ORDER)
        self._pose_handle(self._fk(self.ctx.ghost_q))

    def _on_button(self, group: viser.GuiButtonGroupHandle, order) -> None:
        labels = self._labels(order)
        if group.value in labels:
            self.jog(order[labels.index(group.value)])

    def set_step(self, index: int) -> None:
        """Pick the jog step ``index`` (0 smallest) of ``JOG_STEPS``."""
        self.step.value = STEP_LABELS[index]

    def jog(self, name: str) -> Reach:
        """Move the ghost's tip by one step of the jog ``name`` (``+x`` .. ``-rz``) in the chosen frame."""
        with self._lock:
            q = self.ctx.ghost_q
            world_T_tool = self._fk(q)
            axes = self.frames.world_R_frame(self.frame.value, world_T_tool)
            step = JOG_STEPS[STEP_LABELS.index(self.step.value)]
            return self._move_ghost(world_T_tool, jogged(world_T_tool, axes, JOGS[name], step), q)

    def _on_fixture(self) -> None:
        if self.fixture.value:  # onto the fixture at once, from where the ghost is
            with self._lock:
                q = self.ctx.ghost_q
                world_T_tool = self._fk(q)
                self._move_ghost(world_T_tool, world_T_tool, q, partial=False)  # all of the way, or not at all

    def _on_handle(self, event: viser.TransformControlsEvent) -> None:
        """viser's callback for a browser's drag of the handle: its start, each move and its end (the
        callbacks run in a thread pool, maybe out of order: the refresh puts the handle back on the
        ghost if an end came before the last move)."""
        if event.phase == "start":
            with self._lock:
                self._dragging = True
        elif event.phase == "end":
            self._on_drag_end()
        else:
            self._on_drag()

    def _on_drag(self) -> None:
        """The handle moved (a browser's drag): the tool follows it, by its pose's change since posed."""
        with self._lock:
            if self._handle_R is None:
                return
            q = self.ctx.ghost_q
            asked = np.eye(4)
            asked[:3, 3] = np.asarray(self.handle.position, dtype=float)
            handle_R = wxyz_to_matrix(self.handle.wxyz)
            asked[:3, :3] = handle_R @ (self._handle_R.T @ self._handle_tool_R)
            self._move_ghost(self._fk(q), asked, q, repose_handle=False)

    def drag_handle_to(self, world_p_m, world_q_wxyz=None) -> Reach | None:
        """What a browser's drag of the handle to this pose does (its start, its move, its end), for
        scripts and tests; ``world_q_wxyz`` default: the handle's orientation as it is."""
        with self._lock:
            self._dragging = True
            self.handle.position = tuple(float(v) for v in world_p_m)
            if world_q_wxyz is not None:
                self.handle.wxyz = tuple(float(v) for v in world_q_wxyz)
            self._on_drag()
            found = self.last_reach
            self._on_drag_end()
            return found

    def _on_drag_end(self) -> None:
        with self._lock:
            self._dragging = False
            self._pose_handle(self._fk(self.ctx.ghost_q))  # back on the ghost's tip, where it stopped

    def _move_ghost(
        self, world_T_from, world_T_asked, q_from, repose_handle: bool = True, partial: bool = True
    ) -> Reach:
        """Solve for ``world_T_asked`` (through the fixture when it is on) and put the ghost there, or
        as far as it reaches; say what it reached."""
        held = ""
        if self.fixture.value:
            on = on_fixture(world_T_asked, self.blanket, float(self.depth_mm.value) * 1e-3)
            moved_m = float(np.linalg.norm(on[:3, 3] - world_T_asked[:3, 3]))
            if moved_m > 1e-6 or rotation_angle(on[:3, :3], world_T_asked[:3, :3]) > 1e-6:
                held = "the fixture held it on the blanket, the blade square"
            world_T_asked = on
        found = reach(world_T_from, world_T_asked, q_from, partial, self.ctx.tool_length_m)
        if np.abs(found.q_rad - q_from).max() > 0.0:
            self.ctx.pose_ghost(found.q_rad)
        self.last_reach = found
        limits = [JOINT_NAMES[i] for i in found.at_limit]
        set_content(self.reach_note, text.reach_markdown(found.reached, found.short_m, found.short_rad, limits, held))
        if repose_handle:
            self._pose_handle(self._fk(found.q_rad))
        return found

    def _pose_handle(self, world_T_tool: np.ndarray) -> None:
        """Put the handle on the ghost's tip, its axes the jog frame's."""
        with self._lock:
            world_R_frame = self.frames.world_R_frame(self.frame.value, world_T_tool)
            self._handle_R, self._handle_tool_R = world_R_frame, world_T_tool[:3, :3].copy()
            self.handle.position = tuple(world_T_tool[:3, 3].tolist())
            self.handle.wxyz = tuple(matrix_to_wxyz(world_R_frame).tolist())

    # -- sending -------------------------------------------------------------------------------
    def send_joint_move(self) -> int | None:
        """Send the ghost's joints as ``P/tc/joints``; None (nothing sent) while commands are blocked or
        another arm is selected (the jogs are the first arm's ghost's)."""
        reason = self.ctx.first_arm_block()
        if reason is not None:
            log.info("tc/joints not sent from the Tool tab: %s", reason)
            return None
        return self.ctx.send_ghost()

    def send_line_move(self) -> int | None:
        """Send the ghost's tip pose as ``P/tc/tool_pose`` with ``path: "line"``; None while blocked."""
        reason = self._line_block()
        if reason is not None:
            log.info("tc/tool_pose not sent: %s", reason)
            return None
        world_T_tool = self._fk(self.ctx.ghost_q)
        speed_mps = float(self.line_speed_mm_s.value) * 1e-3
        seq = self.ctx.client.move_tool(
            world_T_tool[:3, 3], matrix_to_wxyz(world_T_tool[:3, :3]), path="line", speed=speed_mps
        )
        log.info("sent tc/tool_pose line seq %d at %.3f m/s", seq, speed_mps)
        return seq

    def _line_block(self) -> str | None:
        """Why no straight line may be sent now: a reason no command may be sent, or ``_motion_block``."""
        return self.ctx.command_block() or self.ctx.first_arm_block() or self._motion_block()

    def _motion_block(self) -> str | None:
        """Why the arm may not be at rest when a line sent now reaches it (a line starts from rest)."""
        return self.ctx.rest_block(FIRST_ARM, "a straight line")

    # -- the keys' route -----------------------------------------------------------------------
    def routes(self) -> dict[str, Handler]:
        return {JOG_PATH: self.serve_jog}

    def serve_jog(self, sock: socket.socket, request: Request) -> None:
        """``GET JOG_PATH?client=<id>&move=<jog>`` or ``&step=<0..2>`` (the jog pad's keys)."""
        drain_request(sock, request.head_bytes)
        status, answer = self.jog_request(parse_qs(request.query))
        send_response(sock, status, json.dumps(answer).encode(), "application/json")

    def jog_request(self, query: dict[str, list[str]]) -> tuple[str, dict]:
        """Act on a jog pad request: (HTTP status, JSON answer)."""
        try:
            client_id = int(query["client"][0])
        except (KeyError, IndexError, ValueError):
            return "400 Bad Request", {"error": "expected ?client=<integer>&move=<jog> or &step=<0..2>"}
        if client_id not in self.ctx.server.get_clients():
            return "404 Not Found", {"error": f"no tab with client id {client_id}"}
        if "step" in query:
            index = query["step"][0]
            if index not in {str(i) for i in range(len(JOG_STEPS))}:
                return "400 Bad Request", {"error": f"step must be 0..{len(JOG_STEPS) - 1}"}
            self.set_step(int(index))
            return "200 OK", {"step": self.step.value}
        move = query.get("move", [""])[0]
        if move not in JOGS:
            return "400 Bad Request", {"error": f"move must be one of {', '.join(JOGS)}"}
        found = self.jog(move)
        return "200 OK", {"move": move, "frame": self.frame.value, "step": self.step.value, "reached": found.reached}

    # -- refresh -------------------------------------------------------------------------------
    def refresh(self, snapshot: Snapshot) -> None:
        ctx = self.ctx
        block = ctx.command_block() or ctx.first_arm_block()
        gate((self.send_joints,), self.command_note, block)  # the note below both sends says it for both
        motion = None if block is not None else self._motion_block()
        if self.send_line.disabled != (block is not None or motion is not None):
            self.send_line.disabled = block is not None or motion is not None
        gate((), self.line_note, motion)  # the line's own reason, beside it
        with self._lock:
            world_T_tool = self._fk(ctx.ghost_q)
            if not self._dragging and self._handle_R is not None:
                moved_m = float(np.linalg.norm(np.asarray(self.handle.position) - world_T_tool[:3, 3]))
                turned = rotation_angle(world_T_tool[:3, :3], self._handle_tool_R)
                if moved_m > HANDLE_FOLLOW_M or turned > HANDLE_FOLLOW_RAD:
                    self._pose_handle(world_T_tool)  # the ghost moved otherwise: sliders, a stop, a cut
        if snapshot.text:
            set_content(self.readout, self._readout(world_T_tool, snapshot.state))

    def _readout(self, world_T_tool: np.ndarray, state: dict | None) -> str:
        b = self.blanket
        uvn = b.to_plane(world_T_tool[:3, 3])
        depth_mm = (b.thickness / 2 - uvn[2]) * 1e3
        arm = None
        if state is not None:
            tool = state.get("tool") or {}
            arm_p, arm_R = np.asarray(tool["position"], dtype=float), wxyz_to_matrix(tool["wxyz"])
            arm = (
                float(np.linalg.norm(world_T_tool[:3, 3] - arm_p)) * 1e3,
                float(np.degrees(rotation_angle(world_T_tool[:3, :3], arm_R))),
            )
        square_deg = float(np.degrees(square_error_rad(world_T_tool[:3, :3], b)))
        on_outline = abs(uvn[0]) <= b.size[0] / 2 and abs(uvn[1]) <= b.size[1] / 2
        return text.tool_readout_markdown(world_T_tool[:3, 3], uvn * 1e3, depth_mm, square_deg, arm, on_outline)
