"""The wrist force/torque sensor's settings: rate, noise and the onboard limit, in one place.

The sim server applies them (``sim_server.wrist_sensor``, ``sim_server.safety``); ``P/sim/info``
reports them (``era_common.wire.control.WrenchInfo``, whose schema bounds are the ranges below); the
CLI flags (``add_wrench_arguments``) and their one-line errors are built from the fields here (each
carries its flag, help, unit and range).

Defaults and why:

* rate 100 Hz (issue 23): ``P/tm/wrench``, through the link like all telemetry.
* noise σ 0.02 N per force axis and 0.001 N·m per torque axis, white Gaussian, seeded: the
  resolution class of a small 6-axis wrist sensor rated for tens of newtons (ATI's Mini40/Mini45
  family quotes 1/100..1/16 N and 1/8000..1/752 N·m), fine enough to see one Kapton layer tear
  (about 0.07 N) and the cutter's 0.048 N weight at 2.5 m/s². MuJoCo stores a sensor ``noise`` but
  does not apply it; ours is added onboard before anything reads the sensor.
* limit 40 N and 8 N·m (issue 23's): on the *measured* wrench (norms of the force and the torque
  in the sensor frame, noise, the tool's weight and inertial load included). 40 N is 2.5 times the
  top of Kapton's initial tear (7.2–16.3 N) and far above the blanket's propagating cut; 8 N·m is
  what 31 N across the blade at the tip (0.260 m from the sensor) makes.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field, fields

#: The ranges (inclusive) the settings are checked against, and the wire's schema states.
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 500.0  # at most one sample per 2 ms physics tick
MAX_NOISE_FORCE_N = 10.0
MAX_NOISE_TORQUE_NM = 1.0
MIN_LIMIT_FORCE_N, MAX_LIMIT_FORCE_N = 1.0, 1000.0  # above the cutter's weight; a 1 kN arm is another arm
MIN_LIMIT_TORQUE_NM, MAX_LIMIT_TORQUE_NM = 0.1, 200.0


def _meta(flag: str, help: str, unit: str, minimum: float, maximum: float) -> dict:
    return {"flag": flag, "help": help, "unit": unit, "minimum": minimum, "maximum": maximum}


@dataclass(frozen=True)
class WrenchSettings:
    """The wrist sensor's rate (Hz), noise σ (N, N·m) and onboard limit (N, N·m); checked when made.

    A ``ValueError`` names the field (``'rate_hz' must be within 1..500 Hz, got 0``);
    ``wrench_from_args`` turns that into the flag the user typed.
    """

    rate_hz: float = field(
        default=100.0, metadata=_meta("--wrench-rate", "P/tm/wrench rate", "Hz", MIN_RATE_HZ, MAX_RATE_HZ)
    )
    noise_force_n: float = field(
        default=0.02, metadata=_meta("--wrench-noise-force", "noise σ per force axis", "N", 0.0, MAX_NOISE_FORCE_N)
    )
    noise_torque_nm: float = field(
        default=0.001,
        metadata=_meta("--wrench-noise-torque", "noise σ per torque axis", "N·m", 0.0, MAX_NOISE_TORQUE_NM),
    )
    limit_force_n: float = field(
        default=40.0,
        metadata=_meta(
            "--wrench-limit-force", "safety stop over this force", "N", MIN_LIMIT_FORCE_N, MAX_LIMIT_FORCE_N
        ),
    )
    limit_torque_nm: float = field(
        default=8.0,
        metadata=_meta(
            "--wrench-limit-torque", "safety stop over this torque", "N·m", MIN_LIMIT_TORQUE_NM, MAX_LIMIT_TORQUE_NM
        ),
    )

    def __post_init__(self):
        for f in fields(self):
            value, m = getattr(self, f.name), f.metadata
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not (number and m["minimum"] <= value <= m["maximum"]):  # NaN is never within
                shown = f"{value:.4g}" if number else repr(value)
                raise ValueError(
                    f"'{f.name}' must be within {m['minimum']:g}..{m['maximum']:g} {m['unit']}, got {shown}"
                )

    def to_json(self) -> dict:
        return asdict(self)


def add_wrench_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``wrist force/torque sensor`` flags (``--wrench-rate`` ...) to a program's parser.

    They are taken as text, so a value that is no number is the same one line naming the flag."""
    group = parser.add_argument_group("wrist force/torque sensor")
    for f in fields(WrenchSettings):
        m = f.metadata
        group.add_argument(
            m["flag"],
            dest=f.name,
            metavar=m["unit"].replace("·", "").upper(),
            default=str(f.default),
            help=f"{m['help']}, {m['minimum']:g}..{m['maximum']:g} {m['unit']} (default {f.default:g})",
        )


def wrench_from_args(args: argparse.Namespace) -> WrenchSettings:
    """The ``WrenchSettings`` of parsed ``add_wrench_arguments`` flags; ValueError naming the flag."""
    values = {}
    for f in fields(WrenchSettings):
        text = getattr(args, f.name)
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{f.metadata['flag']} must be a number of {f.metadata['unit']}, got {text!r}") from None
        values[f.name] = value  # NaN and infinity are refused by the range check
    try:
        return WrenchSettings(**values)
    except ValueError as exc:
        message = str(exc)
        for f in fields(WrenchSettings):
            message = message.replace(f"'{f.name}'", f.metadata["flag"])
        raise ValueError(message) from None
