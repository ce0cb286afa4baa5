"""Sim server benchmarks: real-time factor and CPU with cameras, delivered delay, camera cost.

Every server here is an in-process ``SimServer`` on a free loopback port with a ``TeleopClient``
in the same process (so "process CPU" is server + client + Zenoh on both sides).

(1) Real time and CPU: cameras off (baseline), both cameras at 15 fps and at 30 fps (default
    640x480), joint states at the default 50 Hz, zero link delay, the arm holding home. Over a
    window after a warm-up: real-time factor from the joint-state telemetry the client receives
    (sim_time span / stamp span) and ``server.real_time_factor``; process CPU share
    (``time.process_time`` / wall) and its split per thread (``harness.threads_cpu_s``); achieved fps
    per camera at the client; ratios to the cameras-off run of the same repeat.

(2) Delivered delay: down delay 0.5 s, joint states at 500 Hz, with and without both cameras at
    30 fps, with Zenoh's shared memory at its default and off on both sides
    (``ZenohOptions(shared_memory=False)``). Reported: p50/p99/max of
    ``arrival - stamp - down delay`` at the client; for camera frames it is split into the onboard
    part (stamp -> hand-over to the link: snapshot age + render + encode, measured by wrapping the
    server's frame callback) and the link part (hand-over + delay -> arrival).

(3) Camera cost per frame: bare ``Renderer.update_scene`` + ``render`` + ``cv2.imencode`` (quality
    80) of both cameras, in this process, same model and size, measured in each repeat; against the
    rig's own render/encode counters while the server runs, and the extra process CPU per frame of
    the server with cameras on versus off.

Run from the repository root::

    python benchmarks/bench_server.py                         # everything, about 3 minutes
    python benchmarks/bench_server.py --only rtf --repeats 3 --window 10
    python benchmarks/bench_server.py --only delay --down-delay 1.0
    python benchmarks/bench_server.py --quick                 # one short repeat: proves it runs
"""

from __future__ import annotations

import argparse
import logging
import re
import statistics
import threading
import time
from collections import defaultdict
from collections.abc import Callable

import harness
import numpy as np
from harness import free_endpoint, med, rotations, seq_gaps, system_busy_s
from harness import percentile as pct
from harness.procs import thread_comm, threads_cpu_s

from console.client import TeleopClient
from era_common.cameras import CAMERA_NAMES
from era_common.link_settings import LinkSettings
from era_common.model import SceneModel
from era_common.zenoh_session import ZenohOptions
from sim_server.cli import parse_size
from sim_server.server import ServerConfig, SimServer

# -- measurement helpers ----------------------------------------------------------------------------

THREAD_GROUPS = ("physics", "camera-rig", "llvmpipe", "publishers", "zenoh+other")


def thread_cpu_s() -> dict[int, tuple[str, float]]:
    """CPU seconds (user + system) per OS thread of this process: ``{tid: (group, seconds)}``.

    Python threads are named by their ``threading`` name; native threads by their ``comm``.
    """
    py_names = {t.native_id: t.name for t in threading.enumerate()}
    out = {}
    for tid, seconds in threads_cpu_s().items():
        comm = thread_comm(tid)
        name = py_names.get(tid, comm)
        if name in ("physics", "camera-rig"):
            group = name
        elif name in ("downlink", "camera-downlink"):
            group = "publishers"
        elif re.match(r"llvmpipe", comm):
            group = "llvmpipe"
        else:
            group = "zenoh+other"
        out[tid] = (group, seconds)
    return out


def thread_cpu_delta(before: dict, after: dict) -> dict[str, float]:
    """CPU seconds per thread group between two ``thread_cpu_s`` snapshots."""
    groups = dict.fromkeys(THREAD_GROUPS, 0.0)
    for tid, (group, seconds) in after.items():
        groups[group] += seconds - before.get(tid, (group, 0.0))[1]
    return groups


class _CountWarnings(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


# -- one server run -------------------------------------------------------------------------------


def measure_server(
    *,
    cameras: bool,
    fps: float = 15.0,
    size: tuple[int, int] = (640, 480),
    state_rate_hz: float = 50.0,
    down_delay_s: float = 0.0,
    shared_memory: bool | None = None,
    warmup_s: float = 2.0,
    window_s: float = 8.0,
    scene: SceneModel | None = None,
) -> dict:
    """Start a server (on ``scene``, default the packaged one) and a client, let it run ``warmup_s``, measure over
    ``window_s``; return numbers."""
    endpoint = free_endpoint()
    config = ServerConfig(
        link=LinkSettings(0.0, down_delay_s),
        state_rate_hz=state_rate_hz,
        camera_fps=fps,
        camera_width=size[0],
        camera_height=size[1],
        cameras=cameras,
        zenoh=ZenohOptions(mode="peer", listen=[endpoint], shared_memory=shared_memory),
    )
    warnings = _CountWarnings()
    sim_log = logging.getLogger("era.sim")
    sim_log.addHandler(warnings)
    server = SimServer(config, scene=scene)

    # Hand-over time of each camera frame to the link (wraps the bound callback the rig is given).
    handover: dict[tuple[str, int], float] = {}
    jpeg_bytes: list[int] = []
    on_frame = server._on_camera_frame

    def timed_on_frame(frame) -> None:
        handover[(frame.camera, frame.seq)] = time.time()
        jpeg_bytes.append(len(frame.jpeg))
        on_frame(frame)

    server._on_camera_frame = timed_on_frame

    states: list[tuple[float, float, float, int]] = []  # arrival, stamp, sim_time, seq
    frames: dict[str, list[tuple[float, float, int]]] = defaultdict(list)  # camera -> arrival, stamp, seq

    def listener(kind: str, body: dict) -> None:
        now = time.time()
        if kind == "joint_states":
            states.append((now, float(body["stamp"]), float(body["sim_time"]), int(body["seq"])))
        elif kind.startswith("camera/"):
            frames[kind[len("camera/") :]].append((now, float(body["stamp"]), int(body["seq"])))

    started_s = time.time()
    server.start()
    try:
        server.serve_in_thread()
        client = TeleopClient(ZenohOptions(mode="peer", connect=[endpoint], shared_memory=shared_memory))
        with client:
            client.add_listener(listener)
            client.wait_for(lambda c: c.state() is not None, timeout=20.0 + down_delay_s)
            time.sleep(warmup_s)  # a fixed warm-up is the point here, not a wait for a condition
            # The public accessor where the server has one (issue 20 adds it), else the attribute it reads.
            rig = server.camera_rig
            rig0 = (rig.frames_rendered, rig.render_time_s, rig.encode_time_s) if rig else (0, 0.0, 0.0)
            link0 = server.link.stats()
            thr0, sys0, cpu0, t0 = thread_cpu_s(), system_busy_s(), time.process_time(), time.time()
            time.sleep(window_s)
            t1, cpu1, sys1, thr1 = time.time(), time.process_time(), system_busy_s(), thread_cpu_s()
            rig1 = (rig.frames_rendered, rig.render_time_s, rig.encode_time_s) if rig else (0, 0.0, 0.0)
            link1 = server.link.stats()
            rtf_server = server.real_time_factor
            client.remove_listener(listener)
    finally:
        server.stop()
        sim_log.removeHandler(warnings)

    wall = t1 - t0
    win_states = [s for s in states if t0 <= s[0] < t1]
    res: dict = {"wall_s": wall, "cpu_s": cpu1 - cpu0, "cpu_share": (cpu1 - cpu0) / wall}
    res["others_cores"] = max(0.0, (sys1 - sys0) - (cpu1 - cpu0)) / wall  # other processes' load
    res["threads"] = {g: v / wall for g, v in thread_cpu_delta(thr0, thr1).items()}
    res["rtf_server"] = rtf_server
    res["warnings"] = list(warnings.messages)
    if len(win_states) >= 2:
        arr, stamp, sim_t, seqs = (np.array(c) for c in zip(*win_states, strict=True))
        res["rtf_tm"] = (sim_t[-1] - sim_t[0]) / (stamp[-1] - stamp[0])
        lag = (stamp - stamp[0]) - (sim_t - sim_t[0])  # wall ahead of sim (s), speed 1
        res["lag_jitter_p99_ms"] = pct(np.abs(lag - np.median(lag)), 99) * 1e3
        res["state_gap_max_ms"] = float(np.max(np.diff(stamp))) * 1e3
        res["state_hz"] = (len(win_states) - 1) / (arr[-1] - arr[0])
        res["state_seq_gaps"] = seq_gaps(seqs.astype(int).tolist())
        err = arr - stamp - down_delay_s
        res["state_delay_err_s"] = err.tolist()
        worst = int(np.argmax(err))
        res["worst_state"] = (float(err[worst]), float(arr[worst] - started_s))  # (s late, s after start)
    else:
        res.update(rtf_tm=float("nan"), lag_jitter_p99_ms=float("nan"), state_gap_max_ms=float("nan"))
        res.update(state_hz=0.0, state_seq_gaps=0, state_delay_err_s=[], worst_state=(float("nan"), 0.0))
    res["fps"], res["frame_seq_gaps"], res["frame_total_s"] = {}, {}, {}
    res["frame_onboard_s"], res["frame_link_s"] = {}, {}
    for cam, items in sorted(frames.items()):
        win = [f for f in items if t0 <= f[0] < t1]
        res["fps"][cam] = len(win) / wall
        res["frame_seq_gaps"][cam] = seq_gaps([f[2] for f in win])
        res["frame_total_s"][cam] = [a - st - down_delay_s for a, st, _ in win]
        with_handover = [(a, st, handover[(cam, sq)]) for a, st, sq in win if (cam, sq) in handover]
        res["frame_onboard_s"][cam] = [h - st for _, st, h in with_handover]
        res["frame_link_s"][cam] = [a - h - down_delay_s for a, _, h in with_handover]
    res["jpeg_bytes"] = jpeg_bytes
    n_rendered = rig1[0] - rig0[0]
    res["frames_rendered"] = n_rendered
    res["rig_render_ms"] = (rig1[1] - rig0[1]) / n_rendered * 1e3 if n_rendered else float("nan")
    res["rig_encode_ms"] = (rig1[2] - rig0[2]) / n_rendered * 1e3 if n_rendered else float("nan")
    res["dropped"] = {
        q: sum(link1[q][k] - link0[q][k] for k in ("dropped_overflow", "dropped_loss"))
        for q in ("downlink", "camera_downlink")
    }
    return res


# -- bare render + encode -------------------------------------------------------------------------


def bare_render(size: tuple[int, int], frames_per_camera: int, quality: int = 80) -> dict:
    """Render + encode both cameras at home, in this thread, like the rig; per-frame wall and CPU."""
    import cv2
    import mujoco  # main has chosen MUJOCO_GL (harness.ensure_mujoco_gl)

    scene = SceneModel()
    model = scene.model
    data = mujoco.MjData(model)
    data.qpos[scene.qpos_adr] = scene.home_qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    renderer = mujoco.Renderer(model, height=size[1], width=size[0])
    render_s, encode_s = [], []
    try:
        for i in range(5 + frames_per_camera):
            for cam_id in scene.camera_ids.values():
                if i == 5 and cam_id == scene.camera_ids["tool"]:
                    sys0, cpu0, t0 = system_busy_s(), time.process_time(), time.perf_counter()
                ta = time.perf_counter()
                renderer.update_scene(data, camera=cam_id)
                rgb = renderer.render()
                tb = time.perf_counter()
                ok, _jpeg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
                tc = time.perf_counter()
                if not ok:
                    raise RuntimeError("cv2.imencode failed")
                if i >= 5:
                    render_s.append(tb - ta)
                    encode_s.append(tc - tb)
        cpu1, t1, sys1 = time.process_time(), time.perf_counter(), system_busy_s()
    finally:
        renderer.close()
    n = len(render_s)
    total = np.add(render_s, encode_s)
    return {
        "frames": n,
        "render_ms_med": statistics.median(render_s) * 1e3,
        "encode_ms_med": statistics.median(encode_s) * 1e3,
        "total_ms_med": float(np.median(total)) * 1e3,
        "total_ms_p99": pct(total, 99) * 1e3,
        "total_ms_mean": float(np.mean(total)) * 1e3,
        "cpu_ms_per_frame": (cpu1 - cpu0) / n * 1e3,
        "wall_ms_per_frame": (t1 - t0) / n * 1e3,
        "others_cores": max(0.0, (sys1 - sys0) - (cpu1 - cpu0)) / (t1 - t0),
    }


# -- parts ------------------------------------------------------------------------------------------


def ms(values, q: float) -> str:
    return f"{pct(values, q) * 1e3:7.2f}"


def run_rtf_and_cost(args) -> dict:
    size = args.size
    variants: dict[str, Callable[[], dict]] = {
        "cameras off": lambda: measure_server(cameras=False, warmup_s=args.warmup, window_s=args.window),
        **{
            f"cameras {fps:g} fps": (
                lambda fps=fps: measure_server(
                    cameras=True, fps=fps, size=size, warmup_s=args.warmup, window_s=args.window
                )
            )
            for fps in args.fps
        },
    }
    names = list(variants)
    runs: dict[str, list[dict]] = {n: [] for n in names}
    bares: dict[str, list[dict]] = {n: [] for n in names[1:]}  # the bare loop run just before each
    for r, name in rotations(names, args.repeats):
        if name in bares:
            bares[name].append(bare_render(size, args.bare_frames))
        runs[name].append(variants[name]())
        print(f"  repeat {r + 1}/{args.repeats}: {name} done", flush=True)
    print()

    base = runs["cameras off"]
    print(
        f"## (1) Real-time factor and CPU share: {args.repeats} repeats, window {args.window:g} s after "
        f"{args.warmup:g} s warm-up, medians; cameras {size[0]}x{size[1]}, joint states 50 Hz, zero delay"
    )
    print()
    print(
        "| variant | RTF (telemetry) | RTF (server) | pacing jitter p99 (ms) | max state gap (ms) "
        "| process CPU (cores) | CPU / cameras-off | tool fps | base fps | seq gaps | link drops "
        "| other processes (cores) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        rs = runs[name]
        ratio = med(r["cpu_share"] / b["cpu_share"] for r, b in zip(rs, base, strict=True))
        fps = {cam: med(r["fps"].get(cam, 0.0) for r in rs) for cam in CAMERA_NAMES}
        gaps = sum(r["state_seq_gaps"] + sum(r["frame_seq_gaps"].values()) for r in rs)
        drops = sum(sum(r["dropped"].values()) for r in rs)
        print(
            f"| {name} | {med(r['rtf_tm'] for r in rs):.4f} | {med(r['rtf_server'] for r in rs):.4f} "
            f"| {med(r['lag_jitter_p99_ms'] for r in rs):.2f} | {med(r['state_gap_max_ms'] for r in rs):.1f} "
            f"| {med(r['cpu_share'] for r in rs):.3f} | {ratio:.2f} | {fps['tool']:.2f} | {fps['base']:.2f} "
            f"| {gaps} | {drops} | {med(r['others_cores'] for r in rs):.2f} |"
        )
    print()
    print("RTF (telemetry) = sim_time span / stamp span of the joint states received in the window;")
    print("pacing jitter = p99 of |(stamp - sim_time) - its median|; process CPU = process_time / wall;")
    print("other processes = machine-wide busy CPU (/proc/stat) minus this process's, over the window.")
    print()
    print("CPU share per thread group (cores, medians):")
    print()
    print("| variant | " + " | ".join(THREAD_GROUPS) + " |")
    print("|---|" + "---|" * len(THREAD_GROUPS))
    for name in names:
        cells = " | ".join(f"{med(r['threads'][g] for r in runs[name]):.3f}" for g in THREAD_GROUPS)
        print(f"| {name} | {cells} |")
    print()
    all_warnings = [(name, w) for name in names for r in runs[name] for w in r["warnings"]]
    if all_warnings:
        print(f"server warnings during the runs ({len(all_warnings)}):")
        for name, w in all_warnings[:10]:
            print(f"  [{name}] {w}")
        print()

    print(f"## (3) Camera cost per frame ({size[0]}x{size[1]}, JPEG quality 80), medians over repeats")
    print()
    all_bares = [b for bs in bares.values() for b in bs]
    bare = {k: med(b[k] for b in all_bares) for k in all_bares[0]}
    print(
        f"bare loop ({bare['frames']:.0f} frames, both cameras, this thread, no server running; "
        f"{len(all_bares)} runs, medians): render {bare['render_ms_med']:.2f} ms, encode {bare['encode_ms_med']:.2f} "
        f"ms, render+encode median {bare['total_ms_med']:.2f} / mean {bare['total_ms_mean']:.2f} / "
        f"p99 {bare['total_ms_p99']:.2f} ms; process CPU {bare['cpu_ms_per_frame']:.2f} ms/frame; "
        f"other processes {bare['others_cores']:.2f} cores"
    )
    print()
    print(
        "| variant | frames/s rendered | rig render (ms) | rig encode (ms) | rig render+encode / bare "
        "| extra server CPU per frame (ms) | extra CPU / bare CPU |"
    )
    print("|---|---|---|---|---|---|---|")
    for name in names[1:]:
        rs = runs[name]
        per_frame = [r["rig_render_ms"] + r["rig_encode_ms"] for r in rs]
        ratio = med(p / b["total_ms_mean"] for p, b in zip(per_frame, bares[name], strict=True))
        extra = [
            (r["cpu_s"] / r["wall_s"] - o["cpu_s"] / o["wall_s"]) * r["wall_s"] / r["frames_rendered"] * 1e3
            if r["frames_rendered"]
            else float("nan")  # no frame rendered in the window (a renderer that started late)
            for r, o in zip(rs, base, strict=True)
        ]
        extra_ratio = med(e / b["cpu_ms_per_frame"] for e, b in zip(extra, bares[name], strict=True))
        print(
            f"| {name} | {med(r['frames_rendered'] / r['wall_s'] for r in rs):.1f} "
            f"| {med(r['rig_render_ms'] for r in rs):.2f} | {med(r['rig_encode_ms'] for r in rs):.2f} "
            f"| {ratio:.2f} | {med(extra):.2f} | {extra_ratio:.2f} |"
        )
    print()
    print("rig render+encode = the rig's render_time_s + encode_time_s per frame over the window, against the")
    print("mean of the bare loop run just before; extra server CPU = (process CPU share with cameras - without) x")
    print("window / frames rendered, against that bare loop's process CPU per frame.")
    print()
    return {"runs": runs, "bare": bares}


def run_delay(args) -> dict:
    d = args.down_delay
    common = {"state_rate_hz": 500.0, "down_delay_s": d, "warmup_s": max(args.warmup, d + 1.0), "window_s": args.window}
    cam = {"cameras": True, "fps": 30.0, "size": args.size}
    variants = {
        "states only, shm default": lambda: measure_server(cameras=False, **common),
        "states + cameras 30 fps, shm default": lambda: measure_server(**cam, **common),
        "states + cameras 30 fps, shm off": lambda: measure_server(**cam, shared_memory=False, **common),
    }
    names = list(variants)
    runs: dict[str, list[dict]] = {n: [] for n in names}
    for r, name in rotations(names, args.repeats):
        runs[name].append(variants[name]())
        print(f"  repeat {r + 1}/{args.repeats}: {name} done", flush=True)
    print()
    print(
        f"## (2) Delivered delay: down delay {d:g} s, joint states 500 Hz, {args.repeats} repeats x "
        f"{args.window:g} s pooled; error = arrival - stamp - {d:g} s (ms)"
    )
    print()
    print("| variant | stream | n | p50 | p99 | max | > 50 ms late | achieved rate (Hz) | seq gaps |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in names:
        rs = runs[name]
        err = [e for r in rs for e in r["state_delay_err_s"]]
        gaps = sum(r["state_seq_gaps"] for r in rs)
        print(
            f"| {name} | joint states | {len(err)} | {ms(err, 50)} | {ms(err, 99)} | {ms(err, 100)} "
            f"| {sum(e > 0.05 for e in err)} "
            f"| {med(r['state_hz'] for r in rs):.1f} | {gaps} |"
        )
        for c in CAMERA_NAMES:
            tot = [e for r in rs for e in r["frame_total_s"].get(c, [])]
            if not tot:
                continue
            gaps = sum(r["frame_seq_gaps"].get(c, 0) for r in rs)
            print(
                f"| {name} | camera {c} | {len(tot)} | {ms(tot, 50)} | {ms(tot, 99)} | {ms(tot, 100)} "
                f"| {sum(e > 0.05 for e in tot)} "
                f"| {med(r['fps'].get(c, 0.0) for r in rs):.2f} | {gaps} |"
            )
    print()
    print("Camera frames split (ms): onboard = stamp -> hand-over to the link (snapshot age + render + encode,")
    print("plus the other camera's render when it goes first); link = arrival - hand-over - delay.")
    print()
    print("| variant | camera | onboard p50 | onboard p99 | link p50 | link p99 | link p99 / states-only p99 |")
    print("|---|---|---|---|---|---|---|")
    states_p99 = pct([e for r in runs[names[0]] for e in r["state_delay_err_s"]], 99)
    for name in names[1:]:
        rs = runs[name]
        for c in CAMERA_NAMES:
            onboard = [e for r in rs for e in r["frame_onboard_s"].get(c, [])]
            link = [e for r in rs for e in r["frame_link_s"].get(c, [])]
            if not onboard:
                continue
            print(
                f"| {name} | {c} | {ms(onboard, 50)} | {ms(onboard, 99)} | {ms(link, 50)} | {ms(link, 99)} "
                f"| {pct(link, 99) / states_p99:.1f} |"
            )
    print()
    sizes = [n for name in names[1:] for r in runs[name] for n in r["jpeg_bytes"]]
    print(f"JPEG size: median {pct(sizes, 50) / 1e3:.1f} kB (shared memory applies above 3 kB); joint state ~0.5 kB")
    for name in names:
        worst = ", ".join(
            f"{r['worst_state'][0] * 1e3:.1f} ms at {r['worst_state'][1]:.1f} s"
            f" (other processes {r['others_cores']:.2f} cores)"
            for r in runs[name]
        )
        print(f"latest joint state per run of '{name}' (after server start): {worst}")
    for name in names:
        print(f"other processes during '{name}': {med(r['others_cores'] for r in runs[name]):.2f} cores (median)")
    for name in names:
        for w in sorted({w for r in runs[name] for w in r["warnings"]})[:5]:
            print(f"  server warning [{name}]: {w}")
    return runs


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", choices=("rtf", "delay"), help="rtf: parts 1 and 3; delay: part 2 (default both)")
    parser.add_argument("--repeats", type=int, default=2, help="interleaved repeats of every variant (default 2)")
    parser.add_argument("--window", type=float, default=8.0, help="measured seconds per run (default 8)")
    parser.add_argument("--warmup", type=float, default=2.0, help="seconds run before measuring (default 2)")
    parser.add_argument("--fps", type=float, nargs="+", default=[15.0, 30.0], help="camera rates (default 15 30)")
    parser.add_argument("--size", type=parse_size, default=(640, 480), help="camera WIDTHxHEIGHT (default 640x480)")
    parser.add_argument("--down-delay", type=float, default=0.5, help="down delay of part 2, s (default 0.5)")
    parser.add_argument("--bare-frames", type=int, default=60, help="bare loop frames per camera (default 60)")
    args = harness.parse_args(
        parser,
        argv,
        quick={"repeats": 1, "window": 2.0, "warmup": 6.0, "fps": [15.0], "bare_frames": 5},
        timeout_s=1800.0,
    )
    if args.repeats < 1 or args.window <= 0 or args.warmup < 0 or args.down_delay < 0 or args.bare_frames < 1:
        parser.error("--repeats, --window, --bare-frames must be positive; --warmup, --down-delay >= 0")
    harness.ensure_mujoco_gl()  # this process renders (the bare loop)
    logging.getLogger("era.sim").propagate = False  # warnings are counted and printed with the tables
    logging.getLogger("era.sim").setLevel(logging.WARNING)
    import mujoco

    out = harness.Report("bench_server", args.json, mujoco=mujoco.__version__, numpy=np.__version__)
    with harness.bounded(args.timeout):
        if args.only in (None, "rtf"):
            out.data["rtf_and_cost"] = run_rtf_and_cost(args)
        if args.only in (None, "delay"):
            out.data["delay"] = run_delay(args)
    out.finish()


if __name__ == "__main__":
    main()
