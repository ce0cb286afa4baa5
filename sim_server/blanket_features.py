"""What lies along a cut line that the ground does not know: taped seams and hidden hard points.

Set onboard by configuration (``era-sim --blanket-feature``, repeatable), like ``--joint-offset``: a
fact of the space segment that ``P/sim/info`` does not report, so the ground learns of a feature only
through what the wrist sensor feels. Positions are *blanket coordinates*: metres from the blanket's
centre along its ``u`` and ``v`` axes (``P/sim/info`` ``blanket``; ``era_common.model.Blanket``).

A feature makes the blanket tougher where it lies: ``toughness(features, material, u, v)`` is the factor
on every component of the cutting force there (``sim_server.cutting_force``), 1 on plain blanket.

* ``seam,U1,V1,U2,V2,WIDTH``: a taped seam, the segment (U1, V1) -> (U2, V2) and WIDTH across it
  (the tape): within ``WIDTH / 2`` of the segment the factor is ``BlanketMaterial.seam_factor``.
* ``hard_point,U,V,RADIUS``: a fastener or a harness under the blanket, not to be cut: within RADIUS of
  (U, V) the factor climbs as a dome, ``1 + (peak - 1) (1 - r² / RADIUS²)``, from 1 at the edge (no
  step: the blade rides onto it) to ``BlanketMaterial.hard_point_peak_factor`` at the centre, at a
  slope of ``2 (peak - 1) / RADIUS`` where it begins: steep.

Features add: where two overlap, their extra toughness is summed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from era_common.model import Blanket

#: The flag, as errors name it.
FLAG = "--blanket-feature"
#: The largest RADIUS of a hard point and WIDTH of a seam (m): a fastener, a harness or a strip of
#: tape is millimetres to centimetres; a decimetre is a region, not a feature. Chosen here.
MAX_FEATURE_SIZE_M = 0.1


@dataclass(frozen=True)
class HardPoint:
    """A fastener or harness under the blanket: centre (m, blanket coordinates) and radius (m)."""

    u_m: float
    v_m: float
    radius_m: float

    kind = "hard_point"

    def extra_toughness(self, u_m: float, v_m: float, seam_factor: float, peak_factor: float) -> float:
        """The factor this feature adds at (u, v) (0 outside its radius)."""
        du, dv = u_m - self.u_m, v_m - self.v_m
        r2, radius2 = du * du + dv * dv, self.radius_m * self.radius_m
        return 0.0 if r2 >= radius2 else (peak_factor - 1.0) * (1.0 - r2 / radius2)


@dataclass(frozen=True)
class Seam:
    """A taped seam: the segment (u1, v1) -> (u2, v2) (m, blanket coordinates) and its width (m)."""

    u1_m: float
    v1_m: float
    u2_m: float
    v2_m: float
    width_m: float

    kind = "seam"

    def distance_m(self, u_m: float, v_m: float) -> float:
        """Distance (m) in the blanket plane from (u, v) to the seam's centre line (the segment)."""
        du, dv = self.u2_m - self.u1_m, self.v2_m - self.v1_m
        pu, pv = u_m - self.u1_m, v_m - self.v1_m
        s = min(1.0, max(0.0, (pu * du + pv * dv) / (du * du + dv * dv)))
        return math.hypot(pu - s * du, pv - s * dv)

    def extra_toughness(self, u_m: float, v_m: float, seam_factor: float, peak_factor: float) -> float:
        return seam_factor - 1.0 if self.distance_m(u_m, v_m) <= self.width_m / 2 else 0.0


BlanketFeature = HardPoint | Seam

#: kind -> (class, the flag's argument names after the kind).
KINDS: dict[str, tuple[type, tuple[str, ...]]] = {
    "hard_point": (HardPoint, ("U", "V", "RADIUS")),
    "seam": (Seam, ("U1", "V1", "U2", "V2", "WIDTH")),
}


def toughness(features: Sequence[BlanketFeature], u_m: float, v_m: float, seam_factor: float, peak_factor: float):
    """The factor on the cutting force at blanket coordinates (u, v) (m): 1 plus every feature's extra."""
    factor = 1.0
    for feature in features:
        factor += feature.extra_toughness(u_m, v_m, seam_factor, peak_factor)
    return factor


def usage() -> str:
    return "; ".join(f"{kind},{','.join(names)}" for kind, (_cls, names) in KINDS.items())


def parse_feature(text: str) -> BlanketFeature:
    """One ``--blanket-feature`` value (``hard_point,U,V,RADIUS`` or ``seam,U1,V1,U2,V2,WIDTH``, m) as a
    feature; ValueError naming the flag, what is wrong and the value. Not checked against a blanket
    here (``check_on``)."""
    kind, *fields = [part.strip() for part in text.split(",")]
    if kind not in KINDS:
        raise ValueError(f"{FLAG}: unknown kind {kind!r} in {text!r} (one of: {usage()})")
    cls, names = KINDS[kind]
    if len(fields) != len(names):
        raise ValueError(
            f"{FLAG}: {kind} takes {','.join(names)} ({len(names)} numbers, m), got {len(fields)} in {text!r}"
        )
    values = []
    for name, field in zip(names, fields, strict=True):
        try:
            value = float(field)
        except ValueError:
            raise ValueError(f"{FLAG}: {name} must be a number of m, got {field!r} in {text!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"{FLAG}: {name} must be a finite number of m, got {field!r} in {text!r}")
        values.append(value)
    size_name, size_m = names[-1], values[-1]
    if not 0.0 < size_m <= MAX_FEATURE_SIZE_M:
        raise ValueError(
            f"{FLAG}: {size_name} must be within 0..{MAX_FEATURE_SIZE_M:g} m (> 0), got {size_m:g} in {text!r}"
        )
    if kind == "seam" and values[:2] == values[2:4]:
        raise ValueError(f"{FLAG}: a seam's two ends must differ, got ({values[0]:g}, {values[1]:g}) twice in {text!r}")
    return cls(*values)


def check_on(feature: BlanketFeature, blanket: Blanket) -> None:
    """ValueError naming the flag when a feature's point (a hard point's centre, a seam's ends) is
    outside the blanket's outline."""
    points = [(feature.u_m, feature.v_m)] if isinstance(feature, HardPoint) else [
        (feature.u1_m, feature.v1_m),
        (feature.u2_m, feature.v2_m),
    ]  # fmt: skip
    for u_m, v_m in points:
        if not blanket.in_outline(u_m, v_m):
            half_u, half_v = blanket.size[0] / 2, blanket.size[1] / 2
            raise ValueError(
                f"{FLAG}: {feature.kind} point ({u_m:g}, {v_m:g}) m is outside the blanket "
                f"(|u| <= {half_u:g} m, |v| <= {half_v:g} m)"
            )


def features_from_flags(texts: Iterable[str], blanket: Blanket) -> tuple[BlanketFeature, ...]:
    """Every ``--blanket-feature`` value parsed and checked on ``blanket``; ValueError naming the flag."""
    features = tuple(parse_feature(text) for text in texts)
    for feature in features:
        check_on(feature, blanket)
    return features


def describe(feature: BlanketFeature) -> str:
    """The feature as its flag's value (the log line at start-up)."""
    if isinstance(feature, HardPoint):
        return f"hard_point,{feature.u_m:g},{feature.v_m:g},{feature.radius_m:g}"
    return f"seam,{feature.u1_m:g},{feature.v1_m:g},{feature.u2_m:g},{feature.v2_m:g},{feature.width_m:g}"
