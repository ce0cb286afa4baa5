"""Console CPU per camera frame (issue 5, ported to the pane worker of issue 11); shared benchmark helpers.

``era-sim`` (``python -m sim_server``, zero link delay, 640x480 cameras) and ``era-console``
(``python -m console --connect``) run as two processes, with one headless Debian Chromium tab
(Playwright, ``tests/browser.py``'s flags, 1500x950) on the console. The page's camera panes are
drawn by a Worker (``console/static/frames_worker.js``) from the console's ``/era/frames``
websocket (``console/frame_channel.py``); the run waits until both panes show a 640x480 frame
(``tests/browser.PANES_DRAWN``), then shrinks viser's 3D viewport to 64x48 css px, so software
WebGL leaves the page as much CPU as it can and the panes take every frame they are sent.

The wrist keeps turning (joints 5 and 6 back and forth, ``Driver``, through a ``TeleopClient`` of
this process): both cameras ride on the last link, so every frame differs and the sim renders and
sends every one (a still arm gives ``unchanged`` frames, which the console forwards without bytes).

Per timed window: the console's CPU (utime+stime from ``/proc/<pid>/stat``, all its threads, and
any process it starts), the same for the sim and the processes it starts (the camera renderer),
the frames the sim delivers to a separate ``TeleopClient`` (``FrameRecorder``) and the frames the
page shows: the pane worker's pixel sampler (``eraConsole.ask('sample')`` / ``'take'``) records
every change of a pane's pixels with the seq drawn there; distinct seqs are frames shown. Runs:
``--no-cameras``, cameras at 15 then 30 fps, ``--no-cameras`` again (the baseline is both
no-camera runs). Extra console CPU per second / frames delivered per second (both cameras), as a
ratio to one ``cv2.imdecode`` + ``cv2.imencode`` (quality 80) of a 640x480 sim frame, timed in this
process in the same run. Frames shown / delivered and arrival → shown latency on the full page are
``bench_panes.py``'s (it replaces this script's former parts (a) and (b), which read viser's
``<img>`` panes).

Also imported by the other benchmarks: ``CAMERAS``, ``Proc``/``started``/``free_port``/``link_args``
(processes on loopback), ``FrameRecorder``, ``Driver``, ``wait_for_frames``, ``percentile``.

Run from the repository root::

    python benchmarks/bench_console.py                       # about 3 minutes
    python benchmarks/bench_console.py --windows 5 --window 8
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from console.client import TeleopClient
from era_common.cameras import CAMERA_NAMES, DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX
from era_common.zenoh_session import ZenohOptions

ROOT = Path(__file__).resolve().parents[1]
CAMERAS = CAMERA_NAMES  # DOM order of the panes (the console shows them in registry order)
CLK_TCK = os.sysconf("SC_CLK_TCK")

# -- processes -------------------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Proc:
    """A subprocess of ours, its output collected; stopped by SIGINT to its own PID (then SIGKILL)."""

    def __init__(self, args: list[str], name: str, new_session: bool = False):
        """``new_session``: start it in a session of its own (``start_new_session``; see bench_cameras)."""
        self.name = name
        self.lines: list[str] = []
        self.popen = subprocess.Popen(
            [sys.executable, *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=os.environ | {"PYTHONUNBUFFERED": "1"},
            start_new_session=new_session,
        )
        self.pid = self.popen.pid
        threading.Thread(target=lambda: self.lines.extend(self.popen.stdout), daemon=True).start()

    def wait_line(self, text: str, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while not any(text in line for line in self.lines):
            if self.popen.poll() is not None:
                raise RuntimeError(f"{self.name} exited:\n" + "".join(self.lines[-30:]))
            if time.monotonic() > deadline:
                raise RuntimeError(f"{self.name} not ready in {timeout} s:\n" + "".join(self.lines[-30:]))
            time.sleep(0.1)

    def cpu_s(self) -> float:
        """utime + stime of the process (all its threads), s."""
        with open(f"/proc/{self.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK  # fields 14, 15 of proc(5)

    def warnings(self) -> list[str]:
        return [line.strip() for line in self.lines if "WARNING" in line or "ERROR" in line]

    def stop(self) -> None:
        if self.popen.poll() is None:
            os.kill(self.pid, signal.SIGINT)
            try:
                self.popen.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.kill(self.pid, signal.SIGKILL)
                self.popen.wait(timeout=5)


@contextlib.contextmanager
def started(args: list[str], name: str) -> Iterator[Proc]:
    proc = Proc(args, name)
    try:
        yield proc
    finally:
        proc.stop()


def link_args(endpoint_flag: str, endpoint: str) -> list[str]:
    return [endpoint_flag, endpoint, "--up-delay", "0", "--down-delay", "0", "--log-level", "INFO"]


# -- frames seen by a separate TeleopClient --------------------------------------------------------


class FrameRecorder:
    """A ``TeleopClient`` of its own: per camera frame, (camera, seq, arrival wall s, crc32, size)."""

    def __init__(self, endpoint: str):
        self.client = TeleopClient(ZenohOptions(mode="peer", connect=[endpoint]))
        self._lock = threading.Lock()
        self.frames: list[tuple[str, int, float, int, int]] = []
        self.sample_jpeg: bytes | None = None
        self.client.add_listener(self._on)

    def _on(self, kind: str, body: dict) -> None:
        if not kind.startswith("camera/"):
            return
        frame = self.client.latest_frame(kind[len("camera/") :])
        if frame is None or frame.meta.get("seq") != body.get("seq"):
            return  # overtaken by a newer frame already (not seen so far)
        with self._lock:
            self.frames.append(
                (frame.camera, frame.meta["seq"], frame.received_s, zlib.crc32(frame.jpeg), len(frame.jpeg))
            )
            if frame.meta.get("width") == 640 and frame.meta.get("height") == 480:
                self.sample_jpeg = frame.jpeg

    def snapshot(self) -> list[tuple[str, int, float, int, int]]:
        with self._lock:
            return list(self.frames)

    def count(self, t0: float, t1: float) -> dict[str, tuple[int, int]]:
        """Per camera: frames that arrived in [t0, t1) and how many of them differ from the one before."""
        counts = {name: [0, 0] for name in CAMERAS}
        previous: dict[str, int] = {}
        for camera, _seq, t, crc, _n in self.snapshot():
            if camera not in counts:
                continue
            if t0 <= t < t1:
                counts[camera][0] += 1
                counts[camera][1] += previous.get(camera) != crc
            previous[camera] = crc
        return {name: (n, changed) for name, (n, changed) in counts.items()}

    def close(self) -> None:
        self.client.close()


#: Wrist goals the driver alternates between (rad): both cameras ride on the last link, so their
#: images change every frame while the wrist turns. A still scene gives ``unchanged`` frames (the same
#: JPEG, a fresh stamp), so the page would show no new frame.
WRIST_GOALS = (np.array([0.0, 0.0, 0.0, 0.0, 0.35, 0.35]), np.array([0.0, 0.0, 0.0, 0.0, -0.35, -0.35]))
SWITCH_WITHIN_RAD = 0.08  # send the other goal before the arm stops: it never stands still


class Driver:
    """Keeps the wrist turning back and forth (joints 5 and 6) through ``client``, from a thread."""

    def __init__(self, client: TeleopClient):
        self.client = client
        self._stop = threading.Event()
        self._goal = 0
        self.commands = 0
        self._thread = threading.Thread(target=self._run, name="bench-driver", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        with contextlib.suppress(TimeoutError):
            self.client.wait_for(lambda c: c.state() is not None, timeout=60)
        self.client.move_joints(WRIST_GOALS[self._goal])
        self.commands += 1
        while not self._stop.wait(0.05):
            state = self.client.state()
            if state is None:
                continue
            if np.max(np.abs(np.array(state["position"]) - WRIST_GOALS[self._goal])) < SWITCH_WITHIN_RAD:
                self._goal = 1 - self._goal
                self.client.move_joints(WRIST_GOALS[self._goal])
                self.commands += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)


# -- the page --------------------------------------------------------------------------------------

#: Installed in the page: counts animation frames (viser's 3D view draws in them).
RAF_JS = "() => { window.__raf = 0; const tick = () => { __raf += 1; requestAnimationFrame(tick); }; tick(); }"

#: Viser's 3D viewport: the largest canvas that is not a camera pane (``era-cam-<name>``).
GL_CANVAS_JS = """
() => [...document.querySelectorAll('canvas:not([id^=era-cam])')]
  .sort((a, b) => b.width * b.height - a.width * a.height)[0]
"""
#: Shrink the 3D viewport to 64x48 css px; the camera panes (fixed over it) and the control panel
#: are untouched. Returns the WebGL buffer size before.
SHRINK_3D_JS = f"""
() => {{
  const gl = ({GL_CANVAS_JS})();
  let box = gl;
  while (box && box.style.flexGrow !== '1') box = box.parentElement;
  box = box || gl.parentElement.parentElement;
  Object.assign(box.style, {{ flex: 'none', width: '64px', height: '48px' }});
  return [gl.width, gl.height];
}}
"""
GL_SIZE_JS = f"() => {{ const gl = ({GL_CANVAS_JS})(); return [gl.width, gl.height]; }}"


def _tests_browser():
    """``tests/browser.py`` (this repository's Chromium flags and page predicates)."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from tests import browser as tests_browser

    return tests_browser


@contextlib.contextmanager
def browser(url: str) -> Iterator:
    """One headless Chromium page on the console at ``url``, once its telemetry is live."""
    with _tests_browser().chromium_page(url) as page:
        page.wait_for_selector("text=Telemetry live", timeout=120_000)
        page.evaluate(RAF_JS)
        yield page


def wait_for_frames(page, width: int, timeout_s: float = 120.0, height: int | None = None) -> None:
    """Until every camera pane shows a ``width`` x ``height`` frame that is not all black.

    ``height`` defaults to ``width`` at the registry's default aspect (640x480). Read from the
    panes' pixels by the pane worker (``tests/browser.PANES_DRAWN``).
    """
    if height is None:
        height = width * DEFAULT_HEIGHT_PX // DEFAULT_WIDTH_PX
    page.wait_for_function(_tests_browser().PANES_DRAWN, arg=[list(CAMERAS), width, height], timeout=timeout_s * 1e3)


def shown_seqs(samples: list) -> dict[str, set[int]]:
    """Per camera, the seqs the pane sampler saw drawn (``eraConsole.ask('take')``: [name, seq, page ms])."""
    seen: dict[str, set[int]] = {name: set() for name in CAMERAS}
    for name, seq, _t_ms in samples:
        if name in seen and seq is not None:
            seen[name].add(seq)
    return seen


def measure_windows(page, recorder: FrameRecorder, windows: int, duration_s: float, on_window) -> list[dict]:
    """``windows`` back-to-back windows: ``on_window()`` at both ends, the frames delivered to
    ``recorder``, the frames the panes showed (distinct seqs per camera) and the page's rAF rate."""
    page.evaluate("() => window.eraConsole.ask('sample')")  # the pane worker's pixel sampler, every 4 ms
    time.sleep(1.0)
    previous = shown_seqs(page.evaluate("() => window.eraConsole.ask('take')"))
    rows = []
    for _ in range(windows):
        row = {"t0": time.time(), "raf0": page.evaluate("() => __raf"), "start": on_window()}
        time.sleep(duration_s)
        row["end"] = on_window()
        samples = page.evaluate("() => window.eraConsole.ask('take')")
        raf1 = page.evaluate("() => __raf")
        row["t1"] = time.time()
        row["raf_hz"] = (raf1 - row["raf0"]) / (row["t1"] - row["t0"])
        row["delivered"] = recorder.count(row["t0"], row["t1"])
        seen = shown_seqs(samples)
        # A frame drawn before the window whose pixels change again in it (the overlay) is not new.
        row["shown"] = {name: len(seen[name] - previous[name]) for name in CAMERAS}
        previous = seen
        rows.append(row)
    return rows


def percentile(values, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else float("nan")


# -- console CPU per camera frame: era-sim + era-console ------------------------------------------


def decode_encode_s(jpeg: bytes, repeats: int = 5, n: int = 60) -> tuple[float, float]:
    """Median thread-CPU and wall time (s) of one cv2.imdecode + cv2.imencode (quality 80)."""
    params = [cv2.IMWRITE_JPEG_QUALITY, 80]
    buf = np.frombuffer(jpeg, dtype=np.uint8)
    cv2.imencode(".jpg", cv2.imdecode(buf, cv2.IMREAD_COLOR), params)  # warm-up
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.thread_time(), time.perf_counter()
        for _ in range(n):
            ok, _out = cv2.imencode(".jpg", cv2.imdecode(buf, cv2.IMREAD_COLOR), params)
            assert ok
        cpu.append((time.thread_time() - c0) / n)
        wall.append((time.perf_counter() - w0) / n)
    return statistics.median(cpu), statistics.median(wall)


def tree_cpu_s(proc: Proc) -> float:
    """utime + stime (s) of ``proc`` and of every process below it (the sim's camera renderer)."""
    from bench_load import descendants  # imports this module: not at the top

    return proc.cpu_s() + sum(cpu for cpu, _start in descendants(proc.pid).values())


def run_configuration(fps: float | None, windows: int, window_s: float, warmup_s: float) -> dict:
    """One sim + console + page; ``fps`` None: ``--no-cameras``."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    web_port, zenoh_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    sim_args = ["-m", "sim_server", *link_args("--listen", endpoint)]
    sim_args += ["--no-cameras"] if fps is None else ["--camera-fps", f"{fps:g}"]
    console_args = ["-m", "console", "--port", str(web_port), "--connect", endpoint, "--log-level", "INFO"]
    with started(sim_args, "era-sim") as sim, started(console_args, "era-console") as console:
        sim.wait_line("sim server up")
        console.wait_line("era-console ready")
        recorder = FrameRecorder(endpoint)
        driver = Driver(recorder.client)
        try:
            with browser(f"http://127.0.0.1:{web_port}") as page:
                if fps is not None:
                    wait_for_frames(page, 640)
                gl_before = page.evaluate(SHRINK_3D_JS)
                with contextlib.suppress(PlaywrightTimeout):  # reported below: the buffer size after
                    page.wait_for_function(f"() => ({GL_SIZE_JS})()[0] <= 128", timeout=30_000)
                time.sleep(warmup_s)
                gl_after = page.evaluate(GL_SIZE_JS)
                load0 = os.getloadavg()[0]
                wins = measure_windows(
                    page, recorder, windows, window_s, on_window=lambda: (tree_cpu_s(console), tree_cpu_s(sim))
                )
                load1 = os.getloadavg()[0]
        finally:
            driver.close()
            recorder.close()
        warns = sim.warnings() + console.warnings()
    rows = []
    for w in wins:
        dt = w["t1"] - w["t0"]
        rows.append(
            {
                "console_cpu": (w["end"][0] - w["start"][0]) / dt,
                "sim_cpu": (w["end"][1] - w["start"][1]) / dt,
                "delivered": sum(n for n, _changed in w["delivered"].values()) / dt,
                "changed": sum(changed for _n, changed in w["delivered"].values()) / dt,
                "shown": sum(w["shown"].values()) / dt,
                "raf_hz": w["raf_hz"],
            }
        )
    return {
        "rows": rows,
        "sample_jpeg": recorder.sample_jpeg,
        "gl_px": (gl_before, gl_after),
        "load": (load0, load1),
        "warnings": warns,
        "commands": driver.commands,
    }


def run_cpu(fps_list: list[float], windows: int, window_s: float, warmup_s: float) -> None:
    print("## Console CPU per camera frame: era-sim + era-console (two processes), one browser tab")
    print()
    measured: dict = {None: []}
    notes, sample_jpeg = [], None
    for fps in [None, *fps_list, None]:  # None: the --no-cameras baseline, first and last
        res = run_configuration(fps, windows, window_s, warmup_s)
        measured[fps] = measured[fps] + res["rows"] if fps is None else res["rows"]
        sample_jpeg = res["sample_jpeg"] or sample_jpeg
        label = "no cameras" if fps is None else f"{fps:g} fps"
        notes.append(
            f"{label}: load average {res['load'][0]:.2f} -> {res['load'][1]:.2f} over the windows; WebGL buffer "
            f"{res['gl_px'][0]} -> {res['gl_px'][1]} px (shrunk); {res['commands']} wrist commands; "
            f"{len(res['warnings'])} warnings" + (f", last: {res['warnings'][-1][24:120]!r}" if res["warnings"] else "")
        )
    if sample_jpeg is None:
        sys.exit("no 640x480 frame was received: cannot time the decode + encode reference")
    ref_cpu, ref_wall = decode_encode_s(sample_jpeg)
    base = statistics.median(r["console_cpu"] for r in measured[None])
    print(
        f"{windows} windows of {window_s:g} s per configuration after {warmup_s:g} s warm-up; medians over windows; "
        "3D view shrunk; wrist turning. Reference: cv2.imdecode + cv2.imencode (q 80) of a "
        f"{len(sample_jpeg) / 1024:.0f} KiB 640x480 sim frame = {ref_cpu * 1e3:.2f} ms thread CPU "
        f"({ref_wall * 1e3:.2f} ms wall), median of 5 x 60 in this process"
    )
    print()
    print(
        "| sim cameras | console CPU, cores (min..max) | extra over no-cameras | frames delivered/s (both) | "
        "of which changed | frames shown/s (page, both) | extra CPU ms / delivered frame | ratio to dec+enc | "
        "page rAF/s | sim CPU incl. renderer (cores) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for fps in [None, *fps_list]:
        rows = measured[fps]
        cpu = statistics.median(r["console_cpu"] for r in rows)
        spread = f"{min(r['console_cpu'] for r in rows):.3f}..{max(r['console_cpu'] for r in rows):.3f}"
        med = {k: statistics.median(r[k] for r in rows) for k in ("sim_cpu", "delivered", "changed", "shown", "raf_hz")}
        common = f"{med['delivered']:.1f} | {med['changed']:.1f} | {med['shown']:.1f}"
        tail = f"{med['raf_hz']:.1f} | {med['sim_cpu']:.2f} |"
        if fps is None:
            label = f"off (--no-cameras), {len(rows)} windows, before and after"
            print(f"| {label} | {cpu:.3f} ({spread}) | - | {common} | - | - | {tail}")
            continue
        per_delivered = statistics.median((r["console_cpu"] - base) / r["delivered"] for r in rows if r["delivered"])
        print(
            f"| {fps:g} fps | {cpu:.3f} ({spread}) | {cpu - base:+.3f} | {common} | "
            f"{per_delivered * 1e3:+.2f} | {per_delivered / ref_cpu:+.2f} | {tail}"
        )
    print()
    print(
        f"CPU time resolution: 1/{CLK_TCK} s per reading, "
        f"i.e. {2 / CLK_TCK / window_s:.4f} cores per {window_s:g} s window"
    )
    print("console CPU = utime+stime of era-console (and any process it starts) per wall second (1.0 = one core)")
    for note in notes:
        print(note)
    print()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fps", type=float, nargs="+", default=[15.0, 30.0], help="camera fps (default 15 30)")
    parser.add_argument("--windows", type=int, default=3, help="timed windows per configuration (default 3)")
    parser.add_argument("--window", type=float, default=6.0, help="seconds per window (default 6)")
    parser.add_argument("--warmup", type=float, default=3.0, help="seconds after the frames show (default 3)")
    args = parser.parse_args(argv)
    if args.windows < 1:
        parser.error("--windows must be at least 1")
    if args.window <= 0 or args.warmup < 0:
        parser.error("--window must be positive and --warmup not negative")
    if any(f <= 0 for f in args.fps):
        parser.error("--fps values must be positive")
    print(
        f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.2f} at start, {time.strftime('%Y-%m-%d %H:%M')}"
    )
    print()
    t0 = time.monotonic()
    run_cpu(args.fps, args.windows, args.window, args.warmup)
    print(f"total {time.monotonic() - t0:.0f} s, load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
