"""The renderer process's memory (issue 27): RSS, PSS and anonymous memory against a bare MuJoCo renderer.

Target (issue 27): each renderer process <= 1.1x the RSS of a bare MuJoCo renderer of the same scene,
measured in the same run.

Each variant runs in a driver process of its own (a fresh interpreter), which starts the renderer
process measured (multiprocessing ``spawn``, as ``era_common.render_client`` does), renders
``--frames`` frames of the same scene with the same 640x480 cameras (those mounted with the cutter in
hand: ``tool`` and ``base``; the inspector's camera is in the scene and off) at the same moving poses
(``harness.poses.arm_path``), and reads the renderer's ``/proc/PID/smaps_rollup`` after it is ready
and every ``--sample-every`` frames (``harness.smaps_rollup_mb``: RSS, PSS, anonymous; MiB), and at
the end its ``/proc/PID/smaps`` by mapping, summed by what maps it (``CATEGORIES``):

* ``bare``: the baseline the issue names: a spawned process with only MuJoCo and NumPy (and the
  standard library) imported, one ``mujoco.Renderer`` rendering both cameras in turn (as the
  production ``Renderer`` does), the model as compiled (``offsamples`` 4, the scene's 1280x960
  offscreen buffer), pickled over the pipe; per frame its ``qpos``, ``mj_kinematics`` and
  ``mj_camlight``, ``update_scene`` and ``render`` per camera;
* ``bare, offsamples 0``: the pictures production renders here (``antialias auto`` is 0 samples on
  a software GL); ``+ cv2 JPEG``: and OpenCV imported, each picture encoded as
  ``render_process.encode_jpeg`` does and sent back; ``+ the cuts``: and the production feed's cut
  polylines drawn (``era_common.scene_lines``, MuJoCo and NumPy alone);
* ``bare, a Renderer per camera``: ``bare`` with one ``mujoco.Renderer`` (one GL context) per camera;
  ``bare, framebuffer fitted``: ``bare`` with its offscreen buffer at the pictures' size (what
  ``render_process.fit_framebuffer`` does: here with 4 samples);
* ``production, poses only``: ``era_common.render_process.serve`` through a ``sim_server.cameras.CameraRig``
  (which drives its ``RendererClient``; the inspector camera is in the scene, not in hand, not
  rendered), fed the poses alone;
* ``production``: the same fed as the sim feeds it (``Feed``, a cycle of 169 frames): the arm
  moving, the flap's three cuts and two more the length of the blanket, each open polyline growing
  ``POINTS_PER_FRAME`` points of 2 mm a frame (``RenderRequest.polylines`` each time the cuts change,
  as the rig sends them), the flap they free formed (``flaps``) and folded to 120 degrees (its hinge
  in ``qpos``), then a reset (no cuts, no flaps, the arm at home for a frame): 2.4 m of cuts, 1 200
  capsules drawn per camera at the end of a cycle, about what the soak drew before each reset;
* ``production, MALLOC_ARENA_MAX=2``: the same with glibc's malloc arenas capped at 2 in the
  renderer's environment;
* ``production before fit_framebuffer``: the same with the renderer's offscreen buffer the scene's
  1280x960, as before ``render_process.fit_framebuffer`` (``_serve_before_fit``); its JPEGs are
  compared with ``production``'s, byte for byte (a SHA-256 over every frame);
* ``production, poses only, from era-teleop's script``: spawned from a main module that imports what
  the ``era-teleop`` console script imports (``era_teleop.launcher``): spawn imports the parent's main
  module again in the child (as ``__mp_main__``) unless it ran as ``-c`` or ``-m pkg``
  (``pkg.__main__``: ``python -m era_teleop``). The other drivers run as ``-c``: nothing of theirs
  is imported in the child (the bare ones import this module, for ``_bare_serve``).

Ratios to ``bare`` (the target's) and to ``bare, offsamples 0`` (the same pictures). Peak RSS is
``VmHWM``. The variants run one after the other, never side by side (shared pages would divide PSS). The
driver also spawns a probe (``_imports_probe``: what a child importing ``era_common.render_process``
holds in ``sys.modules``, and the parent's main if spawn ran it again there) from the same main, before the
renderer. Memory does not depend on the machine's load the way time does; the load is printed anyway
(the run's length does: a frame with 1 200 capsules takes 0.2..0.4 s on llvmpipe).

    MUJOCO_GL=egl python benchmarks/bench_renderer_memory.py                 # 10..40 minutes, as loaded
    MUJOCO_GL=egl python benchmarks/bench_renderer_memory.py --frames 350 --sample-every 25 --json mem.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np  # the bare renderer imports it anyway (it imports this module to find its main)

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
#: name: (the renderer and its options, what it is fed, its extra environment, the driver's main: ``-c``
#: or ``script``). A bare renderer's options (``_bare_serve``): ``no-msaa``, ``jpeg``, ``per-camera``, ``fit``,
#: ``cuts``.
VARIANTS = {
    "bare": ("bare", "poses", {}, "-c"),
    "bare, offsamples 0": ("bare no-msaa", "poses", {}, "-c"),
    "bare, offsamples 0, + cv2 JPEG": ("bare no-msaa jpeg", "poses", {}, "-c"),
    "bare, a Renderer per camera": ("bare per-camera", "poses", {}, "-c"),
    "bare, framebuffer fitted": ("bare fit", "poses", {}, "-c"),
    "bare, offsamples 0, + the cuts": ("bare no-msaa cuts", "rig", {}, "-c"),
    "production, poses only": ("production", "poses", {}, "-c"),
    "production, poses only, from era-teleop's script": ("production", "poses", {}, "script"),
    "production": ("production", "rig", {}, "-c"),
    "production, MALLOC_ARENA_MAX=2": ("production", "rig", {"MALLOC_ARENA_MAX": "2"}, "-c"),
    "production before fit_framebuffer": ("production-before", "rig", {}, "-c"),
}
BASELINE = "bare"
#: The baseline rendering the pictures production renders here (no MSAA: ``antialias auto`` on llvmpipe).
SAME_PICTURES = "bare, offsamples 0"
PRODUCTION = "production"
BEFORE = "production before fit_framebuffer"
TARGET_RATIO = 1.1
JPEG_QUALITY = 80
#: The sim-like cycle: moving, the flap's three cuts (``harness.flap.FLAP_UV``), the flap formed and
#: folded, two more cuts the length of the blanket, a reset. About the soak's cuts between its resets
#: (five of 0.2..0.8 m): 2.4 m, 1 200 points.
MOVE_FRAMES = 20  # moving, no cut open
EXTRA_CUTS_UV = (((-0.45, 0.2), (0.45, 0.2)), ((0.45, -0.2), (-0.45, -0.2)))  # blanket (u, v), m
SPACING_M = 0.002  # a cut's points apart (m): sim_server.blanket.DEFAULT_MIN_SPACING_M
POINTS_PER_FRAME = 12  # a cut's growth per frame, 24 mm: 0.1 m/s as the soak's renderer saw it (4 frames/s)
FOLD_FRAMES = 45  # the flap folded from 0 to FOLD_DEG
FOLD_DEG = 120.0
#: What maps memory in a renderer process, by a part of the mapping's path (the first that matches);
#: "anonymous mmap" is a mapping with no path (malloc's arenas and large blocks, GL buffers).
CATEGORIES = (
    ("[heap]", "heap (brk: the main arena)"),
    ("libLLVM", "LLVM"),
    ("libgallium", "Mesa (gallium, llvmpipe)"),
    ("dri", "Mesa (gallium, llvmpipe)"),
    ("mesa", "Mesa (gallium, llvmpipe)"),
    ("libEGL", "EGL, GL, glvnd"),
    ("libGL", "EGL, GL, glvnd"),
    ("libOpenGL", "EGL, GL, glvnd"),
    ("opencv", "OpenCV and its bundled libraries"),
    ("/cv2/", "OpenCV and its bundled libraries"),
    ("/mujoco/", "MuJoCo"),
    ("numpy", "NumPy and its libraries"),
    ("python3", "Python and its extensions"),
    ("libpython", "Python and its extensions"),
    ("[stack]", "stacks and the kernel's"),
    ("[", "stacks and the kernel's"),
)
ANONYMOUS = "anonymous mmap (arenas, large blocks, GL buffers)"
OTHER = "other libraries and files"
#: What the era-teleop console script's main imports (the driver's main for the ``script`` variant).
SCRIPT_MAIN = """from era_teleop.launcher import main  # noqa: F401  (what the era-teleop console script imports)

if __name__ == "__main__":
    import sys

    import bench_renderer_memory

    bench_renderer_memory.drive(sys.argv[1:])
"""


def category(path: str) -> str:
    """What a mapping of ``/proc/PID/smaps`` (its path, ``""`` if anonymous) counts as (``CATEGORIES``)."""
    if not path:
        return ANONYMOUS
    return next((name for part, name in CATEGORIES if part in path), OTHER)


# -- the renderer processes (spawned children of a driver) ------------------------------------------


def _main_rerun() -> str | None:
    """The file of the parent's main module that spawn ran again in this child, as ``__mp_main__``; None
    when it ran none (``__mp_main__`` is then this interpreter's own ``__main__``, which has no file)."""
    return getattr(sys.modules.get("__mp_main__"), "__file__", None)


def _imports_probe(conn) -> None:
    """Send what a spawned child importing ``era_common.render_process`` (as ``serve``'s unpickling
    does) holds: its module names and ``_main_rerun``."""
    import era_common.render_process  # noqa: F401

    conn.send((sorted(sys.modules), _main_rerun()))


def _serve_before_fit(*args) -> None:
    """``render_process.serve`` as it was before ``fit_framebuffer``: the scene's offscreen buffer kept."""
    from era_common import render_process

    render_process.fit_framebuffer = lambda *_args: None  # Renderer looks it up when it is made
    render_process.serve(*args)


def _bare_serve(conn, width: int, height: int, options: tuple[str, ...]) -> None:
    """A bare MuJoCo renderer: MuJoCo and NumPy only, and with ``options``: ``jpeg``: OpenCV, each picture
    encoded as ``render_process.encode_jpeg`` does and sent back; ``per-camera``: one ``mujoco.Renderer``
    per camera (else one for all); ``no-msaa``: the model's ``offsamples`` set to 0 (else as compiled);
    ``fit``: its offscreen buffer at the pictures' size (``render_process.fit_framebuffer``); ``cuts``:
    the request's polylines drawn (``era_common.scene_lines``, MuJoCo and NumPy alone).

    Receives the model and the camera ids, then ``(qpos, polylines or None for the same, lift)`` per
    frame; answers ``("frames", n)`` after one ``send_bytes`` per JPEG (with ``jpeg``). Ends on EOF."""
    import mujoco
    import numpy as np

    model, camera_ids = conn.recv()
    if "jpeg" in options:
        import cv2
    if "cuts" in options:
        from era_common.scene_lines import add_polylines
    if "no-msaa" in options:
        model.vis.quality.offsamples = 0
    if "fit" in options:  # what render_process.fit_framebuffer does, without importing era_common
        model.vis.global_.offwidth, model.vis.global_.offheight = width, height
    data = mujoco.MjData(model)
    per_camera = "per-camera" in options
    renderers = {c: mujoco.Renderer(model, height=height, width=width) for c in (camera_ids if per_camera else [-1])}
    conn.send((sorted(sys.modules), _main_rerun()))
    polylines = []
    while True:
        try:
            qpos, lines, lift_m = conn.recv()
        except EOFError:
            os._exit(0)
        polylines = polylines if lines is None else lines
        data.qpos[:] = np.asarray(qpos)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        for cam in camera_ids:
            renderer = renderers[cam if per_camera else -1]
            renderer.update_scene(data, camera=cam)
            if "cuts" in options and polylines:
                add_polylines(renderer.scene, polylines, lift_m=lift_m)
            rgb = renderer.render()
            if "jpeg" in options:  # what render_process.encode_jpeg does, without importing era_common
                bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
                _ok, out = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                conn.send_bytes(out.tobytes())
        conn.send(("frames", len(camera_ids)))


# -- what the renderers are fed -------------------------------------------------------------------


class Feed:
    """The frames every variant renders: ``qpos`` per frame and, for the ``rig`` feed, the cuts and
    flaps the sim would show at it (``polylines`` in the world frame on the blanket's mid-plane, m;
    ``flaps``: ``era_common.flaps.Flap``; ``version`` changes whenever either does). The ``poses``
    feed is the same ``qpos`` (the arm's path, the fold's hinge, the reset's jump home) without them."""

    def __init__(self, scene, frames: int, rig: bool):
        from harness.flap import FLAP_UV
        from harness.poses import arm_path

        from era_common.flaps import find_flaps

        self.scene = scene
        self.rig = rig
        self.cuts_uv = [self._points(a, b) for a, b in (*FLAP_UV, *EXTRA_CUTS_UV)]
        self.flap = find_flaps(self.cuts_uv[: len(FLAP_UV)], scene.blanket.size)[0]
        self.hinge_adr = scene.flap_slots.slot(self.flap.id).qpos_adr
        self.cycle = self._cycle(len(FLAP_UV))
        self.path = list(arm_path(frames))

    @staticmethod
    def _points(a, b) -> np.ndarray:
        """A straight cut from ``a`` to ``b`` (blanket (u, v), m) as the sim keeps it: a point every ``SPACING_M``."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        return np.linspace(a, b, int(np.ceil(np.linalg.norm(b - a) / SPACING_M)) + 1)

    def _cycle(self, flap_cuts: int) -> list[tuple[tuple[int, ...], float | None]]:
        """Each frame of a cycle: the points shown of each cut and the fold (0..1 of ``FOLD_DEG``, None
        before the flap forms); the last frame is the reset's (nothing shown)."""
        shown = [0] * len(self.cuts_uv)
        fold = None
        frames = [(tuple(shown), fold)] * MOVE_FRAMES
        for i, line in enumerate(self.cuts_uv):
            if i == flap_cuts:  # the flap's cuts are done: it forms, and the blanket tool folds it
                frames += [(tuple(shown), j / (FOLD_FRAMES - 1)) for j in range(FOLD_FRAMES)]
                fold = 1.0
            while shown[i] < len(line):
                shown[i] = min(len(line), shown[i] + POINTS_PER_FRAME)
                frames.append((tuple(shown), fold))
        return [*frames, ((0,) * len(self.cuts_uv), None)]

    def at(self, k: int) -> tuple[np.ndarray, list, tuple, tuple]:
        """Frame ``k``: ``(qpos, polylines, flaps, version)``."""
        scene = self.scene
        cycle, t = divmod(k, len(self.cycle))
        shown, fold = self.cycle[t]
        q = scene.home_qpos if t == len(self.cycle) - 1 else self.path[k]
        qpos = scene.qpos_for(q)
        if fold is not None:
            qpos[self.hinge_adr] = np.radians(FOLD_DEG) * fold
        if not self.rig:
            return qpos, [], (), (0,)
        lines = [np.array([scene.blanket.from_plane([u, v, 0.0]) for u, v in uv[:n]])
                 for uv, n in zip(self.cuts_uv, shown, strict=True) if n >= 2]  # fmt: skip
        flaps = () if fold is None else (self.flap,)
        return qpos, lines, flaps, (cycle, shown, fold is not None)


# -- the drivers (a process of their own each) ------------------------------------------------------


def _sample(pid: int, frame: int) -> dict:
    """The renderer's memory after ``frame`` frames: ``harness.SMAPS_FIELDS`` and ``Peak`` (``VmHWM``), MiB."""
    import harness

    return {"frame": frame, **harness.smaps_rollup_mb(pid), "Peak": harness.peak_rss_mb(pid)}


def _by_category(pid: int) -> dict[str, dict[str, float]]:
    """The renderer's mappings now, summed by ``category`` (MiB per ``harness.SMAPS_FIELDS``)."""
    import harness

    out: dict[str, dict[str, float]] = {}
    for path, fields in harness.smaps_mappings_mb(pid):
        into = out.setdefault(category(path), dict.fromkeys(fields, 0.0))
        for name, value in fields.items():
            into[name] = into.get(name, 0.0) + value
    return out


def _probe_imports() -> tuple[int, str | None]:
    """(modules, ``_main_rerun``) of a child spawned from this driver importing ``render_process``."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    conn, child_conn = ctx.Pipe()
    process = ctx.Process(target=_imports_probe, args=(child_conn,), daemon=True)
    process.start()
    child_conn.close()
    modules, main_rerun = conn.recv()
    process.join(10)
    return len(modules), main_rerun


def _drive_bare(kind: str, feed: Feed, frames: int, every: int, width: int, height: int) -> dict:
    """``_bare_serve`` with the options ``kind`` names after ``bare``, fed frame by frame: the polylines
    when they changed (as ``CameraRig`` sends them), with the lift ``render_process.Renderer`` draws them at."""
    import multiprocessing

    from era_common.scene_lines import cut_lift_m

    scene = feed.scene
    options = tuple(kind.split()[1:])
    cameras = [scene.camera_ids[name] for name in scene.mounted_cameras("cutter")]
    lift_m = cut_lift_m(scene.blanket.normal, scene.blanket.thickness)
    ctx = multiprocessing.get_context("spawn")
    conn, child_conn = ctx.Pipe(duplex=True)
    process = ctx.Process(target=_bare_serve, args=(child_conn, width, height, options), name="bare", daemon=True)
    process.start()
    child_conn.close()
    conn.send((scene.model, cameras))
    modules, main_rerun = conn.recv()
    samples = [_sample(process.pid, 0)]
    version = None
    for k in range(frames):
        qpos, lines, _flaps, now = feed.at(k)
        conn.send((qpos, lines if now != version else None, lift_m))
        version = now
        for _jpeg in cameras if "jpeg" in options else ():
            conn.recv_bytes()
        conn.recv()  # ("frames", n)
        if (k + 1) % every == 0 or k + 1 == frames:
            samples.append(_sample(process.pid, k + 1))
    breakdown = _by_category(process.pid)
    conn.close()
    process.join(5)
    return {"samples": samples, "breakdown": breakdown, "modules": len(modules), "main_rerun": main_rerun}


def _drive_production(feed: Feed, frames: int, every: int, width: int, height: int, before: bool) -> dict:
    """``render_process.serve`` (``_serve_before_fit`` if ``before``) through a ``CameraRig`` (its
    ``RendererClient``), fed frame by frame: each state submitted until the rig has rendered it (the rig
    renders on change, so each is new). ``jpeg_sha256``: of every JPEG rendered, in order."""
    import hashlib
    import threading

    from sim_server.cameras import CameraRig

    scene = feed.scene
    current = {"k": 0}
    digest = hashlib.sha256()

    def step():
        return feed.at(current["k"])

    rendered = threading.Event()

    def on_frame(frame) -> None:
        if not frame.unchanged:  # a frame handed on again is not a render
            digest.update(frame.jpeg)
            rendered.set()

    rig = CameraRig(
        scene, on_frame, fps=1000.0, width=width, height=height,
        polylines=lambda: step()[1], cuts_version=lambda: step()[3], flaps=lambda: step()[2],
        in_hand=lambda: "cutter",
    )  # fmt: skip
    if before:
        rig.renderer_main = _serve_before_fit
    if not rig.start():
        raise SystemExit(f"the renderer did not start: {rig.error}")
    per_frame = len(scene.mounted_cameras("cutter"))
    samples = [_sample(rig.pid, 0)]
    try:
        for k in range(frames):
            current["k"] = k
            target = rig.frames_rendered + per_frame
            qpos = step()[0]
            while rig.frames_rendered < target:
                if rig.error:
                    raise SystemExit(f"the renderer failed: {rig.error}")
                rig.submit_state(qpos, time.time(), k * 0.002)
                rendered.wait(0.002)
                rendered.clear()
            if (k + 1) % every == 0 or k + 1 == frames:
                samples.append(_sample(rig.pid, k + 1))
        breakdown = _by_category(rig.pid)
    finally:
        rig.stop()
    return {"samples": samples, "breakdown": breakdown, "jpeg_sha256": digest.hexdigest()}


def drive(argv: list[str]) -> None:
    """A driver's main: run one variant (``--variant``) and print its samples as JSON (the last line)."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--variant", required=True, choices=list(VARIANTS))
    parser.add_argument("--frames", type=int, required=True)
    parser.add_argument("--sample-every", type=int, required=True)
    args = parser.parse_args(argv)
    import harness  # noqa: F401  (the repository on sys.path: this checkout's packages)

    from era_common.cameras import DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX
    from era_common.model import SceneModel

    kind, fed, _env, _main = VARIANTS[args.variant]
    modules, main_rerun = _probe_imports()
    feed = Feed(SceneModel(), args.frames, rig=fed == "rig")
    size = (DEFAULT_WIDTH_PX, DEFAULT_HEIGHT_PX)
    if not kind.startswith("bare"):
        result = _drive_production(feed, args.frames, args.sample_every, *size, before=kind == "production-before")
        result |= {"modules": modules, "main_rerun": main_rerun}
    else:
        result = _drive_bare(kind, feed, args.frames, args.sample_every, *size)
    print(json.dumps({"variant": args.variant, **result}))


# -- the parent ----------------------------------------------------------------------------------


def _run(name: str, frames: int, every: int, script_dir: Path) -> dict:
    """Run variant ``name`` in a driver process of its own; its result."""
    _kind, _fed, extra_env, main = VARIANTS[name]
    env = os.environ | extra_env
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(BENCH), str(REPO), os.environ.get("PYTHONPATH")) if p)
    flags = ["--variant", name, "--frames", str(frames), "--sample-every", str(every)]
    if main == "script":
        cmd = [sys.executable, str(script_dir / "era_teleop_like_main.py"), *flags]
    else:
        cmd = [sys.executable, "-c", "import sys, bench_renderer_memory as b; b.drive(sys.argv[1:])", *flags]
    out = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"variant {name!r} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=700, help="frames each variant renders (default 700)")
    parser.add_argument("--sample-every", type=int, default=50, help="frames between samples (default 50)")
    parser.add_argument("--only", nargs="+", choices=list(VARIANTS), help="these variants only (and the baseline)")
    import harness

    harness.ensure_mujoco_gl()
    args = harness.parse_args(parser, quick={"frames": 20, "sample_every": 10}, timeout_s=3600.0)
    names = [n for n in VARIANTS if not args.only or n in args.only or n == BASELINE]
    out = harness.Report("bench_renderer_memory", args.json, frames=args.frames)
    results = {}
    with harness.bounded(args.timeout), tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "era_teleop_like_main.py").write_text(SCRIPT_MAIN)
        for name in names:
            results[name] = _run(name, args.frames, args.sample_every, Path(tmp))
            if args.json is not None:  # each variant kept as it ends: a run the watchdog stops keeps them
                Path(f"{args.json}.partial").write_text(json.dumps(results))
            last = results[name]["samples"][-1]
            load = os.getloadavg()[0]
            print(f"{name}: RSS {last['Rss']:.1f} MB at frame {last['frame']}, load {load:.2f}", flush=True)
    out.data["results"] = results
    _tables(out, names, results, args)
    out.finish()


def _ratio_cell(value: float, *bases: float) -> str:
    """``value`` and its ratio to each of ``bases``: ``195.6 (0.87x, 1.18x)``."""
    import harness

    return f"{value:.1f} ({', '.join(f'{harness.ratio(value, b)}x' for b in bases)})"


def _tables(out, names: list[str], results: dict, args) -> None:
    base = results[BASELINE]
    same = results.get(SAME_PICTURES, base)
    out.table(
        ["frame", *(f"{n}" for n in names)],
        [[s["frame"], *(_ratio_cell(results[n]["samples"][i]["Rss"], s["Rss"]) for n in names)]
         for i, s in enumerate(base["samples"])],
        title=f"RSS (MB) of each renderer process after N frames (2 cameras a frame, 640x480); ratio to {BASELINE}",
    )  # fmt: skip
    rows = []
    for n in names:
        first, last = results[n]["samples"][0], results[n]["samples"][-1]
        b, p = base["samples"][-1], same["samples"][-1]
        cells = [_ratio_cell(last[f], b[f], p[f]) for f in ("Rss", "Peak", "Pss", "Anonymous")]
        rerun = results[n]["main_rerun"]
        rows.append(
            [
                n,
                *cells,
                f"{last['Rss'] - first['Rss']:+.1f}",
                results[n]["modules"],
                Path(rerun).name if rerun else "none",
            ]
        )
    out.table(
        ["variant", "RSS MB", "peak RSS MB", "PSS MB", "anonymous MB", "RSS growth from ready MB", "child's modules",
         "parent's main run again"],
        rows,
        title=f"at the end ({args.frames} frames); ratios to {BASELINE}, then to {SAME_PICTURES}, in brackets",
    )  # fmt: skip
    _breakdown_table(out, names, results)
    _notes(out, results)


def _breakdown_table(out, names: list[str], results: dict) -> None:
    def field(n: str, c: str, f: str) -> float:
        return results[n]["breakdown"].get(c, {}).get(f, 0.0)

    cats = sorted({c for n in names for c in results[n]["breakdown"]}, key=lambda c: -field(BASELINE, c, "Rss"))
    pairs = [(a, b) for a, b in ((PRODUCTION, SAME_PICTURES), (BEFORE, PRODUCTION)) if a in results and b in results]
    out.table(
        ["mapped by", *names, *(f"{a} - {b}" for a, b in pairs)],
        [[c, *(f"{field(n, c, 'Rss'):.1f} ({field(n, c, 'Anonymous'):.1f})" for n in names),
          *(f"{field(a, c, 'Rss') - field(b, c, 'Rss'):+.1f}" for a, b in pairs)]
         for c in cats if any(field(n, c, "Rss") >= 0.05 for n in names)],
        title="what the RSS is made of at the end, by mapping (/proc/PID/smaps): RSS (anonymous) MB",
    )  # fmt: skip


def _notes(out, results: dict) -> None:
    import harness

    if PRODUCTION not in results:
        return
    prod, base = results[PRODUCTION]["samples"], results[BASELINE]["samples"]
    ratios = [harness.ratio(p["Rss"], b["Rss"]) for p, b in zip(prod, base, strict=True)]
    last = prod[-1]["Rss"] / base[-1]["Rss"]
    met = "met" if last <= TARGET_RATIO else "not met"
    out.note(
        f"target: {PRODUCTION} / {BASELINE} RSS <= {TARGET_RATIO}: {last:.2f} at the end ({met}); "
        f"per sample {', '.join(ratios)}"
    )
    if SAME_PICTURES in results:
        same = prod[-1]["Rss"] / results[SAME_PICTURES]["samples"][-1]["Rss"]
        out.note(f"{PRODUCTION} / {SAME_PICTURES} (the same pictures' MSAA) RSS: {same:.2f} at the end")
    if BEFORE in results:
        equal = results[BEFORE]["jpeg_sha256"] == results[PRODUCTION]["jpeg_sha256"]
        out.note(f"{BEFORE} and {PRODUCTION}: the same JPEG bytes, every frame: {'yes' if equal else 'NO'}")


if __name__ == "__main__":
    main()
