"""One helper that every program uses to build its Zenoh session from the same CLI flags.

Flags (as in zenoh-python's examples): ``--mode``, ``--connect``, ``--listen``, ``--zenoh-config``.
Defaults keep everything on loopback: multicast scouting is off and endpoints are explicit.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from typing import Literal

import zenoh

ZenohMode = Literal["peer", "client", "router"]
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: Zenoh's ``connect/retry``: first retry after 0.25 s, backing off to at most 1 s.
RECONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}


@dataclass
class ZenohOptions:
    """How to open a Zenoh session.

    Attributes:
        mode: ``peer``, ``client`` or ``router``; ``None`` means the config file's, else ``peer``.
        connect: endpoints to connect to (e.g. ``tcp/127.0.0.1:7447``).
        listen: endpoints to listen on.
        config_file: a Zenoh JSON5 config file, applied first; the other fields override it
            only when they are set.
        shared_memory: keep Zenoh's same-host shared-memory transport on (``None``: Zenoh's default).
    """

    mode: ZenohMode | None = None
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    config_file: str | None = None
    shared_memory: bool | None = None

    def to_config(self) -> zenoh.Config:
        config = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        if self.mode is not None or not self.config_file:
            config.insert_json5("mode", json.dumps(self.mode or "peer"))
        if self.connect:
            config.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.listen:
            config.insert_json5("listen/endpoints", json.dumps(self.listen))
        if not self.config_file:
            config.insert_json5("scouting/multicast/enabled", "false")
            # Reconnect to a peer or router that went away within a second, not Zenoh's default
            # backoff to 4 s: a console waiting for a restarting sim shows it live that much sooner.
            config.insert_json5("connect/retry", json.dumps(RECONNECT_RETRY))
            if not self.listen and self.mode != "client":
                # A peer that only connects still listens on an ephemeral loopback port, so peers that
                # learn of it (gossip) can reach it directly: peers do not forward for each other.
                config.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
        if self.shared_memory is not None:
            config.insert_json5("transport/shared_memory/enabled", json.dumps(self.shared_memory))
        return config

    def open(self) -> zenoh.Session:
        """Open the session (use it as a context manager so it is closed)."""
        return zenoh.open(self.to_config())


def add_zenoh_arguments(
    parser: argparse.ArgumentParser,
    *,
    default_listen: list[str] | None = None,
    default_connect: list[str] | None = None,
) -> None:
    """Add ``--mode --connect --listen --zenoh-config --prefix`` to a parser."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--mode", choices=["peer", "client", "router"], default=None, help="Zenoh session mode (default: peer)"
    )
    group.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default: {default_connect or 'none'})",
    )
    group.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default: {default_listen or 'none'})",
    )
    group.add_argument("--zenoh-config", default=None, metavar="FILE", help="Zenoh JSON5 config file")
    group.add_argument("--prefix", default="era", help="key prefix P of every key (default: era)")
    parser.set_defaults(_default_listen=default_listen or [], _default_connect=default_connect or [])


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    """Build ``ZenohOptions`` from parsed ``add_zenoh_arguments`` flags.

    With ``--zenoh-config`` the defaults for listen/connect are not applied: the file decides.
    """
    use_defaults = args.zenoh_config is None
    listen = args.listen if args.listen is not None else (args._default_listen if use_defaults else [])
    connect = args.connect if args.connect is not None else (args._default_connect if use_defaults else [])
    return ZenohOptions(mode=args.mode, connect=connect, listen=listen, config_file=args.zenoh_config)
