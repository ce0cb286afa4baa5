"""The renderer's cost per camera frame (issue 27): render and JPEG, before and after, and JPEG encoders.

Renders: each configuration in a worker process of its own (a fresh interpreter, as the renderer
process is), rendering with the production renderer (``era_common.render_process.Renderer``, one
per camera, both cameras in turn) the same ``--frames`` poses of a moving arm near the blanket
(``harness.poses.arm_path``; after ``--warmup`` frames), at ``--size`` (640x480). From the old to
the new, one change at a time:

* ``before``: as shipped before issue 27, built in this run: the packaged scene with its old gradient
  skybox added back (``MjSpec.add_texture``, the old element's values), 4x MSAA (``antialias on``:
  ``offsamples`` 4, the old default) and the old JPEG call (``cv2.imencode`` of the flipped view
  ``rgb[:, :, ::-1]``, put in place of ``render_process.encode_jpeg``);
* ``MSAA off``: the same with ``offsamples`` 0;
* ``MSAA off, no skybox``: and the packaged scene as it is now;
* ``after``: and the JPEG as now (``encode_jpeg``: ``cvtColor`` to BGR first), with ``antialias auto``,
  which this machine's software GL resolves to ``offsamples`` 0 (the worker reports what it
  resolved to): what ships;
* ``after, LP_NUM_THREADS=0``: the same with llvmpipe rasterising in the calling thread instead of
  its thread pool (an environment variable of Mesa's: not shipped, measured for a decision).

Per frame: *render* (wall ms: ``update_scene`` + ``render``, the renderer's own ``render_s``), *JPEG*
(wall ms: OpenCV's ``imencode`` as shipped, ``encode_s``), their sum, and the worker's CPU over the
whole frame: ``time.process_time`` inside the worker (``CLOCK_PROCESS_CPUTIME_ID``: user + system
time of every thread of the process, the rasteriser threads of llvmpipe included; the worker
does nothing else meanwhile). Medians, and the CPU's mean over the loop as a check. The
configurations run ``--passes`` times in rotated order (``harness.rotations``), ``--frames`` / passes
frames each time. Not included: the pipe to the parent (under 1 ms per request: bench_cameras.py).

Encoders: in one more worker, ``--encode-frames`` raw 640x480 frames of the ``after`` renders, each
encoded at the shipped quality (80) and 4:2:0 chroma by OpenCV (``cv2.imencode``: its bundled
libjpeg-turbo, from the BGR flip the renderer does), Pillow (``Image.save``: its libjpeg-turbo) and,
if installed, simplejpeg (libjpeg-turbo; a benchmark's comparison, not a dependency): the thread's
CPU ms per encode (``time.thread_time``: the encoders are single-threaded), its wall ms, bytes and
PSNR against the raw frame (dB). The encoders alternate frame by frame, so a change of load hits
all of them.

Targets (issue 27): render + JPEG <= 6 ms wall and <= 9 ms CPU per frame, median, quiet machine.

    MUJOCO_GL=egl python benchmarks/bench_render.py                 # about a minute
    MUJOCO_GL=egl python benchmarks/bench_render.py --frames 400 --passes 4
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HAVE_SIMPLEJPEG = importlib.util.find_spec("simplejpeg") is not None  # a comparison, not a dependency
#: name: (old skybox added back, antialias, old JPEG call, extra environment). ``on`` is 4 samples per
#: pixel, the old default; ``auto`` the new one.
CONFIGS = {
    "before": (True, "on", True, {}),
    "MSAA off": (True, "off", True, {}),
    "MSAA off, no skybox": (False, "off", True, {}),
    "after": (False, "auto", False, {}),
    "after, LP_NUM_THREADS=0": (False, "auto", False, {"LP_NUM_THREADS": "0"}),
}
#: The old scene.xml's skybox, as it was: ``<texture name="space" type="skybox" builtin="gradient"
#: rgb1="0.02 0.02 0.05" rgb2="0 0 0" width="256" height="256"/>``.
OLD_SKYBOX = {"name": "space", "rgb1": [0.02, 0.02, 0.05], "rgb2": [0.0, 0.0, 0.0], "width": 256, "height": 256}
JPEG_QUALITY = 80


def _scene(skybox: bool):
    """The packaged scene, with the old skybox added back if ``skybox``."""
    import mujoco

    from era_common.assets import SCENE_XML
    from era_common.model import SceneModel

    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    if skybox:
        gradient = mujoco.mjtBuiltin.mjBUILTIN_GRADIENT
        spec.add_texture(type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=gradient, **OLD_SKYBOX)
    return SceneModel(spec.compile())


# -- workers (each a process of its own) --------------------------------------------------------------


def _old_encode_jpeg(rgb, quality: int) -> bytes:
    """The JPEG call before issue 27: OpenCV handed the flipped view (same bytes as ``encode_jpeg``)."""
    import cv2

    ok, jpeg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return jpeg.tobytes()


def _render_worker(config: str, frames: int, start: int, warmup: int, width: int, height: int) -> dict:
    """Render ``frames`` poses from ``start`` with both cameras (one production ``Renderer`` each)."""
    from harness.poses import arm_path

    from era_common import render_process
    from era_common.model import SceneModel
    from era_common.render_process import Renderer, RenderRequest
    from era_common.render_settings import RenderSettings
    from era_common.tools import DEFAULT_TOOL

    skybox, antialias, old_jpeg, _env = CONFIGS[config]
    if old_jpeg:
        render_process.encode_jpeg = _old_encode_jpeg  # Renderer.render looks it up on each call
    full = _scene(skybox)
    settings = RenderSettings(antialias, jpeg_quality=JPEG_QUALITY)
    renderers = {
        spec.name: Renderer(SceneModel(full.model, cameras=(spec,)), width, height, settings)
        for spec in full.cameras
        if spec.mounted(DEFAULT_TOOL)  # the inspector's camera only while its tool is held: not here
    }
    qpos = full.model.qpos0.copy()
    rows = []
    first = True
    cpu_loop_s = 0.0
    for i, q in enumerate(arm_path(warmup + frames, start - warmup)):
        qpos[full.qpos_adr] = q
        for name, renderer in renderers.items():
            request = RenderRequest(qpos, [] if first else None)
            cpu0, wall0 = time.process_time(), time.perf_counter()
            ((camera,), (jpeg,)) = renderer.render(request)
            wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
            if i >= warmup:
                cpu_loop_s += cpu_s
                rows.append(
                    {
                        "camera": name,
                        "render_ms": camera.render_s * 1e3,
                        "jpeg_ms": camera.encode_s * 1e3,
                        "frame_wall_ms": wall_s * 1e3,
                        "cpu_ms": cpu_s * 1e3,
                        "bytes": len(jpeg),
                    }
                )
        first = False
    info = next(iter(renderers.values())).info
    for renderer in renderers.values():
        renderer.close()
    return {"config": config, "rows": rows, "info": info.to_json(), "cpu_loop_ms": cpu_loop_s * 1e3}


def _raw_frames(n: int, width: int, height: int) -> list:
    """``n`` raw RGB frames (both cameras in turn) of the ``after`` scene along the same path."""
    from harness.poses import arm_path

    from era_common.render_process import Renderer
    from era_common.render_settings import RenderSettings

    scene = _scene(skybox=False)
    renderer = Renderer(scene, width, height, RenderSettings(jpeg_quality=JPEG_QUALITY))
    qpos = scene.model.qpos0.copy()
    frames = []
    import mujoco

    for q in arm_path((n + 1) // 2):
        qpos[scene.qpos_adr] = q
        renderer.data.qpos[:] = qpos
        mujoco.mj_kinematics(scene.model, renderer.data)
        mujoco.mj_camlight(scene.model, renderer.data)
        for cam_id in scene.camera_ids.values():
            renderer.renderer.update_scene(renderer.data, camera=cam_id)
            frames.append(renderer.renderer.render().copy())
    renderer.close()
    return frames[:n]


def _encoders() -> dict:
    """Each encoder as ``rgb -> JPEG bytes`` at quality 80, 4:2:0 chroma, and what it is."""
    import cv2
    import PIL
    from PIL import Image, features

    from era_common.render_process import encode_jpeg

    cv2_jpeg = next((line.split(":", 1)[1].strip() for line in cv2.getBuildInformation().splitlines()
                     if line.strip().startswith("JPEG:")), "?")  # fmt: skip

    def pillow(rgb):
        out = io.BytesIO()
        Image.fromarray(rgb).save(out, "JPEG", quality=JPEG_QUALITY, subsampling="4:2:0")
        return out.getvalue()

    turbo = features.version_feature("libjpeg_turbo")
    opencv = f"OpenCV {cv2.__version__}, {cv2_jpeg}"
    out = {
        "cv2, flipped view (before)": (lambda rgb: _old_encode_jpeg(rgb, JPEG_QUALITY), opencv),
        "cv2, cvtColor first (encode_jpeg)": (lambda rgb: encode_jpeg(rgb, JPEG_QUALITY), opencv),
        "Pillow": (pillow, f"Pillow {PIL.__version__}, libjpeg-turbo {turbo}"),
    }
    if HAVE_SIMPLEJPEG:
        import simplejpeg

        def simple(rgb):
            return simplejpeg.encode_jpeg(rgb, quality=JPEG_QUALITY, colorspace="RGB", colorsubsampling="420")

        out["simplejpeg"] = (simple, f"simplejpeg {simplejpeg.__version__} (its libjpeg-turbo)")
    return out


def _psnr_db(rgb, jpeg: bytes) -> float:
    import cv2
    import numpy as np

    decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    mse = float(np.mean((decoded.astype(float) - rgb.astype(float)) ** 2))
    return 10 * math.log10(255.0**2 / mse) if mse > 0 else float("inf")


def _encode_worker(frames: int, width: int, height: int) -> dict:
    raws = _raw_frames(frames, width, height)
    encoders = _encoders()
    rows: dict[str, list] = {name: [] for name in encoders}
    for rgb in raws:
        rgb = rgb.copy()  # a fresh buffer, as the renderer hands each frame to the encoder
        for name, (encode, _what) in encoders.items():
            cpu0, wall0 = time.thread_time(), time.perf_counter()
            jpeg = encode(rgb)
            wall_s, cpu_s = time.perf_counter() - wall0, time.thread_time() - cpu0
            rows[name].append({"cpu_ms": cpu_s * 1e3, "wall_ms": wall_s * 1e3, "bytes": len(jpeg),
                               "psnr_db": _psnr_db(rgb, jpeg)})  # fmt: skip
    return {"rows": rows, "what": {name: what for name, (_fn, what) in encoders.items()}}


def _worker(args) -> None:
    if args.worker == "encode":
        result = _encode_worker(args.encode_frames, *args.size)
    else:
        result = _render_worker(args.worker, args.frames, args.start, args.warmup, *args.size)
    print(json.dumps(result))


def _run(args, kind: str, *extra: str) -> dict:
    env = os.environ | {"PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    env |= CONFIGS[kind][3] if kind in CONFIGS else {}
    size = f"{args.size[0]}x{args.size[1]}"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", kind, "--size", size, *extra]
    out = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"worker {kind} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# -- the parent ----------------------------------------------------------------------------------


def _size(text: str) -> tuple[int, int]:
    width, height = (int(v) for v in text.lower().split("x"))
    return width, height


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=200, help="poses per configuration, all passes (default 200)")
    parser.add_argument("--passes", type=int, default=2, help="rotated passes over the configurations (default 2)")
    parser.add_argument("--warmup", type=int, default=5, help="poses rendered first in each worker, not counted")
    parser.add_argument("--encode-frames", type=int, default=200, help="raw frames each encoder encodes (default 200)")
    parser.add_argument("--size", type=_size, default=(640, 480), help="WIDTHxHEIGHT (default 640x480)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--start", type=int, default=0, help=argparse.SUPPRESS)
    if "--worker" in sys.argv:  # a worker measures; the harness stays in the parent
        args = parser.parse_args()
        _worker(args)
        return
    import harness

    harness.ensure_mujoco_gl()
    quick = {"frames": 4, "passes": 1, "warmup": 1, "encode_frames": 4}
    args = harness.parse_args(parser, quick=quick, timeout_s=900.0)
    out = harness.Report("bench_render", args.json, size=f"{args.size[0]}x{args.size[1]}")
    per_pass = max(1, args.frames // args.passes)
    results: dict[str, list[dict]] = {name: [] for name in CONFIGS}
    infos: dict[str, dict] = {}
    with harness.bounded(args.timeout):
        for rep, name in harness.rotations(list(CONFIGS), args.passes):
            extra = ["--frames", str(per_pass), "--start", str(rep * per_pass), "--warmup", str(args.warmup)]
            result = _run(args, name, *extra)
            results[name].append(result)
            infos[name] = result["info"]
        encoded = _run(args, "encode", "--encode-frames", str(args.encode_frames))
    out.data |= {"renders": results, "encode": encoded}

    def rows_of(name: str, camera: str | None = None) -> list[dict]:
        return [r for res in results[name] for r in res["rows"] if camera is None or r["camera"] == camera]

    summary = {}
    for name in CONFIGS:
        rows = rows_of(name)
        frames = len(rows)
        summary[name] = {
            "render_ms": harness.med(r["render_ms"] for r in rows),
            "render_tool_ms": harness.med(r["render_ms"] for r in rows_of(name, "tool")),
            "render_base_ms": harness.med(r["render_ms"] for r in rows_of(name, "base")),
            "jpeg_ms": harness.med(r["jpeg_ms"] for r in rows),
            "sum_ms": harness.med(r["render_ms"] + r["jpeg_ms"] for r in rows),
            "frame_wall_ms": harness.med(r["frame_wall_ms"] for r in rows),
            "cpu_ms": harness.med(r["cpu_ms"] for r in rows),
            "cpu_mean_ms": sum(res["cpu_loop_ms"] for res in results[name]) / max(1, frames),
            "kb": harness.med(r["bytes"] for r in rows) / 1e3,
            "frames": frames,
        }
    base = summary["before"]
    after_info = infos["after"]
    out.note(
        f"GL: {after_info['gl_renderer']} ({after_info['gl_vendor']}, OpenGL {after_info['gl_version']}); "
        f"'after' is antialias {after_info['antialias']}, resolved to offsamples {after_info['offsamples']}"
    )

    def cell(name: str, key: str, fmt: str = ".2f") -> str:
        value = summary[name][key]
        return f"{value:{fmt}}" if name == "before" else f"{value:{fmt}} ({harness.ratio(value, base[key])}x)"

    out.table(
        ["configuration", "skybox", "offsamples", "JPEG call", "render (ms)", "tool / base render (ms)",
         "JPEG (ms)", "render + JPEG (ms)", "CPU per frame (ms)", "CPU mean (ms)", "kB", "frames"],
        [[name, "yes" if CONFIGS[name][0] else "no", infos[name]["offsamples"],
          "flipped view" if CONFIGS[name][2] else "cvtColor", cell(name, "render_ms"),
          f"{summary[name]['render_tool_ms']:.2f} / {summary[name]['render_base_ms']:.2f}", cell(name, "jpeg_ms"),
          cell(name, "sum_ms"), cell(name, "cpu_ms"), f"{summary[name]['cpu_mean_ms']:.2f}",
          f"{summary[name]['kb']:.1f}", summary[name]["frames"]] for name in CONFIGS],
        title=f"per {args.size[0]}x{args.size[1]} frame, medians over {args.frames} poses x 2 cameras "
        f"({args.passes} rotated passes); ratios to 'before' in brackets",
    )  # fmt: skip
    enc = {name: {k: harness.med(r[k] for r in rows) for k in rows[0]} for name, rows in encoded["rows"].items()}
    first = next(iter(enc))
    ref = enc[first]

    def ecell(name: str, key: str) -> str:
        value = enc[name][key]
        return f"{value:.2f}" if name == first else f"{value:.2f} ({harness.ratio(value, ref[key])}x)"

    out.table(
        ["encoder", "CPU (ms)", "wall (ms)", "kB", "PSNR (dB)", "what"],
        [[name, ecell(name, "cpu_ms"), ecell(name, "wall_ms"), f"{e['bytes'] / 1e3:.1f}", f"{e['psnr_db']:.2f}",
          encoded["what"][name]] for name, e in enc.items()],
        title=f"JPEG encode of a {args.size[0]}x{args.size[1]} frame at quality {JPEG_QUALITY}, 4:2:0: medians over "
        f"{args.encode_frames} frames; ratios to the first in brackets",
    )  # fmt: skip
    if not HAVE_SIMPLEJPEG:
        out.note("simplejpeg is not installed (pip install simplejpeg): its row is left out")
    after = summary["after"]
    wall, cpu = ("met" if ok else "not met" for ok in (after["sum_ms"] <= 6.0, after["cpu_ms"] <= 9.0))
    out.note(
        f"targets (quiet machine): render + JPEG {after['sum_ms']:.2f} ms wall (<= 6: {wall}), "
        f"{after['cpu_ms']:.2f} ms CPU (<= 9: {cpu}); before {base['sum_ms']:.2f} ms wall, {base['cpu_ms']:.2f} ms CPU"
    )
    out.finish()


if __name__ == "__main__":
    main()
