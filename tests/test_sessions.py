"""How every program opens its Zenoh session, as the operator meets it from the shell.

``--connect`` without ``--listen`` drops a program's default listen endpoint (so ``era-replay
--connect`` runs beside the ``era-teleop`` that holds 7447); a busy endpoint, a missing or malformed
``--zenoh-config`` are one line naming the endpoint or the file, with advice that fits, no Rust
source path, exit code 2, and nothing announced before (no URL, no "serving on").
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import socket
import subprocess
import sys
from collections.abc import Iterator

import pytest
import zenoh

from console.client import TeleopClient
from era_common.cli import StartupError
from era_common.zenoh_session import (
    DEFAULT_ENDPOINT,
    ZenohConfigError,
    ZenohOptions,
    add_zenoh_arguments,
    check_endpoints_free,
    explain_open_error,
    options_from_args,
)
from tests.helpers import START_TIMEOUT_S, Program, free_port, start_sim_process, wait_for_port

#: What no message for a user may carry: where in Zenoh's Rust source the error was raised.
pytestmark = [pytest.mark.process, pytest.mark.realtime, pytest.mark.beside_clock]

RUST_SOURCE = ".rs:"


def parse(argv: list[str], **defaults) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser, **defaults)
    return parser.parse_args(argv)


def run(*args: str, timeout_s: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout_s)


def run_together(*commands: tuple[str, ...], timeout_s: float = 90) -> list[subprocess.CompletedProcess]:
    """``run`` of each of ``commands``, all started at once (each one checks its start-up and exits)."""
    procs = [
        subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for args in commands
    ]
    try:
        outputs = [proc.communicate(timeout=timeout_s) for proc in procs]
        return [subprocess.CompletedProcess(p.args, p.returncode, *out) for p, out in zip(procs, outputs, strict=True)]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)


def assert_one_line_error(result: subprocess.CompletedProcess, prog: str, *says: str) -> str:
    """Exit code 2, one line on stderr starting ``prog:`` and containing each of ``says``, no
    traceback, no Rust source path, and nothing on stdout (no URL, no "serving on"); the line."""
    said = result.stdout + result.stderr
    assert result.returncode == 2, said
    assert result.stdout == "", f"{prog} announced something before failing:\n{said}"
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: "), said
    for text in says:
        assert text in lines[0], f"{text!r} not in {lines[0]!r}"
    assert RUST_SOURCE not in said and "Traceback" not in said, said
    return lines[0]


@contextlib.contextmanager
def listening_on(endpoint: str) -> Iterator[zenoh.Session]:
    """A Zenoh peer holding ``endpoint``, as an ``era-sim`` or ``era-teleop`` there would."""
    config = ZenohOptions(mode="peer", listen=[endpoint]).to_config()
    with zenoh.open(config) as session:
        yield session


@contextlib.contextmanager
def port_held(port: int) -> Iterator[None]:
    """``127.0.0.1:port`` busy for the duration: held by this test, or already by someone else."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
        except OSError as exc:
            if exc.errno != errno.EADDRINUSE:
                raise
        yield


@pytest.fixture
def config_files(tmp_path) -> dict[str, str]:
    """A missing, a malformed (JSON5 syntax) and a misspelt (unknown field) Zenoh config file."""
    (tmp_path / "truncated.json5").write_text("{ mode: 'peer', listen: ")
    (tmp_path / "misspelt.json5").write_text("{ mode: 'peer', lisen: { endpoints: [] } }")
    return {name: str(tmp_path / f"{name}.json5") for name in ("missing", "truncated", "misspelt")}


# --------------------------------------------------------------------------------------------
# --connect and the default listen endpoint
# --------------------------------------------------------------------------------------------


def test_connect_drops_the_default_listen_and_an_explicit_listen_keeps_both():
    listener = {"default_listen": [DEFAULT_ENDPOINT]}
    elsewhere = "tcp/127.0.0.1:7448"
    assert options_from_args(parse([], **listener)).listen == [DEFAULT_ENDPOINT]
    connected = options_from_args(parse(["--connect", DEFAULT_ENDPOINT], **listener))
    assert (connected.listen, connected.connect) == ([], [DEFAULT_ENDPOINT])
    both = options_from_args(parse(["--connect", DEFAULT_ENDPOINT, "--listen", elsewhere], **listener))
    assert (both.listen, both.connect) == ([elsewhere], [DEFAULT_ENDPOINT])
    # Connected, it is still a peer others can reach: on an ephemeral loopback port, never on 7447.
    config = connected.to_config()
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    # A connecting program (the console) keeps its default connect when told where to listen.
    console = options_from_args(parse(["--listen", elsewhere], default_connect=[DEFAULT_ENDPOINT]))
    assert (console.listen, console.connect) == ([elsewhere], [DEFAULT_ENDPOINT])


def test_era_replay_with_connect_runs_beside_a_sim_while_the_default_endpoint_is_busy(tmp_path):
    """The README's recipe beside ``era-teleop``: the default endpoint (7447) is busy, a sim serves on
    another; ``era-record --connect`` records it, and ``era-replay --connect`` replays it beside the
    running sim, its telemetry reaching a ``TeleopClient`` of prefix ``replay`` connected to the sim
    only (as ``era-console --prefix replay`` would be)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    recording = tmp_path / "session.mcap"
    default_port = int(DEFAULT_ENDPOINT.rsplit(":", 1)[1])
    recorder = [sys.executable, "-m", "recorder"]
    with (
        port_held(default_port),
        Program(start_sim_process(endpoint, "--no-cameras"), "era-sim") as sim,
    ):
        sim.wait_line("sim server up")
        record = subprocess.run(
            [*recorder, "record", "-o", str(recording), "--connect", endpoint, "--duration", "2"],
            capture_output=True,
            text=True,
            timeout=START_TIMEOUT_S,
        )
        assert record.returncode == 0, record.stdout + record.stderr
        replay_proc = subprocess.Popen(
            [*recorder, "replay", str(recording), "--loop", "--connect", endpoint],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        with (
            Program(replay_proc, "era-replay") as replay,
            TeleopClient(ZenohOptions(mode="peer", connect=[endpoint]), prefix="replay") as watcher,
        ):
            replay.wait_line("era-replay: playing")
            watcher.wait_for(lambda c: c.state() is not None, timeout=START_TIMEOUT_S)
            assert sim.proc.poll() is None and replay.proc.poll() is None, sim.output() + replay.output()


# --------------------------------------------------------------------------------------------
# Errors mapped to advice that fits them
# --------------------------------------------------------------------------------------------


def test_config_file_problems_name_the_file_and_the_problem(config_files):
    expected = {
        "missing": "no such file",
        "truncated": "not valid JSON5: line 1, column 25",
        "misspelt": "not a valid Zenoh config: line 1, column 17: unknown field `lisen`",
    }
    for name, problem in expected.items():
        options = ZenohOptions(config_file=config_files[name])
        with pytest.raises(ZenohConfigError) as raised:
            options.to_config()
        line = explain_open_error(raised.value, options)
        assert line.startswith(f"--zenoh-config {config_files[name]}: {problem}"), line
        assert RUST_SOURCE not in line and "\n" not in line
        with pytest.raises(StartupError, match="--zenoh-config"):
            check_endpoints_free(options)


def test_zenoh_errors_at_open_become_advice_that_fits_them():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with listening_on(endpoint):
        # A race check_endpoints_free cannot see: Zenoh's own "Address already in use".
        second = ZenohOptions(mode="peer", listen=[endpoint])
        with pytest.raises(zenoh.ZError) as raised:
            second.open()
        line = explain_open_error(raised.value, second)
        assert line.startswith(f"{endpoint} is in use") and f"--connect {endpoint}" in line and "--listen" in line
        assert RUST_SOURCE not in line
        with pytest.raises(StartupError, match=f"{endpoint} is in use"):
            check_endpoints_free(second)
    check_endpoints_free(ZenohOptions(mode="peer", listen=[endpoint]))  # free again: no error
    nobody = f"tcp/127.0.0.1:{free_port()}"
    client = ZenohOptions(mode="client", connect=[nobody])
    config = client.to_config()
    config.insert_json5("connect/timeout_ms", "500")
    with pytest.raises(zenoh.ZError) as raised:
        zenoh.open(config)
    line = explain_open_error(raised.value, client)
    assert line.startswith(f"cannot connect to {nobody}: is the router or the sim running there"), line
    assert RUST_SOURCE not in line


@pytest.mark.parametrize("program", ["era-sim", "era-console"])
def test_a_missing_or_malformed_zenoh_config_is_one_line_from_the_shell(program, config_files):
    args = ["-m", "sim_server", "--no-cameras"] if program == "era-sim" else ["-m", "console", "--port", "0"]
    cases = (("missing", "no such file"), ("truncated", "not valid JSON5: line 1, column 25"))
    results = run_together(*((*args, "--zenoh-config", config_files[name]) for name, _problem in cases))
    for (name, problem), result in zip(cases, results, strict=True):
        assert_one_line_error(result, program, f"--zenoh-config {config_files[name]}: {problem}")


def test_a_second_era_sim_or_era_teleop_on_a_busy_endpoint_says_so_first_and_only():
    """An endpoint another program listens on: one line naming it and what to do, exit code 2, and
    no URL or "serving on" before (era-teleop's default web port is busy too, so it would move)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    advice = (f"{endpoint} is in use", f"--connect {endpoint}", "--listen")
    with listening_on(endpoint), port_held(8080):
        wait_for_port(int(endpoint.rsplit(":", 1)[1]))
        sim, teleop = run_together(
            ("-m", "sim_server", "--listen", endpoint, "--no-cameras"),
            ("-m", "era_teleop", "--listen", endpoint, "--no-cameras"),
        )
        assert_one_line_error(sim, "era-sim", *advice)
        assert_one_line_error(teleop, "era-teleop", *advice)
