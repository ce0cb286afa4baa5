"""The console's one public HTTP port: viser's page relayed untouched, and the console's own routes.

viser serves its page and its websocket on one port and offers no way to add a route, and its
page applies every message in one queue that drains with the 3D view's frames (three per second
with software WebGL): camera images sent through it wait for the 3D view. So the console listens
on the public port itself (``FrontDoor``) and runs viser on a private loopback port behind it:

* a request under ``ROUTE_PREFIX`` (``/era/``) is the console's: static files, the camera frame
  channel (a websocket, ``console.frame_channel``), the latest JPEG of a camera;
* any other connection (viser's page, assets, websocket) is relayed byte for byte to viser.

Routing peeks at the request head (``MSG_PEEK``) without consuming it, so a relayed connection,
and a websocket handed to the ``websockets`` library, read the request themselves. One origin
for everything: the page can draw the frames into a canvas, a reverse proxy needs one rule, the
docker image one port. Each connection has a thread; ``close()`` shuts every socket down.
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from urllib.parse import unquote, urlsplit

log = logging.getLogger("era.console.http")

ROUTE_PREFIX = "/era/"
MAX_HEAD_BYTES = 16 * 1024
HEAD_TIMEOUT_S = 10.0  # a client that sends no request head in this time is dropped
RELAY_CHUNK_BYTES = 256 * 1024


@dataclass(frozen=True)
class Request:
    """The head of one HTTP request, as peeked (the bytes are still in the socket)."""

    method: str
    path: str  # URL path, percent-decoded, without the query
    query: str
    headers: dict[str, str]  # lower-case names
    head_bytes: int  # length of the head in the socket, through the blank line

    @property
    def is_websocket(self) -> bool:
        return self.headers.get("upgrade", "").lower() == "websocket"


#: A route handler owns the socket: it reads the request itself (nothing was consumed) and answers.
Handler = Callable[[socket.socket, Request], None]


def parse_head(raw: bytes) -> Request | None:
    """The request line and headers of ``raw`` (bytes up to the blank line), or None if malformed."""
    try:
        lines = raw.decode("latin-1").split("\r\n")
        method, target, _version = lines[0].split(" ", 2)
    except (UnicodeDecodeError, ValueError):
        return None
    headers = {}
    for line in lines[1:]:
        name, sep, value = line.partition(":")
        if sep:
            headers[name.strip().lower()] = value.strip()
    url = urlsplit(target)
    return Request(method.upper(), unquote(url.path), url.query, headers, len(raw))


def send_response(
    sock: socket.socket, status: str, body: bytes, content_type: str = "text/plain; charset=utf-8", extra: str = ""
) -> None:
    """Write one complete HTTP/1.1 response and close the connection (no keep-alive)."""
    head = (
        f"HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {len(body)}\r\n"
        f"Cache-Control: no-cache\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n{extra}\r\n"
    )
    with contextlib.suppress(OSError):
        sock.sendall(head.encode("latin-1") + body)


def drain_request(sock: socket.socket, request_bytes: int) -> None:
    """Consume the peeked request head from the socket (a handler answering without a library)."""
    remaining = request_bytes
    while remaining > 0:
        chunk = sock.recv(min(remaining, 65536))
        if not chunk:
            return
        remaining -= len(chunk)


class FrontDoor:
    """Listen on ``host:port``; serve ``routes`` (path → handler) and relay the rest to ``backend``.

    Args:
        host, port: the public address (binds as given: 127.0.0.1 by default upstream).
        backend: (host, port) of viser's private server.
        routes: exact paths (``/era/…``) → handler; a path under ``ROUTE_PREFIX`` with no route is a 404.
    """

    def __init__(self, host: str, port: int, backend: tuple[str, int], routes: dict[str, Handler]):
        self.backend = backend
        self.routes = dict(routes)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((host, port))
        except OSError:
            self._listener.close()
            raise
        self._listener.listen(64)
        self.host, self.port = host, self._listener.getsockname()[1]
        self._open: set[socket.socket] = set()
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._accept_loop, name="console-http", daemon=True)
        self._thread.start()

    def add_route(self, path: str, handler: Handler) -> None:
        """Serve ``path`` (under ``ROUTE_PREFIX``) with ``handler`` from now on."""
        if not path.startswith(ROUTE_PREFIX) or path in self.routes:
            raise ValueError(f"route {path!r}: not under {ROUTE_PREFIX} or taken")
        self.routes = {**self.routes, path: handler}  # one assignment: a request in flight sees old or new

    def close(self) -> None:
        """Stop accepting and shut every open connection down (their threads then end by themselves)."""
        self._closing.set()
        with contextlib.suppress(OSError):
            self._listener.shutdown(socket.SHUT_RDWR)
        self._listener.close()
        with self._lock:
            open_sockets = tuple(self._open)
        for sock in open_sockets:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
        self._thread.join(timeout=1.0)

    @property
    def closing(self) -> threading.Event:
        return self._closing

    def track(self, sock: socket.socket) -> None:
        """Have ``close()`` shut ``sock`` down too (a handler's second socket)."""
        with self._lock:
            self._open.add(sock)

    def untrack(self, sock: socket.socket) -> None:
        with self._lock:
            self._open.discard(sock)

    def _accept_loop(self) -> None:
        while not self._closing.is_set():
            try:
                sock, _addr = self._listener.accept()
            except OSError:
                return  # closed
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.track(sock)
            threading.Thread(target=self._serve, args=(sock,), name="console-http-conn", daemon=True).start()

    def _serve(self, sock: socket.socket) -> None:
        try:
            head = self._peek_head(sock)
            request = None if head is None else parse_head(head)
            if request is None:
                return
            if request.path.startswith(ROUTE_PREFIX):
                handler = self.routes.get(request.path)
                if handler is None:
                    drain_request(sock, request.head_bytes)
                    send_response(sock, "404 Not Found", b"no such console route\n")
                else:
                    handler(sock, request)
            else:
                self._relay(sock)
        except Exception:  # one connection's trouble is never the console's
            log.exception("console HTTP connection failed")
        finally:
            self.untrack(sock)
            with contextlib.suppress(OSError):
                sock.close()

    def _peek_head(self, sock: socket.socket) -> bytes | None:
        """The request head (through the blank line), left unread in the socket; None on EOF/garbage/timeout."""
        deadline = time.monotonic() + HEAD_TIMEOUT_S
        seen = 0
        while not self._closing.is_set():
            sock.settimeout(max(0.05, deadline - time.monotonic()))
            try:
                data = sock.recv(MAX_HEAD_BYTES, socket.MSG_PEEK)
            except (TimeoutError, OSError):
                return None
            finally:
                sock.settimeout(None)
            end = data.find(b"\r\n\r\n")
            if end >= 0:
                return data[: end + 4]
            if not data or len(data) >= MAX_HEAD_BYTES or time.monotonic() > deadline:
                return None
            if len(data) == seen:  # nothing new yet: wait for more before peeking again
                time.sleep(0.005)
            seen = len(data)
        return None

    def _relay(self, client: socket.socket) -> None:
        """Copy bytes both ways between the browser and viser until either side closes."""
        try:
            upstream = socket.create_connection(self.backend, timeout=5.0)
        except OSError as exc:
            log.warning("viser behind the console is unreachable: %s", exc)
            send_response(client, "502 Bad Gateway", b"console starting or stopping\n")
            return
        upstream.settimeout(None)
        upstream.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.track(upstream)
        peer = {client: upstream, upstream: client}
        try:
            with selectors.DefaultSelector() as selector:
                selector.register(client, selectors.EVENT_READ)
                selector.register(upstream, selectors.EVENT_READ)
                while True:
                    for key, _ in selector.select():
                        source = key.fileobj
                        data = source.recv(RELAY_CHUNK_BYTES)
                        if not data:
                            return
                        peer[source].sendall(data)
        except OSError:
            return  # either side reset, or close() shut them down
        finally:
            self.untrack(upstream)
            upstream.close()
