"""The latency link's settings: names (the wire's, on ``P/sim/link``), defaults and ranges, in one place.

The sim server's link (``sim_server.link``) applies them; the wire validation, the CLI flags and
the console's fields read them from here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

#: Longest delay or jitter a link may be set to (s): an hour is beyond any Earth-orbit link.
MAX_DELAY_S = 3600.0


@dataclass
class LinkSettings:
    """Link parameters (s, fraction). Defaults: the seed's 5 s round trip (§2.4).

    The field names are the wire's (``P/sim/link``); the ranges checked here are the only ones.
    """

    up_delay_s: float = 2.5
    down_delay_s: float = 2.5
    jitter_s: float = 0.0
    loss: float = 0.0

    def __post_init__(self):
        for name in ("up_delay_s", "down_delay_s", "jitter_s"):
            value = getattr(self, name)
            if not 0 <= value <= MAX_DELAY_S:
                raise ValueError(f"'{name}' must be within 0..{MAX_DELAY_S:g} s, got {value:.4g}")
        if not 0 <= self.loss <= 1:
            raise ValueError(f"'loss' must be within 0..1, got {self.loss:.4g}")

    def to_json(self) -> dict:
        return asdict(self)
