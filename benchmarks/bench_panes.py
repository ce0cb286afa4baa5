"""Camera panes on the page (issue 11): frames shown / delivered, and arrival → shown latency.

``era-teleop`` (zero link delay, cameras 640x480 at 15 and then 30 fps) with the full page open in
headless Debian Chromium (SwiftShader WebGL, ``tests/browser.py``'s flags) at 1500x950 and at
1366x768. The wrist keeps turning (``harness.teleop.Driver``), so every frame differs and the 3D view
keeps drawing (a pose update per refresh).

Delivered: the frames a separate ``TeleopClient`` in this process receives over Zenoh (arrival wall
time per camera and seq: ``harness.teleop.FrameRecorder``). Shown: read from what each pane
displays. A sampler beside the panes (every 4 ms, in the Worker that draws them:
``console/static/frames_worker.js``, ``sample``/``take``) draws each pane's canvas into a 16x12
canvas and hashes the pixels; a change of pixels is a frame shown, at that page time, and the
seq the worker last drew there says which frame it is. Beside it, the Worker's own count of the
frames it drew (``drawn`` in its figures, posted every 250 ms to ``window.eraConsole.stats``): a
frame drawn whose pixels hash the same as the one before at 16x12 is drawn but not seen by the
sampler, so drawn / delivered bounds what the sampler can miss. Reported per camera: shown /
delivered and drawn / delivered over timed windows, and the median and p95 of page time − arrival
time of each shown frame (page and Python read the same system clock). The page's animation-frame
rate (the 3D view's frame rate) is printed beside them: the panes no longer wait for it.

Run from the repository root::

    python benchmarks/bench_panes.py                 # 15 and 30 fps, both viewports, about 4 minutes
    python benchmarks/bench_panes.py --fps 15 --windows 3 --window-s 10
    python benchmarks/bench_panes.py --quick         # one short window at 15 fps, 1500x950: proves it runs
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import harness
from harness.page import RAF_JS, raf_count, start_sampler, take_samples
from harness.teleop import CAMERAS, Driver, FrameRecorder

#: Per camera, the frames the pane Worker has drawn (its own counter, as it last posted it).
DRAWN_JS = "() => Object.fromEntries(Object.entries(window.eraConsole.stats).map(([n, s]) => [n, s.drawn]))"


def worker_drawn(page) -> dict[str, int]:
    """Per camera, how many frames the pane Worker has drawn so far (``frames_worker.js`` ``drawn``)."""
    return page.evaluate(DRAWN_JS)


def measure(page, recorder: FrameRecorder, windows: int, window_s: float) -> list[dict]:
    page.evaluate(RAF_JS)
    start_sampler(page)
    take_samples(page)
    rows = []
    for _ in range(windows):
        t0 = time.time()
        raf0 = raf_count(page)
        drawn0 = worker_drawn(page)
        time.sleep(window_s)
        shown = take_samples(page)
        raf1 = raf_count(page)
        drawn1 = worker_drawn(page)
        t1 = time.time()
        arrivals = {(c, seq): t for c, seq, t, _crc, _n in recorder.snapshot()}
        row = {"raf_hz": (raf1 - raf0) / (t1 - t0)}
        for camera in CAMERAS:
            delivered = [seq for (c, seq), t in arrivals.items() if c == camera and t0 <= t < t1]
            first_shown: dict[int, float] = {}
            for c, seq, t_ms in shown:
                if c == camera and seq not in first_shown:
                    first_shown[seq] = t_ms / 1e3
            shown_here = [seq for seq in delivered if seq in first_shown]
            latency = [first_shown[seq] - arrivals[(camera, seq)] for seq in shown_here]
            row[camera] = {
                "delivered": len(delivered),
                "shown": len(shown_here),
                "drawn": drawn1[camera] - drawn0[camera],  # its figures are up to 250 ms old at each end
                "latency_s": latency,
            }
        rows.append(row)
    return rows


HIDE_3D_JS = (
    "() => { for (const c of document.querySelectorAll('canvas:not([id^=era-cam])')) c.style.display = 'none'; }"
)


def run(
    fps: float,
    viewport: tuple[int, int],
    windows: int,
    window_s: float,
    warmup_s: float,
    hide_3d: bool = False,
    query: str = "",
) -> dict:
    from tests.browser import PANES_DRAWN, chromium_page

    web_port, endpoint = harness.free_port(), harness.free_endpoint()
    args = ["-m", "era_teleop", "--port", str(web_port), "--listen", endpoint]
    args += ["--up-delay", "0", "--down-delay", "0", "--camera-fps", str(fps)]
    with harness.started(args, "era-teleop") as teleop:
        teleop.wait_line("era-teleop ready")
        recorder = FrameRecorder(endpoint)
        driver = Driver(recorder.client)
        try:
            with chromium_page(f"http://127.0.0.1:{web_port}/{query}", *viewport) as page:
                page.wait_for_selector("text=Telemetry live", timeout=120_000)
                page.wait_for_function(PANES_DRAWN, arg=[list(CAMERAS), 640, 480], timeout=120_000)
                if hide_3d:
                    page.evaluate(HIDE_3D_JS)
                time.sleep(warmup_s)
                rows = measure(page, recorder, windows, window_s)
        finally:
            driver.close()
            recorder.close()
    return {"fps": fps, "viewport": viewport, "query": query, "rows": rows, "warnings": teleop.warnings()}


def report(out: harness.Report, result: dict) -> None:
    w, h = result["viewport"]
    label = f"cameras 2 x {result['fps']:g} fps, full page {w}x{h} {result['query']}"
    out.data.setdefault("runs", []).append(result)
    out.note(f"\n== {label} ==")
    raf = statistics.median(r["raf_hz"] for r in result["rows"])
    out.note(f"page animation frames (3D view): median {raf:.1f} /s")
    for camera in CAMERAS:
        ratios = [r[camera]["shown"] / max(r[camera]["delivered"], 1) for r in result["rows"]]
        drawn = [r[camera]["drawn"] / max(r[camera]["delivered"], 1) for r in result["rows"]]
        delivered = [r[camera]["delivered"] for r in result["rows"]]
        latency = [x for r in result["rows"] for x in r[camera]["latency_s"]]
        out.note(
            f"{camera:>5}: shown/delivered median {statistics.median(ratios):.3f} "
            f"(windows {', '.join(f'{x:.2f}' for x in ratios)}; delivered {statistics.median(delivered)} per window) "
            f"· drawn by the Worker/delivered median {statistics.median(drawn):.3f} "
            f"(windows {', '.join(f'{x:.2f}' for x in drawn)}) "
            f"· arrival->shown median {1e3 * harness.percentile(latency, 50):.0f} ms, "
            f"p95 {1e3 * harness.percentile(latency, 95):.0f} ms"
        )
    for line in result["warnings"][:5]:
        out.note(f"  sim/console: {line}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fps", type=float, nargs="+", default=[15.0, 30.0])
    parser.add_argument("--viewport", nargs="+", default=["1500x950", "1366x768"])
    parser.add_argument("--windows", type=int, default=3)
    parser.add_argument("--window-s", type=float, default=10.0)
    parser.add_argument("--warmup-s", type=float, default=5.0)
    parser.add_argument("--hide-3d", action="store_true", help="also a run with the 3D view hidden (a bound)")
    parser.add_argument("--query", default="", help="URL query for the page, e.g. '?fixedDpr=0.5' (viser's)")
    args = harness.parse_args(
        parser,
        argv,
        quick={"fps": [15.0], "viewport": ["1500x950"], "windows": 1, "window_s": 2.0, "warmup_s": 0.0},
        timeout_s=1800.0,
    )
    out = harness.Report("bench_panes", args.json)
    with harness.bounded(args.timeout):
        for fps in args.fps:
            for viewport in args.viewport:
                size = tuple(int(x) for x in viewport.split("x"))
                with contextlib.suppress(KeyboardInterrupt):
                    report(out, run(fps, size, args.windows, args.window_s, args.warmup_s, query=args.query))
                    if args.hide_3d:
                        out.note("(3D view hidden)")
                        report(out, run(fps, size, args.windows, args.window_s, args.warmup_s, hide_3d=True))
    out.finish()


if __name__ == "__main__":
    main()
