"""Test helpers: free loopback ports and a sim server + client pair on real Zenoh."""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Iterator

from console.client import TeleopClient
from sim_server.link import LinkSettings
from sim_server.server import ServerConfig, SimServer
from sim_server.zenoh_session import ZenohOptions


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def running_server(link: LinkSettings | None = None, **config) -> Iterator[tuple[SimServer, str]]:
    """A started sim server on a fresh loopback port, physics running; yields (server, endpoint)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = ServerConfig(
        link=link or LinkSettings(0.0, 0.0), zenoh=ZenohOptions(mode="peer", listen=[endpoint]), **config
    )
    server = SimServer(cfg)
    server.start()
    server.serve_in_thread()
    try:
        yield server, endpoint
    finally:
        server.stop()


def client_for(endpoint: str, prefix: str = "era") -> TeleopClient:
    return TeleopClient(ZenohOptions(mode="peer", connect=[endpoint]), prefix=prefix)


def wait_for_port(port: int, timeout_s: float = 60.0) -> None:
    """Block until something accepts TCP connections on 127.0.0.1:``port``."""
    deadline = time.monotonic() + timeout_s
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        if time.monotonic() > deadline:
            raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout_s} s")
        time.sleep(0.1)
