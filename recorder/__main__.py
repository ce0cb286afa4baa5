"""``python -m recorder record|replay|foxglove ...``: the programs ``era-record``, ``era-replay``, ``era-foxglove``."""

from __future__ import annotations

import sys

from recorder.cli import foxglove_main, record_main, replay_main

PROGRAMS = {"record": record_main, "replay": replay_main, "foxglove": foxglove_main}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in PROGRAMS:
        print(
            f"usage: python -m recorder {{{','.join(PROGRAMS)}}} ARGS (or era-record, era-replay, era-foxglove)",
            file=sys.stderr,
        )
        return 2
    return PROGRAMS[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
