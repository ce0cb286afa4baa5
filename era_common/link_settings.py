"""The latency link's settings: names (the wire's, on ``P/sim/link``), defaults and ranges, in one place.

The sim server's link (``sim_server.link``) applies them; the wire validation, the CLI flags
(``add_link_arguments``), the launcher's description and the console's fields read them from here
(each dataclass field carries its flag, label, help text, unit and upper bound: ``link_fields``).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field, fields

#: Longest delay or jitter a link may be set to (s): an hour is beyond any Earth-orbit link.
MAX_DELAY_S = 3600.0


def _meta(flag: str, label: str, help: str, unit: str, maximum: float) -> dict:
    return {"flag": flag, "label": label, "help": help, "unit": unit, "maximum": maximum}


@dataclass
class LinkSettings:
    """Link parameters (s, fraction). Defaults: the seed's 5 s round trip (§2.4).

    The field names are the wire's (``P/sim/link``); the ranges checked here are the only ones.
    """

    up_delay_s: float = field(default=2.5, metadata=_meta("--up-delay", "Up delay", "uplink delay", "s", MAX_DELAY_S))
    down_delay_s: float = field(
        default=2.5, metadata=_meta("--down-delay", "Down delay", "downlink delay", "s", MAX_DELAY_S)
    )
    jitter_s: float = field(
        default=0.0, metadata=_meta("--jitter", "Jitter", "extra random delay up to this", "s", MAX_DELAY_S)
    )
    loss: float = field(default=0.0, metadata=_meta("--loss", "Loss", "fraction of messages dropped", "", 1.0))

    def __post_init__(self):
        for f in link_fields():
            value = getattr(self, f.name)
            if not 0 <= value <= f.maximum:
                raise ValueError(f"'{f.name}' must be within 0..{f.maximum:g}{f.unit_suffix}, got {value:.4g}")

    def to_json(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        """The delays as people say them: ``"2.5 s + 2.5 s link"``."""
        return f"{self.up_delay_s:g} s + {self.down_delay_s:g} s link"


@dataclass(frozen=True)
class LinkField:
    """One ``LinkSettings`` field as the CLI and the console show it."""

    name: str  # the wire's, e.g. ``up_delay_s``
    flag: str  # e.g. ``--up-delay``
    label: str  # e.g. ``Up delay``
    help: str
    unit: str  # ``s``, or empty for a fraction
    default: float
    maximum: float

    @property
    def unit_suffix(self) -> str:
        return f" {self.unit}" if self.unit else ""

    @property
    def label_with_unit(self) -> str:
        """The console's field label, e.g. ``Up delay (s)``."""
        return f"{self.label} ({self.unit})" if self.unit else self.label


def link_fields() -> tuple[LinkField, ...]:
    """The ``LinkSettings`` fields, in order, with their metadata."""
    return tuple(LinkField(name=f.name, default=f.default, **f.metadata) for f in fields(LinkSettings))


def link_field(name: str) -> LinkField:
    """The ``LinkSettings`` field called ``name`` (``up_delay_s``, ...)."""
    for f in link_fields():
        if f.name == name:
            return f
    raise ValueError(f"no link field {name!r}; the fields are {[f.name for f in link_fields()]}")


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``latency link`` flags (``--up-delay`` ...) to a program's parser."""
    group = parser.add_argument_group("latency link")
    for f in link_fields():
        unit = f", {f.unit}" if f.unit else f", 0..{f.maximum:g}"
        metavar = f.flag.lstrip("-").replace("-", "_").upper()
        help = f"{f.help}{unit} (default {f.default:g})"
        group.add_argument(f.flag, dest=f.name, metavar=metavar, type=float, default=f.default, help=help)


def link_from_args(args: argparse.Namespace) -> LinkSettings:
    """The ``LinkSettings`` of parsed ``add_link_arguments`` flags (checked: may raise ValueError,
    whose message names the flags the user typed, not the fields)."""
    try:
        return LinkSettings(**{f.name: getattr(args, f.name) for f in link_fields()})
    except ValueError as exc:
        message = str(exc)
        for f in link_fields():
            message = message.replace(f"'{f.name}'", f.flag)
        raise ValueError(message) from None
