"""``era-sim``: the headless sim server (also ``python -m sim_server``)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import threading
from collections.abc import Iterator

from era_common.cli import configure_logging, freeze_heap_for_exit, install_signal_handlers
from era_common.link_settings import LinkSettings
from era_common.zenoh_session import DEFAULT_ENDPOINT, add_zenoh_arguments, options_from_args


def parse_size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"camera size must look like 640x480, got {text!r}") from None
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise argparse.ArgumentTypeError(f"camera size {width}x{height} out of range 16..4096")
    return width, height


def build_parser() -> argparse.ArgumentParser:
    defaults = LinkSettings()
    parser = argparse.ArgumentParser(prog="era-sim", description="Headless MuJoCo sim of the ERA arm on Zenoh.")
    link = parser.add_argument_group("latency link")
    link.add_argument("--up-delay", type=float, default=defaults.up_delay_s, help="uplink delay, s (default 2.5)")
    link.add_argument("--down-delay", type=float, default=defaults.down_delay_s, help="downlink delay, s (default 2.5)")
    link.add_argument("--jitter", type=float, default=defaults.jitter_s, help="extra random delay up to this, s")
    link.add_argument("--loss", type=float, default=defaults.loss, help="fraction of messages dropped, 0..1")
    sim = parser.add_argument_group("simulation")
    sim.add_argument("--speed", type=float, default=1.0, help="sim time per wall time (default 1: real time)")
    sim.add_argument("--state-rate", type=float, default=50.0, help="joint state rate, Hz (default 50)")
    sim.add_argument("--camera-fps", type=float, default=15.0, help="frames per second per camera (default 15)")
    sim.add_argument("--camera-size", type=parse_size, default=(640, 480), help="WIDTHxHEIGHT (default 640x480)")
    sim.add_argument("--no-cameras", action="store_true", help="do not render the cameras")
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_zenoh_arguments(parser, default_listen=[DEFAULT_ENDPOINT])
    return parser


def config_from_args(args: argparse.Namespace):
    from sim_server.server import ServerConfig

    return ServerConfig(
        link=LinkSettings(args.up_delay, args.down_delay, args.jitter, args.loss),
        speed=args.speed,
        state_rate_hz=args.state_rate,
        camera_fps=args.camera_fps,
        camera_width=args.camera_size[0],
        camera_height=args.camera_size[1],
        cameras=not args.no_cameras,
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
    server.start()
    server.serve_in_thread()
    try:
        yield server
    finally:
        logging.getLogger("era.sim").info("shutting down")
        server.stop()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.log_level)
    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"era-sim: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    install_signal_handlers(stop)
    with serving(config, on_fatal=stop.set) as server:
        stop.wait()
    freeze_heap_for_exit()
    return 1 if server.fatal_error else 0


if __name__ == "__main__":
    sys.exit(main())
