"""``era-teleop``: the sim server and the console together on one machine (the README's main job).

Both run in this process on an embedded Zenoh peer on loopback: the sim listens on
``tcp/127.0.0.1:7447`` and the console connects to it, exactly as two machines would.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading

from console.cli import add_web_arguments
from sim_server.cli import build_parser as build_sim_parser
from sim_server.cli import config_from_args, install_signal_handlers
from sim_server.zenoh_session import ZenohOptions


def build_parser() -> argparse.ArgumentParser:
    parser = build_sim_parser()
    parser.prog = "era-teleop"
    parser.description = "Sim server + web console on one machine (loopback Zenoh, 2.5 s + 2.5 s link)."
    add_web_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"era-teleop: {exc}", file=sys.stderr)
        return 2
    from console.app import ConsoleApp
    from console.client import TeleopClient
    from sim_server.server import SimServer

    stop = threading.Event()
    install_signal_handlers(stop)
    sim = SimServer(config)
    sim.start()
    sim.serve_in_thread()
    ground = ZenohOptions(mode="peer", connect=config.zenoh.listen or config.zenoh.connect)
    try:
        with TeleopClient(ground, prefix=config.prefix) as client:
            app = ConsoleApp(client, host=args.host, port=args.port, scene_model=sim.scene)
            print(f"era-teleop ready: open {app.url}  (Ctrl-C to stop)", flush=True)
            try:
                stop.wait()
            finally:
                logging.getLogger("era.console").info("shutting down")
                app.close()
    finally:
        sim.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
