"""Random cut lines on the blanket, for the cut tests and the cut benchmark (``benchmarks/bench_cut.py``)."""

from __future__ import annotations

import numpy as np

from era_common.model import Blanket


def random_line(
    blanket: Blanket,
    rng: np.random.Generator,
    min_length_m: float = 0.2,
    max_length_m: float = 0.8,
    edge_margin_m: float = 0.01,
) -> tuple[np.ndarray, np.ndarray]:
    """A random straight cut line (start, end: world, m) on the blanket's mid-plane, for tests and benchmarks.

    The length is uniform in [min, max]; then start and direction are uniform among those that keep
    both ends ``edge_margin_m`` inside the outline.
    """
    half = np.array(blanket.size) / 2 - edge_margin_m
    while True:
        length_m = rng.uniform(min_length_m, max_length_m)
        for _ in range(200):
            uv0 = rng.uniform(-half, half)
            angle = rng.uniform(0, 2 * np.pi)
            uv1 = uv0 + length_m * np.array([np.cos(angle), np.sin(angle)])
            if np.all(np.abs(uv1) <= half):
                return blanket.from_plane(np.append(uv0, 0.0)), blanket.from_plane(np.append(uv1, 0.0))
