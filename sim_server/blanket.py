"""The cuts made in the MLI blanket: the blade-tip path through the blanket material, as polylines.

The cut model is geometric (the blade does not touch the blanket in MuJoCo): wherever the blade
tip is inside the blanket material (``Blanket.inside_material``: ``|n| <= thickness / 2`` about the
mid-plane and inside the outline) the blanket counts as cut. ``BlanketCuts.update`` is called every
physics tick from the simulation thread; readers (camera renderer, telemetry) call ``polylines`` /
``to_json`` from other threads.

Frame: the blanket's own, as **rest coordinates** (``era_common.client``): the tip is recorded where it is
on the blanket (``ArmSimulation.tip_in_blanket``), as the world coordinates that point has with the client
satellite at rest, the frame of ``P/sim/info``'s ``blanket``. With the client at rest they are the world
frame, as before the client moved; a cut stays where it was made on the blanket as the client moves.
Metres.
"""

from __future__ import annotations

import threading

import numpy as np

from era_common.model import Blanket

#: Minimum spacing (m) of the points kept in a cut polyline.
DEFAULT_MIN_SPACING_M = 0.002


class BlanketCuts:
    """Records the blade-tip path inside the blanket material as polylines in rest coordinates.

    A polyline starts when the tip enters the material and ends when it leaves; inside, a point
    is kept when it is at least ``min_spacing_m`` from the last kept one, and the last point
    inside is always kept, so a polyline ends where the tip left. A tip that enters and leaves
    without moving sideways leaves a one-point polyline (a puncture).

    Args:
        blanket: the blanket geometry (``SceneModel.blanket``); ``thickness`` is the full thickness.
        min_spacing_m: decimation distance (m).
    """

    def __init__(self, blanket: Blanket, min_spacing_m: float = DEFAULT_MIN_SPACING_M):
        self.blanket = blanket
        self.min_spacing_m = float(min_spacing_m)
        self._lock = threading.Lock()
        self._done: list[np.ndarray] = []
        self._current: list[np.ndarray] | None = None
        self._last_inside: np.ndarray | None = None
        self._spacing_sq = self.min_spacing_m**2
        self.version = 0

    def update(self, p_tip_world) -> None:
        """Record one blade-tip sample (rest coordinates, m); called every physics tick, O(1).

        ``p_tip_world`` may be a view that changes (``data.site_xpos[...]``): a point kept is copied.
        """
        if self.blanket.inside_material(p_tip_world):
            p = np.array(p_tip_world, dtype=float)
            with self._lock:
                if self._current is None:
                    self._current = [p]
                    self.version += 1
                else:
                    d = p - self._current[-1]
                    if d @ d >= self._spacing_sq:
                        self._current.append(p)
                        self.version += 1
                self._last_inside = p
        elif self._current is not None:
            with self._lock:
                self._close()

    def _close(self) -> None:
        """End the open polyline (lock held)."""
        if self._current is None:
            return
        if self._last_inside is not None and self._last_inside is not self._current[-1]:
            self._current.append(self._last_inside)
        self._done.append(np.array(self._current))
        self._current = None
        self._last_inside = None
        self.version += 1

    def _open_polyline(self) -> np.ndarray | None:
        if self._current is None:
            return None
        points = list(self._current)
        if self._last_inside is not None and self._last_inside is not points[-1]:
            points.append(self._last_inside)
        return np.array(points)

    @property
    def cutting(self) -> bool:
        """True while the tip is inside the material (a polyline is open)."""
        return self._current is not None

    def polylines(self) -> list[np.ndarray]:
        """Every cut so far, each an array (k, 3) of points in rest coordinates (m); the open one last."""
        with self._lock:
            result = [line.copy() for line in self._done]
            open_line = self._open_polyline()
        if open_line is not None:
            result.append(open_line)
        return result

    def total_length_m(self) -> float:
        """Summed length (m) of all cut polylines."""
        return float(sum(np.linalg.norm(np.diff(line, axis=0), axis=1).sum() for line in self.polylines()))

    def reset(self) -> None:
        """Forget every cut (the blanket is whole again)."""
        with self._lock:
            self._done = []
            self._current = None
            self._last_inside = None
            self.version += 1

    def to_json(self, decimals: int = 5) -> list[list[list[float]]]:
        """The polylines as nested lists ``[[[x, y, z], ...], ...]`` (rest coordinates, m) for ``P/tm/blanket``."""
        return [np.round(line, decimals).tolist() for line in self.polylines()]
