"""``era-console``: the operator's web console, connecting to a sim server over Zenoh."""

from __future__ import annotations

import argparse
import sys
import threading

from era_common.cli import configure_logging, freeze_heap_for_exit, install_signal_handlers
from era_common.zenoh_session import DEFAULT_ENDPOINT, add_zenoh_arguments, options_from_args


def add_web_arguments(parser: argparse.ArgumentParser) -> None:
    web = parser.add_argument_group("web console")
    web.add_argument(
        "--host",
        default="127.0.0.1",
        help="address viser serves on (default 127.0.0.1; viser has no login: see README)",
    )
    web.add_argument("--port", type=int, default=8080, help="web port (default 8080)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="era-console", description="Web console for the ERA arm (viser).")
    add_web_arguments(parser)
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_zenoh_arguments(parser, default_connect=[DEFAULT_ENDPOINT])
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.log_level)
    from console.client import TeleopClient

    stop = threading.Event()
    install_signal_handlers(stop)
    with TeleopClient(options_from_args(args), prefix=args.prefix) as client:
        serve_console(client, args, stop, "era-console ready at {url}")
    freeze_heap_for_exit()
    return 0


def serve_console(client, args: argparse.Namespace, stop: threading.Event, ready: str, scene_model=None) -> None:
    """Run the web console for ``client`` on ``args.host``/``args.port`` until ``stop`` is set.

    ``ready`` is printed once it serves, with ``{url}`` filled in.
    """
    from console.app import ConsoleApp

    app = ConsoleApp(client, host=args.host, port=args.port, scene_model=scene_model)
    print(ready.format(url=app.url), flush=True)
    try:
        stop.wait()
    finally:
        app.close()


if __name__ == "__main__":
    sys.exit(main())
