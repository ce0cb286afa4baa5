"""Test helpers: free loopback ports and a sim server + client pair on real Zenoh."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest

from console.client import TeleopClient
from sim_server.link import LinkSettings
from sim_server.server import ServerConfig, SimServer
from sim_server.zenoh_session import ZenohOptions

#: CI sets CI=true: there a missing system part (Chromium, EGL) fails the test instead of skipping it.
IN_CI = os.environ.get("CI") == "true"


def skip_unless(available: bool, reason: str) -> None:
    """Skip the calling test when ``available`` is false: outside CI only; in CI the test fails."""
    if available:
        return
    if IN_CI:
        pytest.fail(f"{reason} (CI must have it: scripts/test.sh installs it)")
    pytest.skip(reason)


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


def start_sim_process(endpoint: str, *args: str, env: dict | None = None, capture: bool = True) -> subprocess.Popen:
    """``python -m sim_server`` listening on ``endpoint`` with a zero-delay link, plus ``args``.

    With ``capture``, stdout and stderr are one text pipe (read it after the process ended).
    """
    out = subprocess.PIPE if capture else subprocess.DEVNULL
    return subprocess.Popen(
        [sys.executable, "-m", "sim_server", "--listen", endpoint, "--up-delay", "0", "--down-delay", "0", *args],
        stdout=out,
        stderr=subprocess.STDOUT if capture else subprocess.DEVNULL,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"} | (env or {}),
    )
