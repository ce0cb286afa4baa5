"""``era-sim``: the headless sim server (also ``python -m sim_server``)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import threading
from collections.abc import Callable, Iterator

import numpy as np
import zenoh

from era_common import gl
from era_common.cameras import DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX
from era_common.cli import StartupError, configure_logging, freeze_heap_for_exit, install_signal_handlers
from era_common.kinematics import JOINT_NAMES
from era_common.link_settings import add_link_arguments, link_from_args
from era_common.render_settings import ANTIALIAS_CHOICES, DEFAULT_JPEG_QUALITY, RenderSettings
from era_common.wrench_settings import add_wrench_arguments, wrench_from_args
from era_common.zenoh_session import DEFAULT_ENDPOINT, add_zenoh_arguments, explain_open_error, options_from_args


def parse_size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"camera size must look like 640x480, got {text!r}") from None
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise argparse.ArgumentTypeError(f"camera size {width}x{height} out of range 16..4096")
    return width, height


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="era-sim", description="Headless MuJoCo sim of the ERA arm on Zenoh.")
    add_link_arguments(parser)
    sim = parser.add_argument_group("simulation")
    sim.add_argument("--speed", type=float, default=1.0, help="sim time per wall time (default 1: real time)")
    sim.add_argument("--state-rate", type=float, default=50.0, help="joint state rate, Hz (default 50)")
    sim.add_argument("--camera-fps", type=float, default=15.0, help="frames per second per camera (default 15)")
    size = (DEFAULT_WIDTH_PX, DEFAULT_HEIGHT_PX)
    sim.add_argument("--camera-size", type=parse_size, default=size, help=f"WIDTHxHEIGHT (default {size[0]}x{size[1]})")
    sim.add_argument("--no-cameras", action="store_true", help="do not render the cameras")
    sim.add_argument(
        "--camera-antialias",
        default="auto",
        metavar="{" + ",".join(ANTIALIAS_CHOICES) + "}",
        help="4x multisampling of the camera pictures: auto (default) is off on a software GL (on llvmpipe "
        "it nearly triples the render) and on with a GPU",
    )
    sim.add_argument(
        "--camera-jpeg-quality",
        default=str(DEFAULT_JPEG_QUALITY),
        metavar="1..100",
        help=f"JPEG quality of the camera frames (default {DEFAULT_JPEG_QUALITY})",
    )
    sim.add_argument(
        "--joint-offset",
        nargs=2,
        action="append",
        default=[],
        metavar=("JOINT", "DEG"),
        help="a model error on purpose: joint JOINT's link (1-6) stands DEG degrees from what its encoder reads, "
        "tracks and telemeters; the ground model does not know (repeatable)",
    )
    sim.add_argument(
        "--blanket-feature",
        action="append",
        default=[],
        metavar="KIND,...",
        help="a feature of the blanket the ground does not know, in blanket coordinates (m from its centre along "
        "u, v): hard_point,U,V,RADIUS (a fastener under it) or seam,U1,V1,U2,V2,WIDTH (a taped seam) (repeatable)",
    )
    sim.add_argument(
        "--tool-misalign",
        default=None,
        metavar="MM,DEG[,SEED]",
        help="a model error on purpose: every slot of the tool box stands MM millimetres and DEG degrees off its "
        "nominal pose (directions drawn per slot from SEED, default 0); the ground does not know. The capture "
        "envelope is 5 mm and 2 degrees (era_common/tools.py)",
    )
    sim.add_argument(
        "--cut-monitor",
        choices=["on", "off"],
        default="on",
        help="the cut's force anomaly detector: holds a cut whose force leaves its band (default on; off: no holds, "
        "the force limit stays)",
    )
    sim.add_argument(
        "--lost-ground",
        type=float,
        default=5.0,
        metavar="S",
        help="a running procedure holds when the authority holder's heartbeat has not come for S seconds "
        "(3..600, default 5)",
    )
    add_wrench_arguments(parser)
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_zenoh_arguments(parser, default_listen=[DEFAULT_ENDPOINT])
    return parser


def joint_offsets_rad(pairs: list[list[str]]) -> tuple[float, ...]:
    """The six link-minus-encoder offsets (rad) from ``--joint-offset JOINT DEG`` pairs; ValueError naming the flag."""
    from sim_server.config import MAX_JOINT_OFFSET_RAD

    limit_deg = float(np.degrees(MAX_JOINT_OFFSET_RAD))
    offsets = np.zeros(len(JOINT_NAMES))
    for joint, deg in pairs:
        name = joint if joint.startswith("joint") else f"joint{joint}"
        if name not in JOINT_NAMES:
            raise ValueError(f"--joint-offset: joint must be 1..{len(JOINT_NAMES)} (or joint1..), got {joint!r}")
        try:
            value = float(deg)
        except ValueError:
            raise ValueError(f"--joint-offset: DEG must be a number of degrees, got {deg!r}") from None
        if not abs(value) <= limit_deg:
            raise ValueError(f"--joint-offset: {value:g}° for {name} is not within ±{limit_deg:g}° (a model error)")
        offsets[JOINT_NAMES.index(name)] = np.radians(value)
    return tuple(offsets.tolist())


def blanket_features_from_args(texts: list[str]) -> tuple:
    """The ``--blanket-feature`` values, parsed and checked on the packaged blanket (loaded only when there
    are some); ValueError naming the flag."""
    if not texts:
        return ()
    from era_common.model import SceneModel
    from sim_server.blanket_features import features_from_flags, parse_feature

    for text in texts:  # the value's own errors first, before the model is loaded
        parse_feature(text)
    return features_from_flags(texts, SceneModel().blanket)


def tool_misalign_from_args(text: str | None):
    """The ``--tool-misalign`` value (None: none); ValueError naming the flag."""
    if text is None:
        return None
    from sim_server.tool_interface import ToolMisalign

    return ToolMisalign.parse(text)


def camera_render_from_args(args: argparse.Namespace) -> RenderSettings:
    """The cameras' ``RenderSettings`` from ``--camera-antialias`` and ``--camera-jpeg-quality`` (taken
    as text, so a bad value is one line naming the flag); ValueError naming the flag."""
    try:
        quality = int(args.camera_jpeg_quality)
    except ValueError:
        quality = args.camera_jpeg_quality  # not an integer: RenderSettings refuses it, naming the range
    try:
        return RenderSettings(args.camera_antialias, jpeg_quality=quality)
    except ValueError as exc:
        message = str(exc)
        for field, flag in (("antialias", "--camera-antialias"), ("jpeg_quality", "--camera-jpeg-quality")):
            message = message.replace(f"'{field}'", flag)
        raise ValueError(message) from None


def config_from_args(args: argparse.Namespace):
    from era_common.cut.force_band import ForceBandSettings
    from sim_server.config import ServerConfig

    return ServerConfig(
        link=link_from_args(args),
        speed=args.speed,
        state_rate_hz=args.state_rate,
        camera_fps=args.camera_fps,
        camera_width=args.camera_size[0],
        camera_height=args.camera_size[1],
        cameras=not args.no_cameras,
        camera_render=camera_render_from_args(args),
        joint_offset_rad=joint_offsets_rad(args.joint_offset),
        wrench=wrench_from_args(args),
        blanket_features=blanket_features_from_args(args.blanket_feature),
        tool_misalign=tool_misalign_from_args(args.tool_misalign),
        cut_monitor=ForceBandSettings() if args.cut_monitor == "on" else None,
        lost_ground_s=args.lost_ground,
        prefix=args.prefix,
        zenoh=options_from_args(args),
    )


@contextlib.contextmanager
def serving(config, on_fatal=None) -> Iterator:
    """A started sim server with its physics running; stopped (sessions closed) on exit.

    ``on_fatal`` is called if a thread the arm needs dies (``server.fatal_error`` then says why).
    """
    from sim_server.server import SimServer

    server = SimServer(config, on_fatal=on_fatal)
    try:
        server.start()
    except zenoh.ZError as exc:
        raise StartupError(explain_open_error(exc, config.zenoh)) from None
    server.serve_in_thread()
    try:
        yield server
    finally:
        logging.getLogger("era.sim").info("shutting down")
        server.stop()


def run_with_sim(args: argparse.Namespace, prog: str, body: Callable) -> int:
    """The main of every program that carries the sim (``era-sim``, ``era-teleop``); its exit code.

    Logging, MuJoCo's GL backend (``MUJOCO_GL``, unless the user set it: the cameras' renderer
    process inherits it), the config from the flags (2 with the reason when they are bad), Ctrl-C
    and SIGTERM, then ``body(server, stop)`` runs while the sim serves, and returns once ``stop`` is
    set (by a signal, or by the server when a thread it needs died: then the exit code is 1).
    """
    configure_logging(args.log_level)
    gl.choose_mujoco_gl()
    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    install_signal_handlers(stop)
    try:
        with serving(config, on_fatal=stop.set) as server:
            body(server, stop)
    except StartupError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    freeze_heap_for_exit()
    return 1 if server.fatal_error else 0


def main(argv: list[str] | None = None) -> int:
    return run_with_sim(build_parser().parse_args(argv), "era-sim", lambda _server, stop: stop.wait())


if __name__ == "__main__":
    sys.exit(main())
