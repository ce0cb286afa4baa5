"""Test helpers: waiting for a condition, free loopback ports, a sim server + client pair on real Zenoh,
programs under test."""

from __future__ import annotations

import contextlib
import os
import reprlib
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import TypeVar

import pytest

from console.client import TeleopClient
from era_common.link_settings import LinkSettings
from era_common.model import SceneModel
from era_common.rest import AT_REST_RADPS, REST_HOLD_S
from era_common.zenoh_session import ZenohOptions
from sim_server.server import ServerConfig, SimServer

#: CI sets CI=true: there a missing system part (Chromium, EGL) fails the test instead of skipping it.
IN_CI = os.environ.get("CI") == "true"


def skip_unless(available: bool, reason: str) -> None:
    """Skip the calling test when ``available`` is false: outside CI only; in CI the test fails."""
    if available:
        return
    if IN_CI:
        pytest.fail(f"{reason} (CI must have it: scripts/test.sh installs it)")
    pytest.skip(reason)


#: A program coming up, a page's first telemetry, on a loaded machine (s).
START_TIMEOUT_S = 90.0

#: The answer to a telecommand the server plans before it answers (a cut's start, a tool-pose line, a
#: tool move of the console's): 1-3.5 s of a planning thread's CPU quiet (``tests/test_cut.py``), many times
#: that in wall time beside a sim at 3x real time and the other worker under one busy loop (a cut's start
#: took over 10 s there once). A bound for a wait, not a latency target (s).
PLANNED_ANSWER_TIMEOUT_S = 60.0

T = TypeVar("T")

#: How much of the last value seen a failed ``eventually`` shows (a joint state, a task sample).
_LAST_VALUE = reprlib.Repr()
_LAST_VALUE.maxstring = _LAST_VALUE.maxother = 300
_LAST_VALUE.maxlist = _LAST_VALUE.maxdict = 12


class NotWithinError(AssertionError):
    """What :func:`eventually` raises: the awaited condition did not hold within its timeout."""


def eventually(predicate: Callable[[], T], timeout_s: float, what: str, interval_s: float = 0.02) -> T:
    """Call ``predicate`` every ``interval_s`` until it returns a truthy value, and return that value.

    The one way tests wait for something another thread, process or the link brings: a condition
    with a deadline, never a sleep that hopes it was long enough. ``predicate`` is called at least
    once, the last time at about the deadline; its exceptions propagate.

    Raises:
        NotWithinError: (an ``AssertionError``, so the test fails) after ``timeout_s`` seconds, saying
            ``what`` was awaited and the last value ``predicate`` returned.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise NotWithinError(f"{what}: not within {timeout_s} s (last value: {_LAST_VALUE.repr(value)})")
        time.sleep(interval_s)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def running_server(
    link: LinkSettings | None = None, scene: SceneModel | None = None, **config
) -> Iterator[tuple[SimServer, str]]:
    """A started sim server (on ``scene``, default the packaged one) on a fresh loopback port, physics
    running; yields (server, endpoint)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = ServerConfig(
        link=link or LinkSettings(0.0, 0.0), zenoh=ZenohOptions(mode="peer", listen=[endpoint]), **config
    )
    server = SimServer(cfg, scene=scene)
    server.start()
    server.serve_in_thread()
    try:
        yield server, endpoint
    finally:
        server.stop()


def client_for(endpoint: str, prefix: str = "era") -> TeleopClient:
    return TeleopClient(ZenohOptions(mode="peer", connect=[endpoint]), prefix=prefix)


def answer(client: TeleopClient, seq: int, timeout: float = PLANNED_ANSWER_TIMEOUT_S) -> dict:
    """The event that answers telecommand ``seq`` (``accepted`` or ``rejected``). A cut, a tool change, a
    fold, a line and a procedure's load are answered when their planning ends, so the wait is the planned
    one whatever the command: it only matters when no answer comes."""
    return client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=timeout)


def reset_and_wait(client: TeleopClient, timeout_s: float = 30.0) -> dict:
    """``P/sim/reset``, then wait for its ``reset`` event and for a joint state, a task sample and a blanket
    sampled onboard at or after it (the arm home, the blanket uncut); the event.

    Not "stamped after the reset was sent": what the sim samples while the reset is still on the uplink is
    stamped later than that and shows the arm as it was (a settled arm at its old target).
    """
    count = client.event_count
    client.reset()
    event = client.wait_for_event("reset", timeout=timeout_s, after=count)
    t_reset = float(event["stamp"])
    client.wait_for(
        lambda c: all((sample or {}).get("stamp", 0) >= t_reset for sample in (c.state(), c.task(), c.blanket())),
        timeout=timeout_s,
    )
    return event


def at_rest(arm, hold_s: float = REST_HOLD_S, timeout: float = 20.0) -> None:
    """Wait until every joint has stayed still (below the onboard bound, ``era_common.rest.AT_REST_RADPS``)
    in every joint state over ``hold_s`` of sim time. One still sample is not rest: a settling joint passes
    through zero speed, and a command sent on that sample can land while it turns again (a fresh-clone run
    beside a busy loop: 0.0012 rad/s, the change refused)."""
    moving_at_s: list[float] = []  # sim time of the last joint state seen moving (or of the first seen)

    def still(c) -> bool:
        state = c.state()
        t_s = float(state["sim_time"])
        if not moving_at_s or t_s < moving_at_s[-1] or max(map(abs, state["velocity"])) >= AT_REST_RADPS:
            moving_at_s[:] = [t_s]  # (a reset steps sim time back: start again)
        return t_s - moving_at_s[-1] >= hold_s

    arm.wait_for(still, timeout=timeout)


def wait_for_port(port: int, timeout_s: float = 60.0) -> None:
    """Block until something accepts TCP connections on 127.0.0.1:``port``."""

    def accepts() -> bool:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            return s.connect_ex(("127.0.0.1", port)) == 0

    eventually(accepts, timeout_s, f"something listening on 127.0.0.1:{port}", interval_s=0.1)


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


class Program:
    """A program under test (a ``subprocess.Popen`` with one text pipe for stdout and stderr), its
    output collected line by line with the wall time each line arrived; killed on exit if still up."""

    def __init__(self, proc: subprocess.Popen, name: str):
        self.proc, self.name = proc, name
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append((time.time(), line))

    def output(self, since: int = 0) -> str:
        return "".join(line for _stamp, line in self.lines[since:])

    def wait_line(self, text: str, timeout_s: float = START_TIMEOUT_S) -> float:
        """The wall time (s) at which the program printed a line containing ``text``."""
        deadline = time.monotonic() + timeout_s
        while True:
            for stamp, line in list(self.lines):
                if text in line:
                    return stamp
            if self.proc.poll() is not None:
                self._reader.join(timeout=5)
                raise AssertionError(f"{self.name} exited ({self.proc.returncode}):\n{self.output()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.name} printed no {text!r} within {timeout_s} s:\n{self.output()}")
            time.sleep(0.05)

    def terminate(self) -> tuple[float, int, str]:
        """SIGTERM; return the seconds until the process exited, its exit code and what it printed since."""
        mark = len(self.lines)
        signalled_s = time.monotonic()
        self.proc.send_signal(signal.SIGTERM)
        try:
            code = self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:  # stuck: have it print its threads' stacks (era_common.cli), then fail
            self.proc.send_signal(signal.SIGUSR1)
            time.sleep(2)
            self.proc.kill()
            self._reader.join(timeout=5)
            pytest.fail(f"{self.name} still running 30 s after SIGTERM:\n{self.output(mark)}")
        exit_s = time.monotonic() - signalled_s
        self._reader.join(timeout=5)
        return exit_s, code, self.output(mark)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def __enter__(self) -> Program:
        return self

    def __exit__(self, *exc) -> None:
        self.kill()


def console_frame(url: str, match, timeout_s: float = 15.0, with_image: bool = True) -> tuple[dict, bytes]:
    """The first frame on a console's frame channel (``/era/frames``) whose header satisfies ``match``
    (and, with ``with_image``, that carries its JPEG: not an unchanged frame's header alone).

    Returns (header, JPEG bytes); fails the test after ``timeout_s``.
    """
    from websockets.sync.client import connect

    from console.frame_channel import ACK, FRAMES_PATH, decode_frame

    deadline = time.monotonic() + timeout_s
    with connect(url.replace("http://", "ws://") + FRAMES_PATH, max_size=None, open_timeout=timeout_s) as ws:
        while True:
            left = deadline - time.monotonic()
            assert left > 0, f"no matching frame on {url}{FRAMES_PATH} in {timeout_s} s"
            try:
                message = ws.recv(timeout=left)
            except TimeoutError:
                continue
            ws.send(ACK)  # as the page does: the console sends a few messages ahead, no more
            if isinstance(message, str):
                continue  # the overlay (text)
            header, jpeg = decode_frame(message)
            if match(header) and (jpeg or not with_image):
                return header, jpeg


def ppid_and_state(pid: int) -> tuple[int, str] | None:
    """(parent pid, state letter) of a process from ``/proc``, None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[1]), fields[0]


def renderer_children(pid: int) -> list[int]:
    """The spawned renderer processes below ``pid`` (multiprocessing's resource tracker is not one)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (st := ppid_and_state(int(entry))) is not None and st[0] == pid:
            with contextlib.suppress(OSError), open(f"/proc/{entry}/cmdline", "rb") as f:
                if b"spawn_main" in f.read():
                    out.append(int(entry))
    return out
