"""Processes for the benchmarks: start and stop programs of ours, their CPU and memory, a watchdog.

CPU and memory come from psutil (``pip install -e '.[bench]'``), which reads the same kernel
counters the benchmarks once read by hand from ``/proc``: a process's CPU is its user + system time
(utime + stime, every thread, not its children), in seconds at the kernel's tick resolution
(``CLK_TCK`` per second); its memory is the resident set (``VmRSS``), in MiB (written "MB" in the
tables); the machine's busy CPU is every CPU's time in user, nice, system, irq, softirq and steal
(not idle, not iowait) since boot.

Who is ours: every process started with ``Proc`` (or handed to ``remember``) and every process found
below this one. ``kill_ours`` SIGKILLs, by PID, those still alive; psutil tells a reused PID from
ours by its start time. ``bounded`` wraps a benchmark's main: a watchdog that kills a hung run with
a message naming what hung and the budget, Ctrl-C and SIGTERM turned into an orderly stop, and
nothing of ours left running at the end.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

try:
    import psutil
except ImportError as exc:  # the bench extra is not part of the package's or the tests' dependencies
    raise SystemExit(f"the benchmarks need psutil ({exc}): pip install -e '.[bench]' (or pip install psutil)") from exc

ROOT = Path(__file__).resolve().parents[2]
#: Kernel clock ticks per second: the resolution of every CPU time read here.
CLK_TCK = os.sysconf("SC_CLK_TCK")
NAN = float("nan")

# -- ports -----------------------------------------------------------------------------------------


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_endpoint() -> str:
    """A Zenoh endpoint on a free loopback port: ``tcp/127.0.0.1:<port>``."""
    return f"tcp/127.0.0.1:{free_port()}"


# -- CPU and memory --------------------------------------------------------------------------------


def _process(pid: int | None) -> psutil.Process:
    return psutil.Process(os.getpid() if pid is None else pid)


def cpu_s(pid: int | None = None) -> float:
    """User + system CPU seconds of a process (all its threads; this one for None); NaN once it is gone."""
    try:
        times = _process(pid).cpu_times()
    except psutil.Error:
        return NAN
    return times.user + times.system


def descendants(root: int | None = None) -> dict[int, tuple[float, float]]:
    """Every process below ``root`` (this one for None): ``{pid: (cpu s, start time)}``.

    The start time (s since the epoch) tells a process from a later one with the same PID.
    """
    out = {}
    try:
        children = _process(root).children(recursive=True)
    except psutil.Error:
        return out
    for child in children:
        with contextlib.suppress(psutil.Error):
            times = child.cpu_times()
            out[child.pid] = (times.user + times.system, child.create_time())
    return out


def tree_cpu_s(pid: int) -> float:
    """CPU seconds of ``pid`` and of every process below it now (e.g. the sim and its camera renderer)."""
    return cpu_s(pid) + sum(cpu for cpu, _start in descendants(pid).values())


def threads_cpu_s(pid: int | None = None) -> dict[int, float]:
    """User + system CPU seconds per OS thread of a process (this one for None): ``{tid: s}``."""
    try:
        return {t.id: t.user_time + t.system_time for t in _process(pid).threads()}
    except psutil.Error:
        return {}


def thread_cpu_s(tid: int, pid: int | None = None) -> float:
    """CPU seconds of one thread (its native id) of a process; NaN once it is gone."""
    return threads_cpu_s(pid).get(tid, NAN)


def thread_comm(tid: int) -> str:
    """The kernel's name of a thread of this process (``comm``: psutil does not give thread names)."""
    try:
        return Path(f"/proc/self/task/{tid}/comm").read_text().strip()
    except OSError:
        return "?"


def rss_mb(pid: int) -> float:
    """Resident set size (``VmRSS``) in MiB, NaN once the process is gone."""
    try:
        return _process(pid).memory_info().rss / 2**20
    except psutil.Error:
        return NAN


#: The fields of ``/proc/PID/smaps_rollup`` (and of each mapping in ``smaps``) read by ``smaps_rollup_mb``.
SMAPS_FIELDS = ("Rss", "Pss", "Anonymous")


def _smaps_fields(lines) -> dict[str, float]:
    """``SMAPS_FIELDS`` of one block of smaps lines (``Name:  123 kB``), in MiB."""
    out = {}
    for line in lines:
        name, _, rest = line.partition(":")
        if name in SMAPS_FIELDS and rest.strip().endswith("kB"):
            out[name] = int(rest.split()[0]) / 1024
    return out


def smaps_rollup_mb(pid: int) -> dict[str, float]:
    """A process's memory from ``/proc/PID/smaps_rollup``, MiB: ``Rss`` (resident, shared pages counted
    whole), ``Pss`` (shared pages divided among the processes mapping them) and ``Anonymous`` (private
    memory no file backs: heaps, arenas, mmap'd buffers); NaN for each once the process is gone."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            return _smaps_fields(f)
    except OSError:
        return dict.fromkeys(SMAPS_FIELDS, NAN)


def peak_rss_mb(pid: int) -> float:
    """The most a process has had resident since it started (``VmHWM``), MiB; NaN once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            line = next(line for line in f if line.startswith("VmHWM:"))
    except (OSError, StopIteration):
        return NAN
    return int(line.split()[1]) / 1024


def smaps_mappings_mb(pid: int) -> list[tuple[str, dict[str, float]]]:
    """Every mapping of a process (``/proc/PID/smaps``): ``(path, SMAPS_FIELDS in MiB)``, the path ``""``
    for an anonymous mapping and ``[heap]``, ``[stack]``, ... for the kernel's; empty once it is gone."""
    try:
        with open(f"/proc/{pid}/smaps") as f:
            text = f.read().splitlines()
    except OSError:
        return []
    out, path, block = [], None, []
    for line in text:
        head = line.split(maxsplit=5)
        if len(head) >= 5 and "-" in head[0] and not head[0].endswith(":"):  # a mapping's header line
            if path is not None:
                out.append((path, _smaps_fields(block)))
            path, block = (head[5] if len(head) > 5 else ""), []
        else:
            block.append(line)
    if path is not None:
        out.append((path, _smaps_fields(block)))
    return out


def sockets(pid: int) -> int:
    """Open sockets of a process (internet and Unix); 0 when they cannot be read."""
    try:
        return len(_process(pid).net_connections(kind="all"))
    except psutil.Error:
        return 0


def age_s(pid: int) -> float:
    """Seconds since the process started, NaN once it is gone."""
    try:
        return time.time() - _process(pid).create_time()
    except psutil.Error:
        return NAN


def is_renderer(pid: int) -> bool:
    """Whether ``pid`` is a ``multiprocessing`` spawned child (our renderer processes are)."""
    try:
        return any("spawn_main" in part for part in _process(pid).cmdline())
    except psutil.Error:
        return False


def system_busy_s() -> float:
    """CPU seconds all the machine's CPUs have been busy since boot (user, nice, system, irq, softirq, steal)."""
    t = psutil.cpu_times()
    return t.user + t.nice + t.system + t.irq + t.softirq + t.steal


# -- processes of ours -----------------------------------------------------------------------------

#: Every process this run started or found below itself (psutil checks a PID's start time).
_OURS: dict[int, psutil.Process] = {}


def remember(pid: int) -> None:
    """Count ``pid`` as ours: ``kill_ours`` and the watchdog stop it."""
    if pid not in _OURS:
        with contextlib.suppress(psutil.Error):
            _OURS[pid] = psutil.Process(pid)


def _alive(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def _exits_with_us(p: psutil.Process) -> bool:
    """multiprocessing's resource tracker: it lives as long as this process and exits on its own after."""
    try:
        return any("multiprocessing.resource_tracker" in part for part in p.cmdline())
    except psutil.Error:
        return False


def kill_ours(grace_s: float = 0.0) -> list[str]:
    """SIGKILL, by PID, every process of ours still alive after ``grace_s`` s (also Chromium's, when
    reparented away from us; not multiprocessing's resource tracker, which exits when this process
    does). Returns ``pid (command line)`` of each one killed."""
    for pid in descendants():
        remember(pid)
    for pid in [pid for pid, p in _OURS.items() if _exits_with_us(p)]:
        del _OURS[pid]
    deadline = time.monotonic() + grace_s
    while any(_alive(p) for p in _OURS.values()) and time.monotonic() < deadline:
        time.sleep(0.2)  # a browser that was just closed is still exiting
    killed = []
    for p in [p for p in _OURS.values() if _alive(p)]:
        with contextlib.suppress(psutil.Error):
            name = " ".join(p.cmdline())[:100]
            p.kill()
            killed.append(f"{p.pid} ({name})")
    return killed


class Proc:
    """A program of ours (``python ARGS``) from the repository root, its output collected line by line.

    Stopped by ``stop``: ``sig`` (default SIGINT) to its own PID, SIGKILL if it has not exited 15 s
    later. ``new_session``: in a session of its own (``start_new_session``), as a service, a
    container or another user's job runs: with Linux's autogroup scheduling the cores are shared
    between sessions first, and niceness acts only within a session.
    """

    def __init__(self, args: list[str], name: str, new_session: bool = False, env: dict | None = None):
        self.name = name
        self.lines: list[str] = []
        self.popen = subprocess.Popen(
            [sys.executable, *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=os.environ | {"PYTHONUNBUFFERED": "1"} | (env or {}),
            start_new_session=new_session,
        )
        self.pid = self.popen.pid
        remember(self.pid)
        threading.Thread(target=lambda: self.lines.extend(self.popen.stdout), daemon=True).start()

    def wait_line(self, text: str, timeout: float = 90.0) -> str:
        """Until a line of its output contains ``text``; that line. Raises with its last output if it
        exits first or ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        while True:
            for line in list(self.lines):
                if text in line:
                    return line
            if self.popen.poll() is not None:
                raise RuntimeError(f"{self.name} exited ({self.popen.returncode}):\n" + "".join(self.lines[-30:]))
            if time.monotonic() > deadline:
                raise RuntimeError(f"{self.name}: no line with {text!r} in {timeout} s:\n" + "".join(self.lines[-30:]))
            time.sleep(0.1)

    def cpu_s(self) -> float:
        """User + system CPU seconds of the process (all its threads)."""
        return cpu_s(self.pid)

    def warnings(self) -> list[str]:
        return [line.strip() for line in self.lines if "WARNING" in line or "ERROR" in line]

    def stop(self, sig: int = signal.SIGINT) -> None:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)
            try:
                self.popen.wait(timeout=15)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.pid, signal.SIGKILL)
                self.popen.wait(timeout=5)


@contextlib.contextmanager
def started(
    args: list[str], name: str, own_session: bool = False, stop_signal: int = signal.SIGINT, **kwargs
) -> Iterator[Proc]:
    """``Proc(args, name)`` for the block, stopped at its end by ``stop_signal`` (see ``Proc``)."""
    proc = Proc(args, name, new_session=own_session, **kwargs)
    try:
        yield proc
    finally:
        proc.stop(stop_signal)


@contextlib.contextmanager
def busy_loops(n: int) -> Iterator[list[int]]:
    """``n`` busy-loop processes (``python -c "while True: pass"``, each in a session of its own, like
    other users' jobs) for the length of the block, then SIGKILLed by their PIDs; yields the PIDs."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True) for _ in range(n)]
    for p in procs:
        remember(p.pid)
    try:
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                p.kill()
            p.wait(timeout=10)


# -- the watchdog ----------------------------------------------------------------------------------


def arm_watchdog(budget_s: float, what: str, name: str | None = None) -> threading.Timer:
    """After ``budget_s`` s: say so, kill every process of ours and exit (status 3), whatever the
    main thread does. Cancel the returned timer to disarm it."""
    name = name or Path(sys.argv[0]).stem

    def fire() -> None:
        print(
            f"{name}: watchdog: {what} is still running after {budget_s:.0f} s (its budget; --timeout sets it): "
            "killing the processes it started and exiting with status 3",
            file=sys.stderr,
            flush=True,
        )
        for line in kill_ours():
            print(f"{name}: killed {line}", file=sys.stderr, flush=True)
        os._exit(3)

    timer = threading.Timer(budget_s, fire)
    timer.daemon = True
    timer.start()
    return timer


@contextlib.contextmanager
def bounded(budget_s: float, what: str = "the benchmark", grace_s: float = 5.0) -> Iterator[None]:
    """The block under a watchdog of ``budget_s`` s; Ctrl-C and SIGTERM stop it as an exception (with
    45 s more for the cleanup); at its end every process of ours still alive ``grace_s`` s later is
    killed and named on stderr."""
    name = Path(sys.argv[0]).stem

    def interrupted(signum, _frame):
        arm_watchdog(45.0, f"the cleanup after signal {signum}", name)
        raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, interrupted) for sig in (signal.SIGINT, signal.SIGTERM)}
    timer = arm_watchdog(budget_s, what, name)
    try:
        yield
    finally:
        leftover = kill_ours(grace_s=grace_s)
        if leftover:
            print(f"{name}: killed leftover processes of ours: {', '.join(leftover)}", file=sys.stderr)
        timer.cancel()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def ensure_mujoco_gl() -> None:
    """For a benchmark that renders in its own process: unless ``MUJOCO_GL`` is set, choose it
    (``era_common.gl``) and start this script afresh with it, since MuJoCo reads it when first imported
    (and the script's imports have loaded MuJoCo already)."""
    if "MUJOCO_GL" not in os.environ:
        from era_common import gl

        gl.choose_mujoco_gl()
        os.execv(sys.executable, [sys.executable, *sys.argv])
