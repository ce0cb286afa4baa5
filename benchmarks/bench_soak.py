"""Soak (issue 27, item 3): an hour of era-teleop as a user runs it, memory and health sampled over time.

One run, on free loopback ports:

* ``era-teleop`` (``python -m era_teleop``: the sim and the console in one process), cameras on,
  link ``--delay`` s up and down (0.5 + 0.5 by default), INFO logging;
* the flight recorder (``python -m recorder record``) on the same Zenoh session, writing an MCAP
  file (in a temporary directory unless ``--mcap PATH``);
* one headless Chromium tab on the console at 1366x768 (``harness.page``);
* a scripted ``TeleopClient`` (a peer of its own, in this process): cuts in a loop, each line drawn by
  ``tests.lines.random_line`` until the console's feasibility check (``era_common.cut.plan_cut`` from
  the telemetered joints) accepts it, started with ``start_cut`` and waited for to its end, a reset
  (``P/sim/reset``, ``TeleopClient.reset``) after every 5 cuts, waited for until the arm is home; a
  second thread polls what a script polls (state, task, telemetry age every 0.1 s; ``sim_info`` and
  ``link`` every 10 s).

Sampled every ``--sample-every`` s (60; 15 with ``--quick``), one table row each:

* RSS (``VmRSS``, ``harness.rss_mb``) of era-teleop, of its two renderer processes (the sim's camera
  renderer and the console's predicted-view renderer: both ``multiprocessing`` spawned children of
  era-teleop, told apart by the console's log line ``predicted tool view: renderer pid N``), and of
  the recorder;
* the tab's JS heap: CDP ``Runtime.getHeapUsage`` (used bytes) right after a CDP
  ``HeapProfiler.collectGarbage``, so a minute's garbage does not hide a trend;
* the ``seq`` gaps the client saw, per key, and those a reset explains: a gap whose last message
  before it was stamped before a reset and whose first after it arrived with the reset's event
  (within 2 s). The reset's event
  says how many queued messages it dropped (all queues: uplink, downlink, camera downlink), and the
  summary compares, reset by reset, the gaps it explains with that count;
* the physics real-time factor from the joint states: sim_time advanced / stamp advanced over
  consecutive states, pairs across a reset (sim_time back to 0) left out; per interval and the worst
  10 s window;
* events of level ``error`` and ``rejected`` answers (none is caused on purpose here), and warning
  events by code;
* the MCAP file's size.

The summary: each process's memory growth per 10 minutes after warm-up, by least squares over the
samples after the first 10 minutes (or the first third of a run shorter than 30 minutes), against
the issue's target (< 1 MB per 10 min). ``--json PATH`` writes everything, ``--plot PATH`` a PNG
(needs matplotlib: ``pip install -e '.[plot]'``; without it the plot is skipped, and said so).

Where the growth is: ``--in-process`` runs what ``era_teleop.launcher`` runs (the sim server, a
``TeleopClient`` on its session, the ``ConsoleApp``) in this process instead of ``era-teleop``, and
samples its heap too (glibc ``mallinfo2``: malloc's bytes in use and held; pymalloc's blocks; gc's
objects), each with its slope; ``--tracemalloc N`` also traces (N frames) from the end of the warm-up
and prints what grew from a third into the rest of the run to its end, by traceback and by line
(what a bounded container turns over cancels out), and gc's objects by type. Tracing slows the
physics several times over: its RTF and cut count then mean nothing.

Not part of the test suite. Bounded: every process it starts is stopped by its PID at the end, on an
error, on Ctrl-C or SIGTERM, and by a watchdog after ``--timeout`` s (default: the run + 10 min).

Run from the repository root::

    MUJOCO_GL=egl python benchmarks/bench_soak.py                    # 60 minutes
    MUJOCO_GL=egl python benchmarks/bench_soak.py --minutes 10 --json soak.json --plot soak.png
    MUJOCO_GL=egl python benchmarks/bench_soak.py --quick            # 2 minutes, a sample every 15 s
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import re
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import harness
import numpy as np
from harness import descendants, free_endpoint, free_port, is_renderer, remember, rss_mb, started
from harness.page import browser, wait_for_frames
from harness.teleop import peer_client

from era_client import TeleopClient
from era_common.cut.planning import CutInfeasible, plan_cut
from era_common.model import SceneModel
from tests.lines import random_line

VIEWPORT = (1366, 768)
CUTS_PER_RESET = 5
TARGET_MB_PER_10MIN = 1.0
PREDICTED_PID_RE = re.compile(r"predicted \w+ view: renderer pid (\d+)")
RESET_DROPPED_RE = re.compile(r"(\d+) queued messages dropped")
PROCESSES = ("era-teleop", "camera renderer", "predicted renderer", "recorder")
NAN = float("nan")
RTF_WINDOW_S = 10.0

# -- what the client sees --------------------------------------------------------------------------


@dataclass
class Gap:
    key: str
    missing: int
    before_stamp: float
    after_stamp: float
    arrived_s: float  # wall time of the message after the gap
    reset: int | None = None  # index into Watcher.resets of the reset that explains it


@dataclass
class Watcher:
    """Listens to one ``TeleopClient``: seq per key, resets, RTF pairs, events worth counting."""

    client: TeleopClient
    lock: threading.Lock = field(default_factory=threading.Lock)
    last: dict[str, tuple[int, float]] = field(default_factory=dict)  # key -> (seq, stamp)
    received: dict[str, int] = field(default_factory=dict)
    gaps: list[Gap] = field(default_factory=list)
    resets: list[dict] = field(default_factory=list)  # {"stamp", "arrived_s", "dropped"}
    #: 10 s windows of joint states: (arrival of the window's last state, sim_time advanced, stamp advanced)
    rtf_windows: list[tuple[float, float, float]] = field(default_factory=list)
    _window: list[float] = field(default_factory=lambda: [NAN, 0.0, 0.0])  # the window being summed
    _last_state: tuple[float, float] | None = None  # (stamp, sim_time)
    errors: list[dict] = field(default_factory=list)  # error events and rejections
    warnings: dict[str, int] = field(default_factory=dict)  # warning events by code
    events: dict[str, int] = field(default_factory=dict)  # every event by code

    def __post_init__(self):
        self.client.add_listener(self._on)

    def _on(self, kind: str, body: dict) -> None:
        now = time.time()
        seq, stamp = body.get("seq"), body.get("stamp")
        if not isinstance(seq, int) or not isinstance(stamp, int | float):
            return
        with self.lock:
            self.received[kind] = self.received.get(kind, 0) + 1
            previous = self.last.get(kind)
            self.last[kind] = (seq, float(stamp))
            if previous is not None and seq > previous[0] + 1:
                self.gaps.append(Gap(kind, seq - previous[0] - 1, previous[1], float(stamp), now))
            if kind == "joint_states":
                state = (float(stamp), float(body["sim_time"]))
                if self._last_state is not None:
                    d_sim, d_wall = state[1] - self._last_state[1], state[0] - self._last_state[0]
                    if d_sim > 0 and d_wall > 0:  # a reset puts sim_time back to 0
                        w = self._window
                        if w[0] != w[0]:
                            w[0] = now
                        w[1], w[2] = w[1] + d_sim, w[2] + d_wall
                        if now - w[0] >= RTF_WINDOW_S:
                            self.rtf_windows.append((now, w[1], w[2]))
                            self._window = [NAN, 0.0, 0.0]
                self._last_state = state
            elif kind == "events":
                code, level = body.get("code", "?"), body.get("level", "?")
                self.events[code] = self.events.get(code, 0) + 1
                if code == "reset":
                    m = RESET_DROPPED_RE.search(body.get("message", ""))
                    self.resets.append(
                        {"stamp": float(stamp), "arrived_s": now, "dropped": int(m.group(1)) if m else None}
                    )
                if level == "error" or code == "rejected":
                    self.errors.append({"arrived_s": now, "code": code, "level": level, "message": body.get("message")})
                elif level == "warning":
                    self.warnings[code] = self.warnings.get(code, 0) + 1

    def explain(self) -> None:
        """Mark each gap that spans a reset."""
        with self.lock:
            for gap in self.gaps:
                if gap.reset is None:
                    for i, reset in enumerate(self.resets):
                        # the message before the gap was stamped before the reset, the one after it came
                        # with the reset (by arrival: a camera frame rendered before the reset and handed
                        # on after it carries the older stamp of the state it shows)
                        if gap.before_stamp < reset["stamp"] and abs(gap.arrived_s - reset["arrived_s"]) <= 2.0:
                            gap.reset = i
                            break

    def interval(self, t0: float, t1: float) -> dict:
        """Gaps (all, explained by a reset, joint states), RTF and errors of arrivals in [t0, t1)."""
        self.explain()
        with self.lock:
            gaps = [g for g in self.gaps if t0 <= g.arrived_s < t1]
            pairs = [p for p in self.rtf_windows if t0 <= p[0] < t1]
            errors = [e for e in self.errors if t0 <= e["arrived_s"] < t1]
            resets = [r for r in self.resets if t0 <= r["arrived_s"] < t1]
        d_sim, d_wall = sum(p[1] for p in pairs), sum(p[2] for p in pairs)
        return {
            "gaps": sum(g.missing for g in gaps),
            "gaps_explained": sum(g.missing for g in gaps if g.reset is not None),
            "gaps_joint_states": sum(g.missing for g in gaps if g.key == "joint_states"),
            "gaps_joint_states_unexplained": sum(
                g.missing for g in gaps if g.key == "joint_states" and g.reset is None
            ),
            "resets": len(resets),
            "rtf": d_sim / d_wall if d_wall else NAN,
            "errors": len(errors),
        }

    def worst_rtf(self) -> float:
        """The lowest RTF over the ``RTF_WINDOW_S`` windows of joint states."""
        with self.lock:
            return min((w[1] / w[2] for w in self.rtf_windows), default=NAN)

    def per_reset(self) -> list[dict]:
        """Each reset: what its event says it dropped, and the gaps it explains by key."""
        self.explain()
        with self.lock:
            out = []
            for i, reset in enumerate(self.resets):
                by_key: dict[str, int] = {}
                for g in self.gaps:
                    if g.reset == i:
                        by_key[g.key] = by_key.get(g.key, 0) + g.missing
                out.append({"dropped": reset["dropped"], "gaps": sum(by_key.values()), "by_key": by_key})
            return out


# -- the scripted operator -------------------------------------------------------------------------


class Operator:
    """Cuts in a loop through ``client``, a reset every ``CUTS_PER_RESET`` cuts, from a thread."""

    def __init__(self, client: TeleopClient, scene: SceneModel, seed: int):
        self.client, self.scene = client, scene
        self.rng = np.random.default_rng(seed)
        self.cuts = self.resets = self.infeasible = self.failed = 0
        self.problems: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="soak-operator", daemon=True)
        self._thread.start()

    def _line(self):
        q = np.array(self.client.state()["position"])
        for _ in range(100):
            start, end = random_line(self.scene.blanket, self.rng)
            try:
                return start, end, plan_cut(start, end, scene=self.scene, q_current=q)
            except CutInfeasible:
                self.infeasible += 1
        raise RuntimeError("no feasible line in 100 tries")

    def _cut(self) -> None:
        start, end, plan = self._line()
        after = self.client.event_count
        seq = self.client.start_cut(start, end, plan.speed_mps)
        answer = self.client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=60, after=after)
        if answer["code"] != "accepted":
            self.problems.append(f"cut refused: {answer['message']}")
            return
        done = self.client.wait_for_event(
            ("cut_done", "cut_failed", "cut_aborted"), timeout=plan.duration_s * 3 + 60, after=after
        )
        if done["code"] != "cut_done":
            self.failed += 1
            self.problems.append(f"cut ended {done['code']}: {done['message']}")
        # the arm at rest at its stand-off before the next line is planned from its telemetered joints
        self.client.wait_for(lambda c: max(map(abs, c.state()["velocity"])) < 1e-4, timeout=60)
        self.cuts += 1

    def _reset(self) -> None:
        after = self.client.event_count
        self.client.reset()
        self.client.wait_for_event("reset", timeout=30, after=after)
        home = self.scene.home_qpos
        self.client.wait_for(
            lambda c: (
                np.max(np.abs(np.array(c.state()["position"]) - home)) < 1e-6
                and max(map(abs, c.state()["velocity"])) < 1e-4
            ),
            timeout=30,
        )
        self.resets += 1

    def _run(self) -> None:
        try:
            self.client.wait_for(lambda c: c.state() is not None, timeout=120)
            while not self._stop.is_set():
                self._cut()
                if self.cuts % CUTS_PER_RESET == 0 and not self._stop.is_set():
                    self._reset()
        except Exception as exc:  # said in the report; the soak goes on sampling
            if not self._stop.is_set():
                self.problems.append(f"operator stopped: {type(exc).__name__}: {exc}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


class Poller:
    """What a script polls: state, task and telemetry age every 0.1 s, sim info and link every 10 s."""

    def __init__(self, client: TeleopClient):
        self.client = client
        self.polls = self.queries = 0
        self.problems: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="soak-poller", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_query = 0.0
        while not self._stop.wait(0.1):
            self.client.state(), self.client.task(), self.client.telemetry_age()
            self.polls += 1
            if time.monotonic() >= next_query:
                next_query = time.monotonic() + 10.0
                try:
                    self.client.sim_info()
                    self.client.link()
                    self.queries += 1
                except Exception as exc:
                    self.problems.append(f"query failed: {type(exc).__name__}: {exc}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


# -- the processes ---------------------------------------------------------------------------------


def renderer_pids(teleop) -> dict[str, int | None]:
    """era-teleop's renderer children: the console's predicted view (named in its log), the sim's cameras."""
    predicted = None
    for line in list(teleop.lines):
        if m := PREDICTED_PID_RE.search(line):
            predicted = int(m.group(1))
    children = [pid for pid in descendants(teleop.pid) if is_renderer(pid)]
    for pid in children:
        remember(pid)
    others = [pid for pid in children if pid != predicted]
    return {"camera renderer": others[0] if len(others) == 1 else None, "predicted renderer": predicted}


@dataclass
class Teleop:
    """The sim + console under test, however it runs: its pid, URL, renderers, warnings, liveness."""

    pid: int
    url: str
    renderers: Callable[[], dict[str, int | None]]
    warnings: Callable[[], list[str]]
    alive: Callable[[], bool]


def teleop_flags(args, endpoint: str, web_port: int) -> list[str]:
    delay = str(args.delay)
    return ["--listen", endpoint, "--port", str(web_port), "--up-delay", delay, "--down-delay", delay]


@contextlib.contextmanager
def teleop_process(args, endpoint: str, web_port: int) -> Iterator[Teleop]:
    """``python -m era_teleop`` as a user runs it, INFO logging."""
    with started(
        ["-m", "era_teleop", *teleop_flags(args, endpoint, web_port), "--log-level", "INFO"], "era-teleop"
    ) as p:
        line = p.wait_line("era-teleop ready", timeout=180)
        url = line.split("open ", 1)[1].split()[0]
        yield Teleop(p.pid, url, lambda: renderer_pids(p), p.warnings, lambda: p.popen.poll() is None)


class _Warnings(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        if len(self.lines) < 1000:
            self.lines.append(f"{record.levelname} {record.name}: {record.getMessage()}")


@contextlib.contextmanager
def teleop_in_process(args, endpoint: str, web_port: int) -> Iterator[Teleop]:
    """What ``era_teleop.launcher.main`` runs (the sim server, a ``TeleopClient`` on its session, the
    ``ConsoleApp``), in this process, so tracemalloc and gc see it."""
    from console.app import ConsoleApp
    from era_teleop.launcher import build_parser
    from sim_server.cli import config_from_args, serving

    handler = _Warnings()  # kept for the report, not printed
    logging.getLogger().addHandler(handler)
    logging.getLogger().setLevel(logging.WARNING)
    config = config_from_args(build_parser().parse_args(teleop_flags(args, endpoint, web_port)))
    with serving(config) as server, TeleopClient(session=server.session, prefix=config.prefix) as client:
        app = ConsoleApp(client, host="127.0.0.1", port=web_port, scene_model=server.scene)
        try:

            def renderers() -> dict[str, int | None]:
                rig = server._camera_rig
                return {"camera renderer": rig.pid if rig else None, "predicted renderer": app.ctx.prediction.pid}

            yield Teleop(os.getpid(), app.url, renderers, lambda: list(handler.lines), lambda: True)
        finally:
            app.close()
            logging.getLogger().removeHandler(handler)


# -- where the memory goes (--tracemalloc) ---------------------------------------------------------


def mallinfo_mb() -> dict[str, float]:
    """glibc's ``mallinfo2``: bytes in use by malloc (``uordblks``) and held from the system (``arena``
    + ``hblkhd``), MiB; empty where it is not available."""
    import ctypes

    class MallInfo2(ctypes.Structure):
        _fields_ = [
            (name, ctypes.c_size_t)
            for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
                         "fordblks", "keepcost")
        ]  # fmt: skip

    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallinfo2.restype = MallInfo2
        m = libc.mallinfo2()
    except (OSError, AttributeError):
        return {}
    return {"malloc_in_use_mb": m.uordblks / 2**20, "malloc_held_mb": (m.arena + m.hblkhd) / 2**20}


def heap_figures() -> dict[str, float]:
    """This process's heap, cheaply: malloc's figures, pymalloc's blocks, gc's objects, tracemalloc's."""
    import gc
    import sys
    import tracemalloc

    out = {
        **mallinfo_mb(),
        "pymalloc_blocks": float(sys.getallocatedblocks()),
        "gc_objects": float(len(gc.get_objects())),
    }
    if tracemalloc.is_tracing():
        out["traced_mb"] = tracemalloc.get_traced_memory()[0] / 2**20
        out["tracemalloc_own_mb"] = tracemalloc.get_tracemalloc_memory() / 2**20
    return out


@dataclass
class Probe:
    """gc's object counts by type and a tracemalloc snapshot at one moment."""

    t_s: float
    types: dict[str, int]
    snapshot: object = None

    @classmethod
    def take(cls, t_s: float, frames: int) -> Probe:
        """The first probe starts tracemalloc (``frames`` deep: tracing only over the window keeps the
        warm-up at full speed), later ones take a snapshot; the last one stops it."""
        import gc
        import tracemalloc

        gc.collect()
        types: dict[str, int] = {}
        for o in gc.get_objects():
            t = type(o)
            module = t.__module__ if isinstance(t.__module__, str) else "?"
            name = f"{module}.{t.__qualname__ if isinstance(t.__qualname__, str) else t.__name__}"
            types[name] = types.get(name, 0) + 1
        probe = cls(t_s, types)
        if not tracemalloc.is_tracing():
            tracemalloc.start(frames)
        else:
            probe.snapshot = tracemalloc.take_snapshot().filter_traces(
                [tracemalloc.Filter(False, tracemalloc.__file__), tracemalloc.Filter(False, __file__)]
            )
        return probe


def short(frame) -> str:
    path = frame.filename
    for marker in ("site-packages/", str(harness.ROOT) + "/", "/lib/python3.11/"):
        if marker in path:
            path = path.split(marker, 1)[1]
            break
    return f"{path}:{frame.lineno}"


def probe_report(report: harness.Report, start: Probe, first: Probe, last: Probe, top: int = 15) -> dict:
    """What grew between the two snapshots (tracing from ``start``), by traceback and by line (what a
    bounded container turns over cancels out), and gc's objects by type."""
    minutes = (last.t_s - first.t_s) / 60
    per10 = 10 / minutes
    out: dict = {"minutes": minutes, "t_s": [start.t_s, first.t_s, last.t_s]}
    rows = []
    for stat in last.snapshot.compare_to(first.snapshot, "traceback")[:top]:
        frames = [short(f) for f in stat.traceback][::-1]  # innermost first
        rows.append([f"{stat.size_diff / 2**20 * per10:+.3f}", f"{stat.count_diff:+d}", " < ".join(frames[:8])])
    out["by_traceback"] = rows
    title = f"tracemalloc: growth from {first.t_s / 60:.1f} to {last.t_s / 60:.1f} min, by traceback"
    report.table(["MB / 10 min", "blocks", "allocated at (innermost first)"], rows, title=title)
    rows = [
        [f"{stat.size_diff / 2**20 * per10:+.3f}", f"{stat.count_diff:+d}", short(stat.traceback[0])]
        for stat in last.snapshot.compare_to(first.snapshot, "lineno")[:top]
    ]
    out["by_line"] = rows
    report.table(["MB / 10 min", "blocks", "line"], rows, title="tracemalloc: by line")
    growth = sorted(((last.types.get(k, 0) - start.types.get(k, 0), k) for k in last.types), reverse=True)[:top]
    rows = [[k, start.types.get(k, 0), last.types[k], f"{d:+d}"] for d, k in growth if d > 0]
    out["gc_types"] = rows
    title = f"gc: objects by type, {start.t_s / 60:.1f} to {last.t_s / 60:.1f} min"
    report.table(["type", "first", "last", "change"], rows, title=title)
    return out


def js_heap_mb(cdp) -> float:
    """The tab's used JS heap (MiB) after a garbage collection, over CDP."""
    try:
        cdp.send("HeapProfiler.collectGarbage")
        return cdp.send("Runtime.getHeapUsage")["usedSize"] / 2**20
    except Exception:
        return NAN


def slope_per_10min(t_s: list[float], values: list[float]) -> float:
    """Least-squares slope of ``values`` against ``t_s`` (s), in units per 10 minutes; NaN under 3 points."""
    pts = [(t, v) for t, v in zip(t_s, values, strict=True) if v == v]
    if len(pts) < 3:
        return NAN
    t, v = np.array(pts).T
    return float(np.polyfit(t, v, 1)[0] * 600.0)


def fmt(value: float, spec: str = ".1f") -> str:
    return "-" if value != value else format(value, spec)


# -- the run ---------------------------------------------------------------------------------------

COLUMNS = [
    "min",
    "load",
    "era-teleop MB",
    "camera rend. MB",
    "predicted rend. MB",
    "recorder MB",
    "JS heap MB",
    "cuts",
    "resets",
    "seq gaps (by reset)",
    "joint-state gaps (unexpl.)",
    "RTF",
    "errors",
    "MCAP MB",
]


def sample_row(s: dict) -> list[str]:
    return [
        f"{s['t_s'] / 60:.2f}",
        f"{s['load']:.2f}",
        *(fmt(s["rss_mb"][name]) for name in PROCESSES),
        fmt(s["js_heap_mb"]),
        s["cuts"],
        s["resets"],
        f"{s['gaps']} ({s['gaps_explained']})",
        f"{s['gaps_joint_states']} ({s['gaps_joint_states_unexplained']})",
        fmt(s["rtf"], ".4f"),
        s["errors"],
        fmt(s["mcap_mb"]),
    ]


def run(args, report: harness.Report) -> dict:
    endpoint, web_port = free_endpoint(), free_port()
    tmp = tempfile.TemporaryDirectory(prefix="era-soak-")
    mcap = args.mcap or Path(tmp.name) / "soak.mcap"
    record_args = ["-m", "recorder", "record", "-o", str(mcap), "--overwrite", "--connect", endpoint]
    scene = SceneModel()
    samples: list[dict] = []
    probes: list[Probe] = []
    in_process = args.in_process or args.tracemalloc > 0
    warm_s = warmup_s(args.minutes)
    window_s = args.minutes * 60 - warm_s
    with contextlib.ExitStack() as stack:
        stack.callback(tmp.cleanup)
        teleop = stack.enter_context((teleop_in_process if in_process else teleop_process)(args, endpoint, web_port))
        url = teleop.url
        recorder = stack.enter_context(started(record_args, "era-record"))
        recorder.wait_line("recording", timeout=60)
        client = stack.enter_context(peer_client(endpoint))
        watcher = Watcher(client)
        client.wait_for(lambda c: c.state() is not None, timeout=120)
        page = stack.enter_context(browser(url, *VIEWPORT))
        wait_for_frames(page, 640, timeout_s=180)
        cdp = page.context.new_cdp_session(page)
        operator = Operator(client, scene, args.seed)
        stack.callback(operator.close)
        poller = Poller(client)
        stack.callback(poller.close)
        t_start = time.time()
        report.note(f"era-teleop pid {teleop.pid} at {url}, recorder pid {recorder.pid} -> {mcap}; soak started")
        report.table(COLUMNS, [], title="samples (printed as they come)")
        t_prev = t_start
        n_samples = round(args.minutes * 60 / args.sample_every)
        for k in range(1, n_samples + 1):
            due = t_start + k * args.sample_every
            while time.time() < due:
                # in the page's own wait, so Playwright keeps taking its events
                page.wait_for_timeout(min(1000.0, max(1.0, (due - time.time()) * 1e3)))
            now = time.time()
            pids = {"era-teleop": teleop.pid, "recorder": recorder.pid, **teleop.renderers()}
            s = {
                "t_s": now - t_start,
                "load": os.getloadavg()[0],
                "rss_mb": {name: rss_mb(pid) if pid else NAN for name, pid in pids.items()},
                "pids": pids,
                "js_heap_mb": js_heap_mb(cdp),
                "cuts": operator.cuts,
                "resets": operator.resets,
                "mcap_mb": mcap.stat().st_size / 2**20 if mcap.exists() else NAN,
                **watcher.interval(t_prev, now),
            }
            t_prev = now
            samples.append(s)
            print("| " + " | ".join(str(c) for c in sample_row(s)) + " |", flush=True)
            if in_process:
                s["heap"] = heap_figures()
            # tracing from the end of the warm-up; snapshots a third of the window later and at the end
            moments = (warm_s, warm_s + window_s / 3)
            if args.tracemalloc and ((len(probes) < 2 and s["t_s"] >= moments[len(probes)] - 1) or k == n_samples):
                probes.append(Probe.take(s["t_s"], args.tracemalloc))
            if not teleop.alive() or recorder.popen.poll() is not None:
                report.note("a process exited during the soak: stopping early")
                break
        operator.close()
        poller.close()
        result = {
            "samples": samples,
            "per_reset": watcher.per_reset(),
            "received": dict(watcher.received),
            "events": dict(watcher.events),
            "warnings": dict(watcher.warnings),
            "errors": list(watcher.errors),
            "worst_rtf_10s": watcher.worst_rtf(),
            "operator": {
                "cuts": operator.cuts,
                "resets": operator.resets,
                "failed": operator.failed,
                "infeasible_lines": operator.infeasible,
                "problems": operator.problems,
            },
            "poller": {"polls": poller.polls, "queries": poller.queries, "problems": poller.problems},
            "log_warnings": {"era-teleop": teleop.warnings(), "recorder": recorder.warnings()},
            "in_process": in_process,
        }
    if len(probes) == 3:
        result["probe"] = probe_report(report, *probes)
    return result


def warmup_s(minutes: float) -> float:
    """The warm-up left out of the growth: 10 minutes, or the first third of a shorter run."""
    return min(10 * 60.0, minutes * 60 / 3)


def summarize(args, report: harness.Report, result: dict) -> None:
    samples = result["samples"]
    report.table(COLUMNS, [sample_row(s) for s in samples], title="samples")
    if not samples:
        report.note("no samples")
        return
    warm_s = warmup_s(args.minutes)
    after = [s for s in samples if s["t_s"] >= warm_s - 1]
    t = [s["t_s"] for s in after]
    rows = []
    growth = {}
    series = {name: [s["rss_mb"][name] for s in samples] for name in PROCESSES}
    series["tab JS heap"] = [s["js_heap_mb"] for s in samples]
    for name, values in series.items():
        tail = values[len(samples) - len(after) :]
        slope = slope_per_10min(t, tail)
        growth[name] = slope
        rows.append(
            [
                name,
                fmt(values[0]),
                fmt(tail[0]) if tail else "-",
                fmt(values[-1]),
                fmt(slope, ".2f"),
                "-" if slope != slope else ("yes" if slope < TARGET_MB_PER_10MIN else "no"),
            ]
        )
    report.table(
        [
            "process",
            "first MB",
            f"at {warm_s / 60:.1f} min MB",
            "last MB",
            "growth after warm-up, MB / 10 min",
            "< 1 MB / 10 min",
        ],
        rows,
        title=f"memory growth after {warm_s / 60:.1f} min of warm-up (least squares over {len(after)} samples)",
    )
    if after and "heap" in after[0]:
        rows = []
        for key in after[0]["heap"]:
            values = [s["heap"].get(key, NAN) for s in after]
            unit = "" if key in ("pymalloc_blocks", "gc_objects") else " MB"
            slope = slope_per_10min(t, values)
            rows.append(
                [key.replace("_", " "), fmt(values[0], ".1f"), fmt(values[-1], ".1f"), f"{fmt(slope, '.2f')}{unit}"]
            )
        rss = [s["rss_mb"]["era-teleop"] for s in after]
        rows.insert(0, ["RSS MB", fmt(rss[0]), fmt(rss[-1]), f"{fmt(slope_per_10min(t, rss), '.2f')} MB"])
        report.table(["in-process heap", "after warm-up", "last", "per 10 min"], rows, title="where the growth is")
    per_reset = result["per_reset"]
    matched = sum(1 for r in per_reset if r["dropped"] == r["gaps"])
    gaps = sum(s["gaps"] for s in samples)
    explained = sum(s["gaps_explained"] for s in samples)
    js_gaps = sum(s["gaps_joint_states"] for s in samples)
    js_unexplained = sum(s["gaps_joint_states_unexplained"] for s in samples)
    rtfs = [s["rtf"] for s in samples if s["rtf"] == s["rtf"]]
    minutes = samples[-1]["t_s"] / 60
    mcap_rate = samples[-1]["mcap_mb"] / minutes if minutes else NAN
    op = result["operator"]
    rows = [
        ["length", f"{minutes:.1f} min, {len(samples)} samples"],
        ["load average (1 min) over the samples", harness.spread([s["load"] for s in samples], ".2f")],
        [
            "cuts done / resets / failed cuts / lines the check refused",
            f"{op['cuts']} / {op['resets']} / {op['failed']} / {op['infeasible_lines']}",
        ],
        ["seq gaps, all keys (explained by a reset)", f"{gaps} ({explained})"],
        ["joint-state seq gaps (not explained by a reset)", f"{js_gaps} ({js_unexplained})"],
        ["resets whose explained gaps equal the count their event reports", f"{matched} of {len(per_reset)}"],
        ["RTF per interval, median (min..max)", harness.spread(rtfs, ".4f")],
        ["RTF, worst 10 s window", fmt(result["worst_rtf_10s"], ".4f")],
        ["error events and rejections", str(len(result["errors"]))],
        ["warning events by code", ", ".join(f"{k} {v}" for k, v in result["warnings"].items()) or "none"],
        ["MCAP file", f"{fmt(samples[-1]['mcap_mb'])} MB, {fmt(mcap_rate)} MB/min"],
        [
            "log warnings era-teleop / recorder",
            f"{len(result['log_warnings']['era-teleop'])} / {len(result['log_warnings']['recorder'])}",
        ],
    ]
    report.table(["soak", "value"], rows, title="summary")
    for name in ("era-teleop", "recorder"):
        for line in result["log_warnings"][name][:10]:
            report.note(f"{name} log: {line}")
    for problem in op["problems"][:10] + result["poller"]["problems"][:10]:
        report.note(f"problem: {problem}")
    for e in result["errors"][:10]:
        report.note(f"error event: {e['code']}: {e['message']}")
    mismatched = [r for r in per_reset if r["dropped"] != r["gaps"]]
    for r in mismatched[:5]:
        report.note(f"reset: event says {r['dropped']} dropped, gaps explained {r['gaps']} ({r['by_key']})")
    report.data.update(result)
    report.data["growth_mb_per_10min"] = growth
    report.data["warmup_s"] = warm_s


def plot(path: Path, result: dict, warm_s: float) -> str:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "no plot: matplotlib is not installed (it is the optional `plot` extra: pip install -e '.[plot]')"
    samples = result["samples"]
    t = np.array([s["t_s"] / 60 for s in samples])
    warm = int(np.searchsorted(t, warm_s / 60 - 1 / 60))  # the first sample after the warm-up
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True, height_ratios=[3, 2.2, 1.2])
    for name in (*PROCESSES, "tab JS heap"):
        values = np.array([s["js_heap_mb"] if name == "tab JS heap" else s["rss_mb"][name] for s in samples])
        (line,) = axes[0].plot(t, values, marker=".", label=name)
        if warm < len(values):
            axes[1].plot(t[warm:], values[warm:] - values[warm], marker=".", color=line.get_color())
    for ax in axes[:2]:
        ax.axvline(warm_s / 60, color="grey", lw=0.8, ls="--")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("RSS / JS heap (MB)")
    axes[0].legend(fontsize=7, ncol=3, loc="upper left")
    axes[1].set_ylabel("change after warm-up (MB)")
    ax = axes[2]
    ax.plot(t, [s["mcap_mb"] for s in samples], color="k", marker=".")
    ax.set_ylabel("MCAP (MB)")
    ax.set_xlabel("minutes into the soak")
    ax.grid(alpha=0.3)
    fig.suptitle("era-teleop soak: memory per process, recording size", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return f"wrote {path}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="length of the soak (default 60)")
    parser.add_argument("--sample-every", type=float, default=60.0, help="s between samples (default 60)")
    parser.add_argument("--delay", type=float, default=0.5, help="link delay each way, s (default 0.5)")
    parser.add_argument("--seed", type=int, default=27, help="the cut lines' random seed")
    parser.add_argument("--mcap", type=Path, help="the recording (default: a temporary file, removed after)")
    parser.add_argument("--plot", type=Path, metavar="PATH", help="a PNG of memory and file size over time")
    parser.add_argument(
        "--in-process",
        action="store_true",
        help="run the sim and the console in this process (what era-teleop runs) and sample its heap: "
        "malloc in use and held (mallinfo2), pymalloc blocks, gc objects",
    )
    parser.add_argument(
        "--tracemalloc",
        type=int,
        default=0,
        metavar="FRAMES",
        help="--in-process, and tracemalloc FRAMES deep from the end of the warm-up: what grew from a "
        "third into the rest of the run to its end, by traceback and by line, and gc objects by type",
    )
    parser.add_argument("--timeout", type=float, help="watchdog: kill the run after S s (default: the run + 600)")
    args = harness.parse_args(parser, argv, quick={"minutes": 2.0, "sample_every": 15.0})
    if args.timeout is None:
        args.timeout = args.minutes * 60 + 600
    report = harness.Report("bench_soak", args.json, minutes=args.minutes, delay_s=args.delay)
    with harness.bounded(args.timeout, "the soak"):
        result = run(args, report)
    summarize(args, report, result)
    if args.plot:
        report.note(plot(args.plot, result, warmup_s(args.minutes)))
    report.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
