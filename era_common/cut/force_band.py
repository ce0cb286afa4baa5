"""The cut's expected cutting force and the band the measured force must stay in.

While the blade cuts, the force the blanket puts on it in the blanket plane, ``|f|`` (N), follows a
model with two parameters, fitted on the cut itself by recursive least squares over its first
centimetres (after the Johns Hopkins work on parameter estimation and anomaly detection while
cutting insulation):

    |f| = theta_c s(v) + theta_v v s(v),    s(v) = v / sqrt(v^2 + eps^2)

* ``v``: the blade tip's speed along the line (m/s); ``s(v)`` is 0 at rest and 1 above a few
  ``eps``: the resistance of a film is independent of speed once it moves (the layers' cutting
  resistance and the flanks' friction at rest, ``theta_c``, N), plus the friction that grows with
  speed (``theta_v``, N·s/m).
* The fit starts from the nominal blanket's parameters (``prior``, from the onboard model of the
  blanket at the plan's depth and disc yaw) with a 100 % uncertainty, so the first samples already
  give a sensible estimate, and the cut's speed ramp (the line starts from rest) separates the two
  parameters.

Then every sample is checked against the band around the expectation ``e = theta . phi(v)``:

    low  = e (1 - rel_low)  - k sigma,       high = e (1 + rel_high) + k sigma

``sigma`` is the residual's spread over the learning window (never below the sensor's noise). A
force ``persist`` samples in a row above ``high`` is an anomaly ``force_high`` (a hard point, a
seam much tougher than expected), below ``low`` ``force_low`` (the blade leaving the material).
While it learns, a force outside ``prior_low``..``prior_high`` times the nominal expectation (plus
``k sigma``) is an anomaly too, so a hard point at the very start of a line is not learnt as normal.

``accept(anomaly)`` after the ground answers a hold with *resume*: above the band, the force held
at (times ``resume_headroom``) becomes the band's new top, so a seam the operator knows is cut
through while a hard point, whose force keeps climbing, holds again; below it, the low side is off
for the rest of the line.

Pure arithmetic on floats (no MuJoCo, no NumPy): one ``update`` per physics tick costs a few µs.
Units: N, m, m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

AnomalyReason = Literal["force_high", "force_low"]


@dataclass(frozen=True)
class ForceBandSettings:
    """The detector's tuning (chosen here; ``benchmarks/README.md`` measures it on seeded lines).

    * ``learn_m = 0.02``: the first 2 cm of the line fit the model (0.2 s at 0.1 m/s, 4 s at 5 mm/s).
    * ``rel_high = 1.0``: a force twice the expectation is not this blanket: a seam (2.5 times the
      plain blanket) or a hard point (up to 50 times) is; the plain blanket's own variation along a
      line (depth, yaw) is a few per cent.
    * ``rel_low = 0.75``: under a quarter of the expectation the blade is no longer cutting.
    * ``k_sigma = 6``: six standard deviations of the residual on top: with two samples in a row
      needed, a false hold on Gaussian noise is about once in 10^17 samples.
    * ``persist = 2`` samples (4 ms at the 2 ms tick): a single spike does not hold the arm.
    * ``prior_low = 0.25``, ``prior_high = 4``: while learning, the force may differ from the
      nominal blanket by a factor of 4 either way before it is an anomaly.
    * ``resume_headroom = 1.5``: after a resume, 50 % above the force held at.
    """

    learn_m: float = 0.02
    rel_high: float = 1.0
    rel_low: float = 0.75
    k_sigma: float = 6.0
    persist: int = 2
    prior_low: float = 0.25
    prior_high: float = 4.0
    resume_headroom: float = 1.5

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"'{f.name}' must be a finite number >= 0, got {value!r}")
        if not 0 <= self.rel_low <= 1 or self.persist < 1 or self.prior_low > 1 or self.prior_high < 1:
            raise ValueError("need 0 <= rel_low <= 1, persist >= 1, prior_low <= 1 <= prior_high")


@dataclass(frozen=True)
class ForceAnomaly:
    """The measured force left its band: why, the force (N), the band then (N) and where (m along the line)."""

    reason: AnomalyReason
    force_n: float
    expected_n: float
    low_n: float
    high_n: float
    along_m: float
    learning: bool

    def describe(self) -> str:
        """One sentence for the hold's message."""
        what = "above" if self.reason == "force_high" else "below"
        bound = self.high_n if self.reason == "force_high" else self.low_n
        cause = (
            "a hard point or a seam much tougher than this blanket"
            if self.reason == "force_high"
            else "the blade may have left the material"
        )
        return (
            f"cutting force {self.force_n:.2f} N {what} its band ({bound:.2f} N; {self.expected_n:.2f} N expected) "
            f"at {self.along_m * 1e3:.0f} mm along the line: {cause}"
        )


class ForceBand:
    """The recursive least-squares fit of the cutting force and its band, for one cut.

    Args:
        prior: the nominal parameters ``(theta_c N, theta_v N·s/m)``.
        eps_mps: the speed scale of ``s(v)`` (m/s, > 0).
        sigma_n: the measured force's noise (N, the floor of the residual's spread).
        settings: the tuning.
    """

    def __init__(self, prior: tuple[float, float], eps_mps: float, sigma_n: float, settings: ForceBandSettings):
        if eps_mps <= 0 or sigma_n < 0:
            raise ValueError("eps_mps must be > 0 and sigma_n >= 0")
        self.settings = settings
        self.prior = (float(prior[0]), float(prior[1]))
        self.theta = list(self.prior)
        self._eps2 = eps_mps * eps_mps
        self._sigma_floor = float(sigma_n)
        # Covariance: 100 % of each nominal parameter (and at least 0.1 N, 1 N·s/m), over the noise variance.
        r = max(sigma_n, 1e-3) ** 2
        self._r = r
        self._p = [[max(abs(self.prior[0]), 0.1) ** 2, 0.0], [0.0, max(abs(self.prior[1]), 1.0) ** 2]]
        self._residual_ss = 0.0
        self._residual_n = 0
        self._out = 0
        self._high_accepted_n: float | None = None
        self._low_off = False
        self.sigma_n = self._sigma_floor
        self.learning = True
        #: The last sample's expectation and band (N), for telemetry.
        self.expected_n = 0.0
        self.low_n = 0.0
        self.high_n = 0.0

    def _phi(self, v_mps: float) -> tuple[float, float]:
        v_mps = abs(v_mps)  # the force's magnitude: the same whichever way the tip moves
        s = v_mps / math.sqrt(v_mps * v_mps + self._eps2)
        return s, v_mps * s

    def expectation_n(self, v_mps: float, theta=None) -> float:
        a, b = self._phi(v_mps)
        c, d = self.theta if theta is None else theta
        return c * a + d * b

    def band_n(self, v_mps: float) -> tuple[float, float, float]:
        """(expected, low, high) at ``v_mps`` (N): the learning band while it learns."""
        s, k = self.settings, self.settings.k_sigma * self.sigma_n
        if self.learning:
            e = self.expectation_n(v_mps, self.prior)
            return e, e * s.prior_low - k, e * s.prior_high + k
        e = self.expectation_n(v_mps)
        high = e * (1 + s.rel_high) + k
        if self._high_accepted_n is not None:
            high = max(high, self._high_accepted_n)
        low = -math.inf if self._low_off else e * (1 - s.rel_low) - k
        return e, low, high

    def update(self, along_m: float, v_mps: float, force_n: float) -> ForceAnomaly | None:
        """One sample: ``along_m`` (m from the line's start), ``v_mps`` (the tip's speed along it) and the
        measured force in the blanket plane (N). Returns the anomaly once the force has been out of its
        band ``persist`` samples in a row, else None (and learns while ``along_m < learn_m``)."""
        expected, low, high = self.band_n(v_mps)
        self.expected_n, self.low_n, self.high_n = expected, low, high
        if force_n > high or force_n < low:
            self._out += 1
            if self._out >= self.settings.persist:
                self._out = 0
                reason: AnomalyReason = "force_high" if force_n > high else "force_low"
                return ForceAnomaly(reason, force_n, expected, low, high, along_m, self.learning)
            return None
        self._out = 0
        if self.learning:
            self._learn(v_mps, force_n)
            if along_m >= self.settings.learn_m:
                self.learning = False
                if self._residual_n:
                    self.sigma_n = max(self._sigma_floor, math.sqrt(self._residual_ss / self._residual_n))
        return None

    def _learn(self, v_mps: float, force_n: float) -> None:
        """One recursive least-squares step (no forgetting: the blanket is one material along the window)."""
        a, b = self._phi(v_mps)
        (p00, p01), (p10, p11) = self._p
        pa, pb = p00 * a + p01 * b, p10 * a + p11 * b  # P phi
        denominator = self._r + a * pa + b * pb
        ka, kb = pa / denominator, pb / denominator  # the gain
        residual = force_n - (self.theta[0] * a + self.theta[1] * b)
        self.theta[0] += ka * residual
        self.theta[1] += kb * residual
        self._p = [[p00 - ka * pa, p01 - ka * pb], [p10 - kb * pa, p11 - kb * pb]]
        if a > 0.5:  # the spread of what the model does not explain, once the blade moves
            after = force_n - (self.theta[0] * a + self.theta[1] * b)
            self._residual_ss += after * after
            self._residual_n += 1

    def accept(self, anomaly: ForceAnomaly) -> None:
        """The ground resumed the cut held for ``anomaly``: widen the band as the module docstring says."""
        if anomaly.reason == "force_high":
            self._high_accepted_n = anomaly.force_n * self.settings.resume_headroom
        else:
            self._low_off = True
        if self.learning:  # a hold while learning: what was learnt so far stands
            self.learning = False
