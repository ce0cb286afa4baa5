"""Camera frames to the page outside viser's message queue: a websocket per browser tab.

``FrameHub`` learns of each frame the client stores (a ``TeleopClient`` listener, on Zenoh's
thread: it only bumps a counter) and wakes the senders. Each browser tab opens one websocket on
``FRAMES_PATH`` (same origin as the page: ``console.front_door``); its sender thread sends, per
camera, the newest frame it has not sent yet, and at most ``WINDOW`` messages the page has not
acknowledged (the page answers each message with a text ``ack``). A busy tab therefore skips
frames instead of finding seconds of them queued in socket buffers, and never holds up another
tab or the console.

Wire format of one binary message (console → page), documented in ``docs/protocol.md``:
    4 bytes  big-endian length N of the header
    N bytes  UTF-8 JSON header: the frame's attachment as the sim sent it (``seq``, ``stamp``,
             ``width``, ...), plus ``camera`` (its name), ``age_s`` (the frame's telemetry age
             when the console handed it over, so the page needs no clock of its own) and
             ``received_s`` (console wall time of its arrival)
    rest     the JPEG bytes exactly as they came down the link; empty when the attachment says
             ``unchanged`` and the page has these bytes already (it keeps its image, and refreshes
             age and rate)

The console never decodes or re-encodes a frame. ``latest_jpeg`` serves a camera's latest JPEG
at ``/era/camera/<name>.jpg`` for scripts and checks.
"""

from __future__ import annotations

import json
import logging
import socket
import struct
import threading
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.server import ServerConnection

from console.front_door import Request, drain_request, send_response
from console.viser_compat import accept_websocket
from era_client import Frame, TeleopClient

log = logging.getLogger("era.console.frames")

FRAMES_PATH = "/era/frames"
HANDSHAKE_TIMEOUT_S = 5.0
WINDOW = 2  # messages sent and not acknowledged yet, per tab: bounds what waits in socket buffers
ACK = "ack"
HEADER_LENGTH = struct.Struct(">I")


def encode_frame(
    camera: str, meta: dict, jpeg: bytes, age_s: float, received_s: float, page_has_it: bool = False
) -> bytes:
    """One channel message: header length, JSON header, JPEG (see the module docstring).

    ``page_has_it``: the page holds these very bytes already (the last image sent it for this
    camera), so an ``unchanged`` frame goes without them.
    """
    header = dict(meta, camera=camera, age_s=round(age_s, 4), received_s=received_s)
    body = b"" if page_has_it and meta.get("unchanged") else jpeg
    raw = json.dumps(header, separators=(",", ":")).encode()
    return HEADER_LENGTH.pack(len(raw)) + raw + body


def decode_frame(message: bytes) -> tuple[dict, bytes]:
    """The header and JPEG of one channel message (``encode_frame``'s inverse; tests and tools)."""
    (length,) = HEADER_LENGTH.unpack_from(message)
    header = json.loads(message[HEADER_LENGTH.size : HEADER_LENGTH.size + length])
    return header, message[HEADER_LENGTH.size + length :]


def same_origin(request: Request) -> bool:
    """Whether a websocket request comes from a page of this console (its Origin names our Host).

    Browsers send ``Origin`` with every websocket; a page from another site could otherwise read
    the cameras through a browser that also has the console open. Clients without a browser send
    no Origin and are allowed, as everything on the console's port is.
    """
    origin = request.headers.get("origin")
    if origin is None:
        return True
    host = request.headers.get("host", "")
    return origin.split("://", 1)[-1].rstrip("/") == host


class FrameHub:
    """Wakes frame senders when the client stores a frame; the frames stay in the client.

    The console's own images (``put_frame``: the predicted tool view, rendered on the ground) travel
    the same channel under names of their own, listed in ``local`` at construction.
    """

    def __init__(self, client: TeleopClient, cameras: tuple[str, ...], local: tuple[str, ...] = ()):
        self.client = client
        self.cameras = cameras + local
        self.local = local
        self._local_frames: dict[str, Frame] = {}
        self._cond = threading.Condition()
        self._version = 0
        self._closed = False
        self._overlay: tuple[int, str] = (0, "")  # (version, JSON text message), see set_overlay
        self._notes: dict[str, str] = {}
        self._blank: set[str] = set()  # panes without a picture while their note stands (set_note)
        self._fresh_after: dict[str, float] = {}  # per pane: frames received before this (s) are not sent
        self._notes_message: tuple[int, str] = (0, "")  # (version, JSON text message), see set_note
        client.add_listener(self._on_telemetry)

    def close(self) -> None:
        self.client.remove_listener(self._on_telemetry)
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def set_overlay(self, overlay: dict) -> None:
        """What the page draws over the frames, world frame (m): ``{"line": [[x, y, z], [x, y, z]],
        "line_rgb": [r, g, b], "outline": [[x, y, z], ...] (closed), "cuts": [[[x, y, z], ...], ...]}``.

        Sent to every tab as one text message ``{"type": "overlay", ...}`` (before its next frame),
        only when it changed; the page projects it with each frame's own camera pose.
        """
        text = json.dumps({"type": "overlay", **overlay}, separators=(",", ":"))
        with self._cond:
            if text != self._overlay[1]:
                self._overlay = (self._overlay[0] + 1, text)
                self._version += 1
                self._cond.notify_all()

    def put_frame(self, name: str, meta: dict, jpeg: bytes) -> None:
        """Send ``jpeg`` (with ``meta``: at least ``seq``, ``stamp``, ``width``, ``height``) to every
        tab as camera ``name``, one of ``local``; the newest per name wins, as for the sim's."""
        if name not in self.local:
            raise ValueError(f"{name!r} is not one of this hub's local images {self.local}")
        with self._cond:
            self._local_frames[name] = Frame(name, jpeg, dict(meta), time.time())
            self._version += 1
            self._cond.notify_all()

    def latest(self, name: str) -> Frame | None:
        """The newest frame of a sim camera (from the client) or of a local image."""
        if name in self.local:
            with self._cond:
                return self._local_frames.get(name)
        return self.client.latest_frame(name)

    def set_note(self, name: str, text: str, blank: bool = False) -> None:
        """A line for pane ``name`` in place of its figures (e.g. why there is no prediction); "" clears it.

        ``blank``: the pane has no picture while the note stands (a tool's camera whose tool is not in
        hand): the page clears the image it holds and draws no frame of that camera until the note is
        cleared, so an old image is never shown as if live.

        Sent to every tab as one text message ``{"type": "notes", "notes": {name: text, ...}, "blank":
        [name, ...]}``.
        """
        with self._cond:
            if self._notes.get(name, "") == text and (name in self._blank) == (blank and bool(text)):
                return
            self._notes[name] = text
            if blank and text:
                self._blank.add(name)
            elif name in self._blank:
                self._blank.discard(name)
                self._fresh_after[name] = time.time()  # a frame from before (or during) the blank is old
            message = json.dumps(
                {"type": "notes", "notes": self._notes, "blank": sorted(self._blank)}, separators=(",", ":")
            )
            self._notes_message = (self._notes_message[0] + 1, message)
            self._version += 1
            self._cond.notify_all()

    def _on_telemetry(self, kind: str, _body: dict) -> None:
        if kind.startswith("camera/"):
            with self._cond:
                self._version += 1
                self._cond.notify_all()

    def wait(self, seen_version: int, timeout_s: float) -> int | None:
        """Block until a frame newer than ``seen_version`` came (or timeout); None once closed."""
        with self._cond:
            self._cond.wait_for(lambda: self._closed or self._version != seen_version, timeout_s)
            return None if self._closed else self._version

    def serve_websocket(self, sock: socket.socket, request: Request) -> None:
        """Route handler for ``FRAMES_PATH``: handshake, then send new frames until the tab leaves."""
        if not same_origin(request):
            drain_request(sock, request.head_bytes)
            send_response(sock, "403 Forbidden", b"camera frames are served to this console's own page only\n")
            return
        connection = accept_websocket(sock, HANDSHAKE_TIMEOUT_S)
        if connection is None:
            return
        try:
            self._send_frames(connection)
        except (ConnectionClosed, OSError, TimeoutError):
            pass
        finally:
            connection.close()

    def note(self, name: str) -> tuple[str, bool]:
        """Pane ``name``'s note ("" for none) and whether it is blank (``set_note``)."""
        with self._cond:
            return self._notes.get(name, ""), name in self._blank

    def _send_frames(self, connection: ServerConnection) -> None:
        sent_seq: dict[str, object] = {}
        sent_jpeg: dict[str, bytes] = {}  # the image the page holds, per camera
        version, in_flight, first, overlay_sent, notes_sent = -1, 0, 0, 0, 0
        while True:
            version = self.wait(version, timeout_s=1.0)
            if version is None:
                return
            # Cameras in turn, starting after the one that went first last time: fair under a window.
            order = self.cameras[first:] + self.cameras[:first]
            first = (first + 1) % len(self.cameras)
            for source, sent in ((self._overlay, overlay_sent), (self._notes_message, notes_sent)):
                text_version, text = source
                if text_version == sent:
                    continue
                while in_flight >= WINDOW:
                    if self._closed:
                        return
                    in_flight -= _wait_ack(connection)
                connection.send(text)
                in_flight += 1
                if source is self._overlay:
                    overlay_sent = text_version
                else:
                    notes_sent = text_version
            for camera in order:
                frame = self.latest(camera)
                old = frame is not None and frame.received_s < self._fresh_after.get(camera, 0.0)
                if camera in self._blank or old:
                    sent_jpeg.pop(camera, None)  # a blank pane draws none, nor an old one after: not sent
                    continue
                if frame is None or sent_seq.get(camera) == frame.meta.get("seq"):
                    continue
                while in_flight >= WINDOW:
                    if self._closed:
                        return
                    in_flight -= _wait_ack(connection)
                frame = self.latest(camera)  # the newest, after any wait for the page
                sent_seq[camera] = frame.meta.get("seq")
                has_it = sent_jpeg.get(camera) == frame.jpeg
                age_s = time.time() - float(frame.meta["stamp"])  # (a checked attachment, or our own image's)
                message = encode_frame(camera, frame.meta, frame.jpeg, age_s, frame.received_s, has_it)
                connection.send(message)
                sent_jpeg[camera] = frame.jpeg
                in_flight += 1
            while in_flight and (acks := _poll_acks(connection)):
                in_flight -= acks

    def serve_latest_jpeg(self, camera: str):
        """A route handler answering with ``camera``'s latest JPEG (404 before the first)."""

        def handler(sock: socket.socket, request: Request) -> None:
            drain_request(sock, request.head_bytes)
            frame = self.client.latest_frame(camera)
            if frame is None:
                send_response(sock, "404 Not Found", f"no frame from {camera} yet\n".encode())
                return
            send_response(sock, "200 OK", frame.jpeg, "image/jpeg", f"X-Era-Seq: {frame.meta.get('seq')}\r\n")

        return handler


def _acks(message) -> int:
    """1 for the page's acknowledgement, 0 for anything else (ignored)."""
    return 1 if message == ACK else 0


def _wait_ack(connection: ServerConnection, timeout_s: float = 1.0) -> int:
    """An acknowledgement within ``timeout_s`` (1), or none yet (0); raises once the page left."""
    try:
        return _acks(connection.recv(timeout=timeout_s))
    except TimeoutError:
        return 0


def _poll_acks(connection: ServerConnection) -> int:
    """Acknowledgements that already came, without waiting."""
    try:
        return _acks(connection.recv(timeout=0))
    except TimeoutError:
        return 0
