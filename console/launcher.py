"""``era-teleop``: the sim server and the console together on one machine (the README's main job).

Both run in this process on one embedded Zenoh session: by default a peer listening on
``tcp/127.0.0.1:7447``, or whatever ``--zenoh-config`` and the Zenoh flags make it. The console's
client uses the sim's session, so it sees the sim however that session is configured, and other
programs (scripts, more consoles) connect to it as to ``era-sim``. The console still goes through
the latency link like any ground program: the link is onboard, not in Zenoh.
"""

from __future__ import annotations

import argparse
import sys
import threading

from console.cli import add_web_arguments, serve_console
from era_common.cli import configure_logging, freeze_heap_for_exit, install_signal_handlers
from sim_server.cli import build_parser as build_sim_parser
from sim_server.cli import config_from_args, serving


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
    with serving(config, on_fatal=stop.set) as sim, TeleopClient(session=sim.session, prefix=config.prefix) as client:
        serve_console(client, args, stop, "era-teleop ready: open {url}  (Ctrl-C to stop)", scene_model=sim.scene)
    freeze_heap_for_exit()
    return 1 if sim.fatal_error else 0


if __name__ == "__main__":
    sys.exit(main())
