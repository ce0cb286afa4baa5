"""``era-teleop``: the sim server and the console together on one machine (the README's main job).

Both run in this process on an embedded Zenoh peer on loopback: the sim listens on
``tcp/127.0.0.1:7447`` and the console connects to it, exactly as two machines would.
"""

from __future__ import annotations

import argparse
import sys
import threading

from console.cli import add_web_arguments, serve_console
from sim_server.cli import build_parser as build_sim_parser
from sim_server.cli import config_from_args, configure_logging, install_signal_handlers, serving
from sim_server.zenoh_session import ZenohOptions


def build_parser() -> argparse.ArgumentParser:
    parser = build_sim_parser()
    parser.prog = "era-teleop"
    parser.description = "Sim server + web console on one machine (loopback Zenoh, 2.5 s + 2.5 s link)."
    add_web_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.log_level)
    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"era-teleop: {exc}", file=sys.stderr)
        return 2
    from console.client import TeleopClient

    stop = threading.Event()
    install_signal_handlers(stop)
    ground = ZenohOptions(mode="peer", connect=config.zenoh.listen or config.zenoh.connect)
    with serving(config) as sim, TeleopClient(ground, prefix=config.prefix) as client:
        serve_console(client, args, stop, "era-teleop ready: open {url}  (Ctrl-C to stop)", scene_model=sim.scene)
    return 0


if __name__ == "__main__":
    sys.exit(main())
