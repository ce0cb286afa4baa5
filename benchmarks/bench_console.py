"""Console benchmarks (issue 5): camera frame rate in the browser, display latency, console CPU per frame.

Every run keeps the wrist turning (joints 5 and 6 back and forth, through a ``TeleopClient`` of this
process): both cameras ride on the last link, so every frame differs. With a still arm the JPEGs are
byte-identical, viser skips assigning an image equal to the current one, and the page shows no new
frame at all (correctly: nothing changed).

(a) Page fps: ``era-teleop`` (``python -m console.launcher``, zero link delay) at ``--camera-fps`` 15
    and 30, the page in headless Debian Chromium (Playwright, ``tests/browser.py``'s flags, 1500x950).
    A MutationObserver counts the ``src`` changes of each camera ``<img>`` (viser makes a new
    ``blob:`` URL per frame) over timed windows; compared with the configured fps and with the fps
    the sim delivers over Zenoh in the same window, counted by a separate ``TeleopClient`` in this
    process (also its ``rate_hz('camera/<name>')``, sampled every second). Two page variants, same
    page: the full page, then with the 3D viewport shrunk to 64x48 css px (the control panel and its
    camera panes unchanged): headless Chromium renders WebGL in software (SwiftShader), and the
    page's animation-frame rate (also reported) turns out to gate the panes.

(b) Display latency: that ``TeleopClient`` records each camera frame's arrival wall time and the
    CRC-32 of its JPEG. The page wraps ``URL.createObjectURL`` to keep each image Blob, CRCs its
    bytes, and records ``performance.timeOrigin + performance.now()`` when the blob URL was made
    (url), the ``<img>`` src set (src), its ``load`` event (load) and the next animation frame
    (frame). Frames are matched by CRC to the latest arrival not after the page time (exact; the
    camera label is no use: it is rewritten only every 4th refresh, 5 Hz). Reported: median and p95
    of page time - arrival time (same system clock; the measured offset is printed as a check). It
    includes: the wait for the console's next refresh (20 Hz: 0-50 ms), viser's message window and
    websocket, the client's message queue (drained in the render loop when a batch holds scene
    updates), React's commit, and for load/frame the image decode and the next frame.

(c) Console CPU per camera frame: ``era-sim`` and ``era-console`` as two processes (zero delay), a
    browser on the console (3D view shrunk, so the page takes as many frames as it can); the
    console's utime+stime from ``/proc/<pid>/stat`` over timed windows, cameras at 15 and 30 fps,
    and with ``--no-cameras`` before and after (baseline, same run). Extra CPU per second / frames
    delivered per second (both cameras), as a ratio to one ``cv2.imdecode`` + ``cv2.imencode``
    (quality 80) of a 640x480 sim frame, timed in this process in the same run.

Run from the repository root::

    python benchmarks/bench_console.py                      # all three, about 6.5 minutes
    python benchmarks/bench_console.py --only page          # (a) + (b)
    python benchmarks/bench_console.py --only cpu --windows 5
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
from era_common.cameras import CAMERA_NAMES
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

    def __init__(self, args: list[str], name: str):
        self.name = name
        self.lines: list[str] = []
        self.popen = subprocess.Popen(
            [sys.executable, *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=os.environ | {"PYTHONUNBUFFERED": "1"},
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
#: images change every frame while the wrist turns. A still scene renders byte-identical JPEGs, and
#: viser skips a prop assignment equal to the current value, so the page would show no new frame.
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

#: Installed in the page: records every camera <img> src change with page wall times (ms) and the
#: CRC-32 of the image bytes. ``URL.createObjectURL`` is wrapped so the Blob behind each URL is kept:
#: its bytes stay readable even after viser revokes the URL on the next frame.
OBSERVER_JS = """
() => {
  const table = new Uint32Array(256);
  for (let n = 0; n < 256; n++) {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    table[n] = c >>> 0;
  }
  const crc32 = (bytes) => {
    let c = 0xffffffff;
    for (let i = 0; i < bytes.length; i++) c = table[(c ^ bytes[i]) & 0xff] ^ (c >>> 8);
    return (c ^ 0xffffffff) >>> 0;
  };
  const now = () => performance.timeOrigin + performance.now();
  const era = (window.__era = { events: [], bySrc: new Map(), blobs: new Map(), raf: 0, pending: 0 });
  const tick = () => { era.raf++; requestAnimationFrame(tick); };
  requestAnimationFrame(tick);
  const createObjectURL = URL.createObjectURL.bind(URL);
  URL.createObjectURL = (obj) => {
    const url = createObjectURL(obj);
    if (obj instanceof Blob && obj.type.startsWith('image/')) era.blobs.set(url, { blob: obj, t: now() });
    return url;
  };
  const isPane = (i) => (i.getAttribute('src') || '').startsWith('blob:');
  const record = (img) => {
    const src = img.getAttribute('src') || '';
    if (!src.startsWith('blob:') || era.bySrc.has(src)) return;
    const t = now();
    const made = era.blobs.get(src);
    era.blobs.delete(src);
    const ev = {
      pane: [...document.querySelectorAll('img')].filter(isPane).indexOf(img),
      t_url: made ? made.t : null, t_src: t, t_load: null, t_frame: null, crc: null, len: null,
    };
    era.events.push(ev);
    era.bySrc.set(src, ev);
    if (made) {
      era.pending++;
      made.blob.arrayBuffer().then((b) => {
        ev.crc = crc32(new Uint8Array(b));
        ev.len = b.byteLength;
      }).finally(() => { era.pending--; });
    }
    for (const [url, v] of era.blobs) if (t - v.t > 10000) era.blobs.delete(url);
  };
  document.addEventListener('load', (e) => {
    const img = e.target;
    if (!(img instanceof HTMLImageElement)) return;
    const ev = era.bySrc.get(img.getAttribute('src') || '');
    if (ev === undefined || ev.t_load !== null) return;
    ev.t_load = now();
    requestAnimationFrame(() => { ev.t_frame = now(); });
  }, true);
  new MutationObserver((mutations) => {
    for (const m of mutations) {
      if (m.type === 'attributes' && m.target instanceof HTMLImageElement) record(m.target);
      for (const node of m.addedNodes || []) {
        if (node instanceof HTMLImageElement) record(node);
        else if (node.querySelectorAll) node.querySelectorAll('img').forEach(record);
      }
    }
  }).observe(document.body, { subtree: true, childList: true, attributes: true, attributeFilter: ['src'] });
  return true;
}
"""

#: All events so far (once no CRC is pending, or after the timeout); clears them.
TAKE_EVENTS_JS = """
async (timeoutMs) => {
  const era = window.__era;
  const t0 = performance.now();
  while (era.pending > 0 && performance.now() - t0 < timeoutMs) await new Promise((r) => setTimeout(r, 50));
  const out = era.events.map((e) => ({ ...e }));
  era.events = [];
  era.bySrc.clear();
  return out;
}
"""

RAF_JS = "() => [window.__era.raf, performance.timeOrigin + performance.now()]"

#: Shrink the 3D viewport to 64x48 css px (the control panel and its camera panes are untouched).
SHRINK_3D_JS = """
() => {
  const canvases = [...document.querySelectorAll('canvas')];
  const gl = canvases.sort((a, b) => b.width * b.height - a.width * a.height)[0];
  let box = gl;
  while (box && box.style.flexGrow !== '1') box = box.parentElement;
  box = box || gl.parentElement.parentElement;
  Object.assign(box.style, { flex: 'none', width: '64px', height: '48px' });
  return [gl.width, gl.height];
}
"""
GL_SIZE_JS = "() => [...document.querySelectorAll('canvas')].map((c) => c.width * c.height).sort((a, b) => b - a)[0]"


@contextlib.contextmanager
def browser(url: str) -> Iterator:
    sys.path.insert(0, str(ROOT))
    from tests.browser import chromium_page  # the flags this repository's tests use

    with chromium_page(url) as page:
        page.wait_for_selector("text=Telemetry live", timeout=120_000)
        page.evaluate(OBSERVER_JS)
        yield page


def clock_offset_ms(page, n: int = 15) -> tuple[float, float]:
    """(page wall ms - Python wall ms, half round trip ms) of the fastest of ``n`` evaluates."""
    best = None
    for _ in range(n):
        t0 = time.time()
        t_page = page.evaluate("() => performance.timeOrigin + performance.now()")
        t1 = time.time()
        sample = (1e3 * (t1 - t0) / 2, t_page - 1e3 * (t0 + t1) / 2)
        best = sample if best is None or sample < best else best
    return best[1], best[0]


def wait_for_frames(page, width: int, timeout_s: float = 120.0) -> None:
    page.wait_for_function(
        f"() => [...document.querySelectorAll('img')].filter(i => i.src.startsWith('blob:') && "
        f"i.naturalWidth === {width}).length >= 2",
        timeout=timeout_s * 1e3,
    )


def measure_windows(page, recorder: FrameRecorder, windows: int, duration_s: float, on_window=None) -> dict:
    """``windows`` back-to-back windows: per window the frames delivered to ``recorder``, its
    ``rate_hz`` samples, the page's rAF rate and the page events (assigned by their src-set time)."""
    offset_ms, half_rtt_ms = clock_offset_ms(page)
    page.evaluate(TAKE_EVENTS_JS, 0)  # drop what came before
    rows = []
    for _ in range(windows):
        row = {"t0": time.time(), "raf0": page.evaluate(RAF_JS), "rate_hz": {name: [] for name in CAMERAS}}
        if on_window is not None:
            row["start"] = on_window()
        while time.time() - row["t0"] < duration_s:
            time.sleep(min(1.0, max(0.0, duration_s - (time.time() - row["t0"]))))
            for name in CAMERAS:
                row["rate_hz"][name].append(recorder.client.rate_hz(f"camera/{name}"))
        row["t1"] = time.time()
        if on_window is not None:
            row["end"] = on_window()
        raf1 = page.evaluate(RAF_JS)
        row["raf_hz"] = (raf1[0] - row["raf0"][0]) / max(1e-3 * (raf1[1] - row["raf0"][1]), 1e-9)
        row["delivered"] = recorder.count(row["t0"], row["t1"])
        row["events"] = []
        rows.append(row)
    events = page.evaluate(TAKE_EVENTS_JS, 5000)
    offset_after_ms, half_rtt_after_ms = clock_offset_ms(page)
    # Page and Python read the same system wall clock; the measured offset is only a check (a busy
    # page answers late, which biases it by up to the half round trip), so it is not applied.
    for e in events:
        t = e["t_src"] / 1e3
        for row in rows:
            if row["t0"] <= t < row["t1"]:
                row["events"].append(e)
    return {
        "rows": rows,
        "offsets_ms": (offset_ms, offset_after_ms),
        "half_rtt_ms": max(half_rtt_ms, half_rtt_after_ms),
        "pending": sum(e["crc"] is None for e in events),
    }


def percentile(values, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else float("nan")


# -- (a) + (b): era-teleop, page fps and display latency -------------------------------------------

VARIANTS = ("full page", "3D view shrunk")
CLOCK_SLACK_S = 0.005  # page and Python clocks: the same system clock, read through different APIs


def page_rows(fps: float, variant: str, res: dict, by_crc: dict) -> tuple[list[dict], dict]:
    """Fps rows per camera and latency samples (ms) of one measured variant."""
    rows = []
    wins = res["rows"]
    dts = [w["t1"] - w["t0"] for w in wins]
    for name_i, name in enumerate(CAMERAS):
        page_fps = [sum(e["pane"] == name_i for e in w["events"]) / dt for w, dt in zip(wins, dts, strict=True)]
        sim_fps = [w["delivered"][name][0] / dt for w, dt in zip(wins, dts, strict=True)]
        changed = [w["delivered"][name][1] / dt for w, dt in zip(wins, dts, strict=True)]
        rows.append(
            {
                "fps": fps,
                "variant": variant,
                "camera": name,
                "page": page_fps,
                "sim": statistics.median(sim_fps),
                "changed": statistics.median(changed),
                "rate_hz": statistics.median(statistics.median(w["rate_hz"][name]) for w in wins),
                "page/config": statistics.median(x / fps for x in page_fps),
                "sim/config": statistics.median(x / fps for x in sim_fps),
                "page/sim": statistics.median(p / x for p, x in zip(page_fps, sim_fps, strict=True) if x > 0),
                "raf": statistics.median(w["raf_hz"] for w in wins),
            }
        )
    lat: dict = {"url": [], "src": [], "load": [], "frame": [], "matched": 0, "unmatched": 0, "wrong_pane": 0}
    for w in wins:
        for e in w["events"]:
            t_page = (e["t_url"] if e["t_url"] is not None else e["t_src"]) / 1e3
            # The wrist repeats its path, so an image can recur: take the latest arrival before the page had it.
            arrivals = [a for a in by_crc.get((e["crc"], e["len"]), ()) if a[2] <= t_page + CLOCK_SLACK_S]
            if not arrivals:
                lat["unmatched"] += 1
                continue
            lat["matched"] += 1
            camera, _seq, t_arrival = arrivals[-1]
            lat["wrong_pane"] += CAMERAS.index(camera) != e["pane"]
            for key in ("url", "src", "load", "frame"):
                if e[f"t_{key}"] is not None:
                    lat[key].append(e[f"t_{key}"] - 1e3 * t_arrival)
    return rows, lat


def run_page(fps_list: list[float], windows: int, window_s: float, warmup_s: float) -> None:
    print("## (a) Page fps and (b) display latency: era-teleop, zero link delay, 640x480 cameras, wrist turning")
    print()
    rows, latencies, notes = [], [], []
    for fps in fps_list:
        web_port, zenoh_port = free_port(), free_port()
        endpoint = f"tcp/127.0.0.1:{zenoh_port}"
        args = ["-m", "console.launcher", "--port", str(web_port), *link_args("--listen", endpoint)]
        args += ["--camera-fps", f"{fps:g}"]
        measured, gl_px = {}, None
        with started(args, "era-teleop") as proc:
            proc.wait_line("era-teleop ready")
            recorder = FrameRecorder(endpoint)
            driver = Driver(recorder.client)
            try:
                with browser(f"http://127.0.0.1:{web_port}") as page:
                    wait_for_frames(page, 640)
                    time.sleep(warmup_s)
                    for variant in VARIANTS:
                        if variant == "3D view shrunk":
                            page.evaluate(SHRINK_3D_JS)
                            time.sleep(max(3.0, warmup_s))  # the WebGL buffer follows after a moment
                            gl_px = page.evaluate(GL_SIZE_JS)
                        measured[variant] = measure_windows(page, recorder, windows, window_s)
            finally:
                driver.close()
                recorder.close()
            frames = recorder.snapshot()
            warns = proc.warnings()
        by_crc: dict[tuple[int, int], list[tuple[str, int, float]]] = {}
        for camera, seq, t, crc, n in frames:
            by_crc.setdefault((crc, n), []).append((camera, seq, t))
        for variant, res in measured.items():
            variant_rows, lat = page_rows(fps, variant, res, by_crc)
            rows += variant_rows
            latencies.append((fps, variant, lat))
            notes.append(
                f"{fps:g} fps, {variant}: page-Python clock offset check {res['offsets_ms'][0]:+.1f} / "
                f"{res['offsets_ms'][1]:+.1f} ms (before / after, fastest of 15 evaluates, +- half round trip "
                f"{res['half_rtt_ms']:.1f} ms; not applied); {res['pending']} CRCs still pending"
            )
        notes.append(
            f"{fps:g} fps: {driver.commands} wrist commands; WebGL canvas {gl_px} px when shrunk; "
            f"{len(warns)} warnings from era-teleop" + (f", last: {warns[-1][24:110]!r}" if warns else "")
        )
    print(f"{windows} windows of {window_s:g} s per variant after {warmup_s:g} s warm-up; medians over windows")
    print()
    print(
        "| camera fps | page | camera | page fps (median, min..max) | sim delivered fps | of which changed | "
        "rate_hz | page/config | sim/config | page/sim | page rAF/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        page_fps = row["page"]
        print(
            f"| {row['fps']:g} | {row['variant']} | {row['camera']} | {statistics.median(page_fps):.2f} "
            f"({min(page_fps):.2f}..{max(page_fps):.2f}) | {row['sim']:.2f} | {row['changed']:.2f} | "
            f"{row['rate_hz']:.2f} | {row['page/config']:.3f} | {row['sim/config']:.3f} | {row['page/sim']:.3f} | "
            f"{row['raf']:.1f} |"
        )
    print()
    print("Display latency: page time - arrival at a separate TeleopClient (ms), both cameras, all windows")
    print("(url: blob made from the update; src: <img> src set; load: <img> load event; frame: next rAF after load)")
    print()
    print(
        "| camera fps | page | frames matched | url median / p95 | src median / p95 | load median / p95 "
        "| frame median / p95 |"
    )
    print("|---|---|---|---|---|---|---|")
    for fps, variant, lat in latencies:
        cells = [
            f"{statistics.median(lat[k]):.0f} / {percentile(lat[k], 95):.0f}" if lat[k] else "-"
            for k in ("url", "src", "load", "frame")
        ]
        print(
            f"| {fps:g} | {variant} | {lat['matched']} (+{lat['unmatched']} unmatched, "
            f"{lat['wrong_pane']} other pane) | " + " | ".join(cells) + " |"
        )
    print()
    for note in notes:
        print(note)
    print()


# -- (c): era-sim + era-console, console CPU per frame ---------------------------------------------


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


def run_cpu(fps_list: list[float], windows: int, window_s: float, warmup_s: float) -> None:
    print("## (c) Console CPU per camera frame: era-sim + era-console (two processes), browser connected")
    print()
    configs = [None, *fps_list, None]  # None: the --no-cameras baseline, first and last
    measured: dict = {None: []}
    sample_jpeg = None
    for fps in configs:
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
                    page.evaluate(SHRINK_3D_JS)
                    time.sleep(warmup_s)
                    res = measure_windows(
                        page, recorder, windows, window_s, on_window=lambda: (console.cpu_s(), sim.cpu_s())
                    )
            finally:
                driver.close()
                recorder.close()
            if recorder.sample_jpeg is not None:
                sample_jpeg = recorder.sample_jpeg
        rows = []
        for w in res["rows"]:
            dt = w["t1"] - w["t0"]
            rows.append(
                {
                    "console_cpu": (w["end"][0] - w["start"][0]) / dt,
                    "sim_cpu": (w["end"][1] - w["start"][1]) / dt,
                    "delivered": sum(n for n, _changed in w["delivered"].values()) / dt,
                    "shown": len(w["events"]) / dt,
                }
            )
        measured[fps] = measured[fps] + rows if fps is None else rows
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
        "frames shown/s (page) | extra CPU ms / delivered frame | ratio to dec+enc | per shown frame ratio | "
        "sim CPU (cores) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for fps in [None, *fps_list]:
        rows = measured[fps]
        cpu = statistics.median(r["console_cpu"] for r in rows)
        spread = f"{min(r['console_cpu'] for r in rows):.3f}..{max(r['console_cpu'] for r in rows):.3f}"
        sim_cpu = statistics.median(r["sim_cpu"] for r in rows)
        delivered = statistics.median(r["delivered"] for r in rows)
        shown = statistics.median(r["shown"] for r in rows)
        if fps is None:
            label = f"off (--no-cameras), {len(rows)} windows, before and after"
            print(f"| {label} | {cpu:.3f} ({spread}) | - | {delivered:.1f} | {shown:.1f} | - | - | - | {sim_cpu:.2f} |")
            continue
        per_delivered = statistics.median((r["console_cpu"] - base) / r["delivered"] for r in rows if r["delivered"])
        shown_rows = [(r["console_cpu"] - base) / r["shown"] for r in rows if r["shown"]]
        per_shown = f"{statistics.median(shown_rows) / ref_cpu:.2f}" if shown_rows else "-"
        print(
            f"| {fps:g} fps | {cpu:.3f} ({spread}) | {cpu - base:+.3f} | {delivered:.1f} | {shown:.1f} | "
            f"{per_delivered * 1e3:.2f} | {per_delivered / ref_cpu:.2f} | {per_shown} | {sim_cpu:.2f} |"
        )
    print()
    print(
        f"CPU time resolution: 1/{CLK_TCK} s per reading, "
        f"i.e. {2 / CLK_TCK / window_s:.4f} cores per {window_s:g} s window"
    )
    print("console CPU = utime+stime of the era-console process per wall second (1.0 = one core)")
    print()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", choices=("page", "cpu"), help="page: (a)+(b); cpu: (c) (default: all)")
    parser.add_argument("--fps", type=float, nargs="+", default=[15.0, 30.0], help="camera fps (default 15 30)")
    parser.add_argument("--windows", type=int, default=3, help="timed windows per configuration (default 3)")
    parser.add_argument("--window", type=float, default=6.0, help="seconds per window (default 6)")
    parser.add_argument("--warmup", type=float, default=3.0, help="seconds after the frames show (default 3)")
    args = parser.parse_args(argv)
    if args.windows < 1 or args.window <= 0 or args.warmup < 0:
        parser.error("--windows and --window must be positive")
    print(
        f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.2f} at start, {time.strftime('%Y-%m-%d %H:%M')}"
    )
    print()
    t0 = time.monotonic()
    if args.only in (None, "page"):
        run_page(args.fps, args.windows, args.window, args.warmup)
    if args.only in (None, "cpu"):
        run_cpu(args.fps, args.windows, args.window, args.warmup)
    print(f"total {time.monotonic() - t0:.0f} s, load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
