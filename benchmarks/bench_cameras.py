"""Camera cost to the physics (issue 11): real-time factor, delivered fps and CPU, cameras off / 2x15 / 2x30 fps.

One invocation measures every configuration side by side, on fresh processes and free loopback
ports, zero link delay: per camera configuration (``--no-cameras``, both cameras at 15 fps, both
at 30 fps; 640x480 by default) an ``era-sim`` (``python -m sim_server``), an ``era-console``
(``python -m console``) pointed at it with one headless Chromium tab open on it (``tests/browser.py``,
1500x950, waited for until it shows "Telemetry live"), and one measuring ``TeleopClient`` (a peer, in
this process: ``harness.teleop.TelemetryRecorder``). ``era-sim`` runs in a session of its own, as a service or a
container would (``harness.started(own_session=True)``: with Linux's autogroup scheduling the cores are shared between
sessions first, and the renderer's niceness acts against its own physics only). Then, for that
configuration, three windows in a row (``--window`` s each, the still one ``--still-window`` s):

* **moving, quiet**: the wrist kept moving by telecommands, a slow sine on joint 6 (``SineDriver``:
  0.3 rad amplitude, 10 s period, a target every 0.2 s), so every camera period renders;
* **moving, loaded**: the same, plus a bounded synthetic load: two busy-loop processes
  (``python -c "while True: pass"``, each in a session of its own) for the length of that window only;
* **still, quiet**: the driver stopped and the arm settled (every joint rate below 1e-6 rad/s):
  with cameras, every frame is then an unchanged frame (no render, no JPEG encoding).

Measured per window, in ``--sample-every`` intervals: the real-time factor from the telemetry span
(sim_time span / stamp span of the joint states received), camera frames per second per camera
(and how many were renders, not ``unchanged``), CPU in cores (user + system time, psutil: ``harness``) of the
sim process and every process below it (the renderer process, multiprocessing's resource
tracker), of its renderer alone, of the console, of the browser (every other process below this
one but the busy loops), of the busy loops, and of the rest of the machine (its busy time: the
other engineers' jobs). Reported: medians over the intervals, the whole-window figures, and
ratios against cameras off in the same run: RTF (target >= 0.995 quiet, and cameras cost no
more than 0.005 of it under the same load), delivered / configured fps at 2x15 (target >= 0.95),
sim CPU with cameras on and the arm still / cameras off (target <= 1.2).

Part 2, the pipe: a ``CameraRig`` in this process renders ``--pipe-frames`` moving states at the
same size; per request (both cameras), the renderer process's own render and encode time and the
rest of the round trip (pickling the request, the pipe both ways, waking up: ``ipc_time_s``).

Bounded: every process this script starts (and every process below it) is stopped by its PID at
the end, on an error, on Ctrl-C or SIGTERM, and by a watchdog after ``--timeout`` s.

Run from the repository root::

    MUJOCO_GL=egl python benchmarks/bench_cameras.py                     # about 6 minutes
    MUJOCO_GL=egl python benchmarks/bench_cameras.py --window 10 --fps 15 --no-browser
    MUJOCO_GL=egl python benchmarks/bench_cameras.py --quick          # about a minute: proves it runs
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import math
import sys
import threading
import time
from dataclasses import dataclass

import harness
import numpy as np
from harness import descendants, free_endpoint, free_port, is_renderer, med, remember, spread, started, system_busy_s
from harness.teleop import TelemetryRecorder, link_args, peer_client

from console.client import TeleopClient
from era_common.cameras import CAMERA_NAMES
from sim_server.cli import parse_size

WINDOWS = ("moving, quiet", "moving, loaded", "still, quiet")
BUSY_LOOPS = 2
SINE_AMPLITUDE_RAD = 0.3
SINE_PERIOD_S = 10.0
SINE_COMMAND_PERIOD_S = 0.2
STILL_RAD_S = 1e-6

# -- driving the arm -------------------------------------------------------------------------------


class SineDriver:
    """Keeps joint 6 on a slow sine (``SINE_AMPLITUDE_RAD``, ``SINE_PERIOD_S``) by telecommands, from a
    thread: one ``tc/joints`` target every ``SINE_COMMAND_PERIOD_S``, the other joints at 0."""

    def __init__(self, client: TeleopClient):
        self.client = client
        self.commands = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-sine", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self._stop.wait(SINE_COMMAND_PERIOD_S):
            angle = SINE_AMPLITUDE_RAD * math.sin(2 * math.pi * (time.monotonic() - t0) / SINE_PERIOD_S)
            self.client.move_joints([0.0, 0.0, 0.0, 0.0, 0.0, angle])
            self.commands += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)


def settle(client: TeleopClient, timeout_s: float = 60.0) -> float:
    """Send the arm home and wait until every joint rate is below ``STILL_RAD_S``; the seconds it took."""
    t0 = time.monotonic()
    client.move_joints([0.0] * 6)
    client.wait_for(
        lambda c: (
            np.abs(np.array(c.state()["position"])).max() < 1e-6
            and np.abs(np.array(c.state()["velocity"])).max() < STILL_RAD_S
        ),
        timeout=timeout_s,
    )
    return time.monotonic() - t0


# -- what the measuring client sees beyond harness.teleop.TelemetryRecorder ------------------------


class Unchanged:
    """Counts the camera frames received per camera that are renders (not ``unchanged``), by arrival."""

    def __init__(self, client: TeleopClient):
        self.rendered: dict[str, list[float]] = {name: [] for name in CAMERA_NAMES}
        self.all: dict[str, list[float]] = {name: [] for name in CAMERA_NAMES}
        client.add_listener(self._on)

    def _on(self, kind: str, body: dict) -> None:
        if kind.startswith("camera/") and (name := kind[len("camera/") :]) in self.all:
            now = time.time()
            self.all[name].append(now)
            if not body.get("unchanged", False):
                self.rendered[name].append(now)

    def share_rendered(self, t0: float, t1: float) -> dict[str, float]:
        out = {}
        for name in CAMERA_NAMES:
            n_all = sum(t0 <= t < t1 for t in self.all[name])
            out[name] = sum(t0 <= t < t1 for t in self.rendered[name]) / n_all if n_all else float("nan")
        return out


# -- CPU of the processes of one configuration -----------------------------------------------------


@dataclass
class CpuSample:
    t: float
    cores_s: dict[str, float]  # role -> cumulative utime + stime (s)
    busy_s: float


class CpuSampler:
    """Cumulative CPU seconds per role: ``sim`` (its process and every process below it), ``renderer``
    (the sim's spawned renderer alone), ``console``, ``busy`` (the busy loops), ``browser`` (every other
    process below this one) and ``benchmark`` (this process)."""

    ROLES = ("sim", "renderer", "console", "busy", "browser", "benchmark")

    def __init__(self, sim_pid: int, console_pid: int):
        self.sim_pid, self.console_pid = sim_pid, console_pid
        self.busy_pids: set[int] = set()
        self._ended: dict[tuple[int, float], tuple[str, float]] = {}  # (pid, start) -> (role, last cpu s)

    def _role(self, pid: int, tree: dict[int, set[int]]) -> str:
        if pid in self.busy_pids:
            return "busy"
        if pid == self.sim_pid or pid in tree["sim"]:
            return "sim"
        if pid == self.console_pid or pid in tree["console"]:
            return "console"
        return "browser"

    def sample(self) -> CpuSample:
        mine = descendants()
        tree = {"sim": set(descendants(self.sim_pid)), "console": set(descendants(self.console_pid))}
        for pid, (cpu, start) in mine.items():
            remember(pid)
            self._ended[(pid, start)] = (self._role(pid, tree), cpu)  # an ended process keeps its last reading
        cores = dict.fromkeys(self.ROLES, 0.0)
        for role, cpu in self._ended.values():
            cores[role] += cpu
        cores["renderer"] = sum(cpu for pid, (cpu, _start) in descendants(self.sim_pid).items() if is_renderer(pid))
        cores["benchmark"] = harness.cpu_s()
        return CpuSample(time.time(), cores, system_busy_s())


def cores_between(a: CpuSample, b: CpuSample) -> dict[str, float]:
    dt = b.t - a.t
    out = {role: (b.cores_s[role] - a.cores_s[role]) / dt for role in CpuSampler.ROLES}
    ours = sum(out[r] for r in CpuSampler.ROLES if r != "renderer")  # the renderer is inside "sim"
    out["rest"] = max(0.0, (b.busy_s - a.busy_s) / dt - ours)
    return out


# -- one configuration ----------------------------------------------------------------------------


def measure_window(
    recorder: TelemetryRecorder, unchanged: Unchanged, sampler: CpuSampler, args, window_s: float
) -> dict:
    samples = [sampler.sample()]
    t0 = samples[0].t
    k = 1
    while samples[-1].t < t0 + window_s - 1e-3:
        due = min(t0 + k * args.sample_every, t0 + window_s)
        time.sleep(max(0.0, due - time.time()))
        samples.append(sampler.sample())
        k += 1
    t1 = samples[-1].t
    spans = list(itertools.pairwise(samples))
    return {
        "t0": t0,
        "t1": t1,
        "window": recorder.stats(t0, t1),
        "intervals": [recorder.stats(a.t, b.t) for a, b in spans],
        "cpu": cores_between(samples[0], samples[-1]),
        "cpu_intervals": [cores_between(a, b) for a, b in spans],
        "rendered_share": unchanged.share_rendered(t0, t1),
    }


def run_config(name: str, fps: float | None, args, browser_ctx) -> dict:
    """Start sim + console + tab for one camera configuration and measure its three windows."""
    print(f"# {name}", flush=True)
    web_port, endpoint = free_port(), free_endpoint()
    size = f"{args.camera_size[0]}x{args.camera_size[1]}"
    cams = ["--no-cameras"] if fps is None else ["--camera-fps", str(fps), "--camera-size", size]
    res: dict = {"fps": fps}
    with contextlib.ExitStack() as stack:
        sim_args = ["-m", "sim_server", *link_args("--listen", endpoint), *cams]
        sim = stack.enter_context(started(sim_args, "era-sim", own_session=True))
        sim.wait_line("sim server up")
        console_args = ["-m", "console", "--port", str(web_port), "--connect", endpoint, "--log-level", "INFO"]
        console = stack.enter_context(started(console_args, "era-console"))
        console.wait_line("era-console ready")
        client = peer_client(endpoint)
        stack.callback(client.close)
        recorder, unchanged = TelemetryRecorder(client), Unchanged(client)
        client.wait_for(lambda c: c.state() is not None, timeout=60)
        sampler = CpuSampler(sim.pid, console.pid)
        if browser_ctx is not None:
            page = browser_ctx.new_page()
            stack.callback(page.close)
            t_page = time.monotonic()
            page.goto(f"http://127.0.0.1:{web_port}", wait_until="domcontentloaded", timeout=180_000)
            page.wait_for_selector("text=Telemetry live", timeout=180_000)
            res["page_up_s"] = time.monotonic() - t_page
        driver = SineDriver(client)
        stack.callback(driver.close)
        print(f"  up; warm-up {args.warmup:g} s", flush=True)
        time.sleep(args.warmup)  # a fixed warm-up is the point here, not a wait for a condition
        res["moving, quiet"] = measure_window(recorder, unchanged, sampler, args, args.window)
        with harness.busy_loops(BUSY_LOOPS) as busy:
            sampler.busy_pids.update(busy)
            time.sleep(2.0)  # let the scheduler share the cores out before measuring
            res["moving, loaded"] = measure_window(recorder, unchanged, sampler, args, args.window)
        driver.close()
        res["settle_s"] = settle(client)
        time.sleep(1.0)
        res["still, quiet"] = measure_window(recorder, unchanged, sampler, args, args.still_window)
        res["driver_commands"] = driver.commands
    res["warnings"] = sim.warnings() + console.warnings()
    print(f"  done ({len(res['warnings'])} warning lines)", flush=True)
    return res


# -- part 2: the pipe ------------------------------------------------------------------------------


def measure_pipe(size: tuple[int, int], requests: int) -> dict:
    """A ``CameraRig`` in this process, fed ``requests`` moving states: its own per-request figures."""
    from era_common.model import SceneModel
    from sim_server.cameras import CameraRig

    scene = SceneModel()
    got = threading.Semaphore(0)
    jpeg_bytes = []

    def on_frame(frame) -> None:
        if not frame.unchanged:  # between requests the rig hands the last frames on again: not counted
            jpeg_bytes.append(len(frame.jpeg))
            got.release()

    rendered = scene.mounted_cameras(None)  # no tool in hand here: the fixed cameras only
    rig = CameraRig(scene, on_frame, fps=60.0, width=size[0], height=size[1])
    t0 = time.monotonic()
    if not rig.start():
        return {"error": rig.error}
    started_s = time.monotonic() - t0
    try:
        q = scene.model.qpos0.copy()
        for i in range(requests):
            q[scene.qpos_adr[5]] = 0.3 * math.sin(i / 10)
            rig.submit_state(q, time.time(), 0.0)
            for _ in rendered:
                got.acquire(timeout=30)
    finally:
        rig.stop()
    n_req = rig.frames_rendered / len(rendered)
    return {
        "start_s": started_s,
        "requests": n_req,
        "render_ms_per_frame": rig.render_time_s / rig.frames_rendered * 1e3,
        "encode_ms_per_frame": rig.encode_time_s / rig.frames_rendered * 1e3,
        "ipc_ms_per_request": rig.ipc_time_s / n_req * 1e3,
        "jpeg_kb_median": float(np.median(jpeg_bytes)) / 1e3,
    }


# -- report ----------------------------------------------------------------------------------------


def report(runs: dict[str, dict], pipe: dict | None, args) -> None:
    names = list(runs)
    base = runs.get("cameras off")
    print()
    print(
        f"## Cameras: windows of {args.window:g} s, still {args.still_window:g} s "
        f"(intervals of {args.sample_every:g} s: median (min..max)), "
        f"cameras {args.camera_size[0]}x{args.camera_size[1]}, joint states 50 Hz, zero link delay, "
        f"{'one Chromium tab per configuration' if not args.no_browser else 'no browser'}; "
        f"loaded = + {BUSY_LOOPS} busy-loop processes"
    )
    print()
    print("| configuration | window | RTF telemetry, window | RTF per interval | RTF − cameras off | "
          "tool / base fps | delivered / configured | renders / frames | sim CPU (cores) | of it renderer | "
          "sim process alone | sim CPU / cameras off | console | browser | busy loops | rest |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        r = runs[name]
        for win in WINDOWS:
            w = r[win]
            rtf = w["window"]["rtf"]
            d_rtf = f"{rtf - base[win]['window']['rtf']:+.4f}" if base is not None and name != "cameras off" else "–"
            fps = w["window"]["fps"]
            fps_txt = " / ".join(f"{fps.get(c, 0.0):.2f}" for c in CAMERA_NAMES) if r["fps"] else "–"
            delivered = f"{med(fps.values()) / r['fps']:.3f}" if r["fps"] else "–"
            share = " / ".join(f"{w['rendered_share'][c]:.2f}" for c in CAMERA_NAMES) if r["fps"] else "–"
            cpu = w["cpu"]
            ratio = f"{cpu['sim'] / base[win]['cpu']['sim']:.2f}" if base is not None else "–"
            rtfs = [i["rtf"] for i in w["intervals"]]
            print(
                f"| {name} | {win} | {rtf:.4f} | {spread(rtfs, '.4f')} | {d_rtf} | {fps_txt} | {delivered} | "
                f"{share} | {cpu['sim']:.3f} | {cpu['renderer']:.3f} | {cpu['sim'] - cpu['renderer']:.3f} | "
                f"{ratio} | {cpu['console']:.3f} | "
                f"{cpu['browser']:.3f} | {cpu['busy']:.2f} | {cpu['rest']:.2f} |"
            )
    print()
    for name in names:
        r = runs[name]
        extra = f", page up in {r['page_up_s']:.1f} s" if "page_up_s" in r else ""
        print(f"{name}: arm settled in {r['settle_s']:.1f} s, {r['driver_commands']} sine targets sent{extra}")
        for line in sorted(set(r["warnings"]))[:6]:
            print(f"  warning: {line}")
    if base is not None:
        print()
        for name in names[1:]:
            r = runs[name]
            still = r["still, quiet"]["cpu"]["sim"] / base["still, quiet"]["cpu"]["sim"]
            loss = r["moving, loaded"]["window"]["rtf"] - base["moving, loaded"]["window"]["rtf"]
            quiet = r["moving, quiet"]["window"]["rtf"]
            fps = med(r["moving, quiet"]["window"]["fps"].values()) / r["fps"]
            moving = r["moving, quiet"]
            renders_hz = sum(moving["window"]["fps"].values()) * med(moving["rendered_share"].values())
            per_frame_ms = moving["cpu"]["renderer"] / renders_hz * 1e3 if renders_hz else float("nan")
            print(
                f"{name}: renderer {moving['cpu']['renderer']:.2f} cores for {renders_hz:.1f} renders/s, "
                f"{per_frame_ms:.0f} ms of CPU per rendered frame (moving, quiet)"
            )
            print(
                f"{name}: RTF quiet {quiet:.4f} (target >= 0.995), loaded minus cameras off {loss:+.4f} "
                f"(target >= -0.005), delivered/configured {fps:.3f} (target >= 0.95 at 15 fps), "
                f"still-arm sim CPU / cameras off {still:.2f} (target <= 1.2)"
            )
    if pipe is not None:
        print()
        if "error" in pipe:
            print(f"pipe: no renderer ({pipe['error']})")
        else:
            print(
                f"pipe ({pipe['requests']:.0f} requests of both cameras, renderer started in {pipe['start_s']:.1f} s): "
                f"render {pipe['render_ms_per_frame']:.1f} ms + encode {pipe['encode_ms_per_frame']:.2f} ms per frame "
                f"in the renderer; the rest of the round trip (request pickling, pipe both ways, wake-ups) "
                f"{pipe['ipc_ms_per_request']:.2f} ms per request; JPEG median {pipe['jpeg_kb_median']:.1f} kB"
            )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fps", type=float, nargs="+", default=[15.0, 30.0], help="camera rates (default 15 30)")
    parser.add_argument("--camera-size", type=parse_size, default=(640, 480), help="WIDTHxHEIGHT (default 640x480)")
    parser.add_argument("--window", type=float, default=20.0, help="measured seconds per window (default 20)")
    parser.add_argument("--still-window", type=float, default=30.0, help="seconds of the still window (default 30)")
    parser.add_argument("--warmup", type=float, default=5.0, help="seconds after everything is up (default 5)")
    parser.add_argument("--sample-every", type=float, default=5.0, help="interval of the per-interval figures, s")
    parser.add_argument("--no-browser", action="store_true", help="no Chromium tab on the console")
    parser.add_argument("--pipe-frames", type=int, default=60, help="requests of part 2 (default 60; 0: skip)")
    parser.add_argument("--timeout", type=float, help="watchdog, s (default: 900 + 150 per configuration)")
    quick = {"window": 2.0, "still_window": 2.0, "warmup": 0.0, "sample_every": 1.0, "fps": [15.0]}
    args = harness.parse_args(parser, argv, quick=quick | {"no_browser": True, "pipe_frames": 3})
    if args.window <= 0 or args.still_window <= 0 or args.warmup < 0 or args.sample_every <= 0 or args.pipe_frames < 0:
        parser.error("--window and --sample-every must be positive; --warmup and --pipe-frames >= 0")
    if any(not 0 < f <= 60 for f in args.fps):
        parser.error("--fps: every rate must be within (0, 60]")
    harness.ensure_mujoco_gl()  # part 2 renders in this process's renderer child
    configs = {"cameras off": None, **{f"2x{f:g} fps": f for f in args.fps}}
    out = harness.Report("bench_cameras", args.json)
    runs = out.data.setdefault("runs", {})
    with harness.bounded(args.timeout or 900 + 150 * len(configs)), contextlib.ExitStack() as stack:
        browser_ctx = None
        if not args.no_browser:
            from tests.browser import chromium_page  # the flags this repository's tests use

            first = stack.enter_context(chromium_page("about:blank"))
            browser_ctx = first.context
        for name, fps in configs.items():
            runs[name] = run_config(name, fps, args, browser_ctx)
        stack.close()  # the browser first
        out.data["pipe"] = pipe = measure_pipe(args.camera_size, args.pipe_frames) if args.pipe_frames else None
    report(runs, pipe, args)
    out.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
