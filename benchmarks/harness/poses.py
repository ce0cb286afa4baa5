"""The moving arm the renderer benchmarks render: the same poses in ``bench_render.py`` and
``bench_renderer_memory.py``.

``arm_path`` is each joint on a sine around ``Q_NEAR`` (rad): the blade 10 cm above the blanket, where
the tool camera sees the blanket and the hull and the base camera the servicer and black space.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

#: A pose with the blade 10 cm above the blanket (rad; ``tests/test_prediction.py``'s ``Q_NEAR``).
Q_NEAR = (-1.40240531, 0.60209293, -0.74085034, -1.4545498, 0.72059109, 0.13856788)
#: The path: each joint on a sine of this amplitude around ``Q_NEAR`` (rad), a period of
#: ``PERIOD_FRAMES`` frames, the joints' phases 1.1 rad apart.
AMPLITUDE_RAD = 0.12
PERIOD_FRAMES = 200


def arm_path(n: int, start: int = 0) -> Iterator[np.ndarray]:
    """The joint angles (rad, 6) of frames ``start`` .. ``start + n - 1`` of the path."""
    q0 = np.array(Q_NEAR)
    phases = np.arange(6) * 1.1
    for k in range(start, start + n):
        yield q0 + AMPLITUDE_RAD * np.sin(2 * math.pi * k / PERIOD_FRAMES + phases)
