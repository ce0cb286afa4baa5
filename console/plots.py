"""Strip charts in the console (viser uPlot): joint targets and telemetry, telemetry age, the running cut.

Each builder adds its plots to the GUI context it is built in (the caller's tab or folder), keeps a
bounded history (``StripHistory``: deques with ``maxlen``) and has ``update(now_s)``, which the
console's refresh thread calls (at most ``UPDATE_PERIOD_S`` apart: more often is skipped, so calling
it on every refresh is safe): a plot's data is sent only when it differs from what was sent last.
``close()`` removes the listener and the plots. Joint and cut samples come from a ``TeleopClient``
listener (Zenoh's thread; a lock guards the histories), decimated, so ``update`` only reads them.

Time axes (the x scale is sent explicitly, the data's extent: see ``_Plot._x_range``):
    * ``JointPlots``: the onboard ``stamp`` of each joint-state sample (Unix s, shown as HH:MM:SS,
      the clock the Events tab shows), over the ``window_s`` before the latest sample; so while no
      telemetry arrives nothing changes and nothing is sent.
    * ``AgePlot``: ground wall time (Unix s) of each ``update``, over the ``window_s`` before it.
    * ``CutPlots``: simulated seconds since the running cut started (the task's ``duration_s``).

Units: angles are stored in radians and shown in the console's unit (an ``AngleUnit``-like object
with ``per_rad`` and ``symbol``, or a callable returning one, read at every update); deviations in
mm, or µm while the largest is under a millimetre (``console.plot_ticks.deviation_unit``);
completion and progress in %.

Value axes: their ticks are chosen here (``console.plot_ticks``) and sent as static uPlot options with
the scale's range, re-sent only when they change (viser then rebuilds the chart). A plot with fewer
than two points gets two blank (NaN) ones: an empty array made viser's page compute NaN x bounds,
kept for good (no curve, ever, in a page opened before the first sample).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
import viser
import viser.uplot

from console.plot_ticks import MICROMETRES, LengthUnit, Ticks, deviation_unit, nice_ticks
from era_client import TeleopClient
from era_common.cut.geometry import lateral_deviation_m
from era_common.kinematics import JOINT_NAMES
from era_common.model import Blanket

log = logging.getLogger("era.console.plots")

#: ``update`` calls closer together than this do nothing (the plots change at most 2 Hz).
UPDATE_PERIOD_S = 0.5
#: What the plots show (s).
WINDOW_S = 60.0
#: One joint-state sample is kept per this many seconds of onboard time (the 50 Hz telemetry is decimated).
JOINT_SAMPLE_PERIOD_S = 0.25
#: A sample within this of the two before it (rad) extends a hold instead of adding a point.
JOINT_HOLD_TOL_RAD = 1e-5
#: One cut sample per this many simulated seconds (task telemetry is 10 Hz while a task runs).
CUT_SAMPLE_PERIOD_S = 0.1
#: Samples kept per cut: 6.8 min at 10 Hz (the slowest allowed cut crosses the blanket in 4 min).
CUT_HISTORY = 4096
#: At most this many points per series are sent per cut plot (longer histories are thinned evenly).
CUT_MAX_SENT_POINTS = 600
#: Task states in which no task is running.
FINISHED_STATES = frozenset({"idle", "done", "aborted", "failed"})

#: Line colours (CSS): the target in the ghost's amber, dashed; telemetry light.
TARGET_STROKE = "rgb(255, 165, 30)"
TELEMETRY_STROKE = "rgb(200, 215, 235)"
AGE_STROKE = "rgb(120, 200, 140)"
LATERAL_STROKE = "rgb(230, 90, 70)"
RMS_STROKE = "rgb(120, 170, 255)"
MAX_STROKE = "rgb(255, 165, 30)"
COMPLETION_STROKE = "rgb(40, 200, 80)"
PROGRESS_STROKE = "rgb(200, 215, 235)"
AXIS_STROKE = "rgb(170, 170, 170)"
GRID = {"stroke": "rgba(170, 170, 170, 0.15)", "width": 1}
TICKS = {"stroke": AXIS_STROKE, "width": 1, "size": 4}
#: Clock-time tick labels (uPlot's time template), at least this many pixels apart: they never overlap.
CLOCK_VALUES, CLOCK_SPACE_PX = "{HH}:{mm}:{ss}", 72
#: The x scale's ends are whole multiples of this (s): a scrolling plot is rebuilt once per step.
X_RANGE_STEP_S = 10.0
#: Value-axis ticks at most (the plots are about 100 px tall: 25 px apart or more).
Y_MAX_TICKS = 5
#: Space for an axis label (px): uPlot's default 30 leaves a rotated label too little of a short plot.
LABEL_PX = 18
#: The least span of a joint plot's value axis (rad): a joint at rest sits mid-plot, ticks 0.25 deg apart.
JOINT_MIN_SPAN_RAD = math.radians(1.0)
#: The least span of the age plot's and of the deviation plot's value axes (s; the deviation's unit).
AGE_MIN_SPAN_S, DEVIATION_MIN_SPAN = 0.1, 1.0


class AngleUnitLike(Protocol):
    """What the plots read of an angle unit (``console.units.AngleUnit`` is one)."""

    symbol: str
    per_rad: float


class StripHistory:
    """A bounded strip-chart history: samples ``(t, values)``, at most one per ``period_s``.

    A sample within ``hold_tol`` of the two points before it moves the last point's time instead
    of adding one (a still arm costs two points per window, not one per period). Consecutive points
    are therefore at least ``period_s`` apart, so ``maxlen = window_s / period_s + 3`` holds a whole
    window and the point before it. Not thread safe: its owner locks.

    Args:
        width: values per sample.
        period_s: least time between two samples taken (s); closer ones are dropped.
        maxlen: points kept at most (the oldest go first).
        hold_tol: see above (0: only exactly repeated values are merged).
    """

    def __init__(self, width: int, period_s: float, maxlen: int, hold_tol: float = 0.0):
        self.width, self.period_s, self.hold_tol = int(width), float(period_s), float(hold_tol)
        self._t: deque[float] = deque(maxlen=maxlen)
        self._v: deque[np.ndarray] = deque(maxlen=maxlen)
        self._taken_t = -math.inf
        self.version = 0  # counts changes: the owner compares it to skip unchanged updates

    def __len__(self) -> int:
        return len(self._t)

    def clear(self) -> None:
        self._t.clear()
        self._v.clear()
        self._taken_t = -math.inf
        self.version += 1

    def add(self, t: float, values, force: bool = False) -> bool:
        """Take a sample at ``t`` (s, not before the last one); True when the history changed.

        ``force``: take it even within ``period_s`` of the last (a final value). A sample more than
        ``period_s`` *before* the last one (a clock or replay jump back) clears the history.
        """
        t = float(t)
        if t < self._taken_t - self.period_s:
            self.clear()
        if t - self._taken_t < self.period_s and not (force and t > self._taken_t):
            return False
        self._taken_t = t
        v = np.asarray(values, dtype=float).reshape(self.width)
        if len(self._v) >= 2:
            anchor = self._v[-2]
            if np.abs(v - anchor).max() <= self.hold_tol and np.abs(self._v[-1] - anchor).max() <= self.hold_tol:
                self._t[-1] = t
                self.version += 1
                return True
        self._t.append(t)
        self._v.append(v)
        self.version += 1
        return True

    def latest_t(self) -> float | None:
        return self._t[-1] if self._t else None

    def window(self, start_t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(t (n,), values (n, width))`` from ``start_t`` on (all when None).

        The line drawn is kept exact at the left edge: the point before ``start_t`` is replaced by
        the line's value at ``start_t`` (linear between the two points around it).
        """
        t = np.fromiter(self._t, dtype=float, count=len(self._t))
        v = np.array(self._v, dtype=float).reshape(len(t), self.width)
        if start_t is None or len(t) == 0 or t[0] >= start_t:
            return t, v
        i = int(np.searchsorted(t, start_t, side="right")) - 1  # the last point at or before start_t
        if i == len(t) - 1:
            return t[:0], v[:0]
        f = (start_t - t[i]) / (t[i + 1] - t[i])
        first = v[i] + f * (v[i + 1] - v[i])
        return np.concatenate([[start_t], t[i + 1 :]]), np.vstack([first, v[i + 1 :]])


def _thinned(arrays: Sequence[np.ndarray], max_points: int) -> tuple[np.ndarray, ...]:
    """The arrays with at most ``max_points`` evenly spaced entries each, the last one always kept."""
    n = len(arrays[0])
    if n <= max_points:
        return tuple(arrays)
    keep = np.unique(np.linspace(0, n - 1, max_points).round().astype(int))
    return tuple(a[keep] for a in arrays)


class _Plot:
    """One uPlot panel whose data and value axis are sent only when they changed.

    Args:
        gui: where it goes.
        series: uPlot series (x first).
        x_axis: the x axis's uPlot options.
        y_label: the value axis's label.
        y_ticks: the value axis's ticks for the y values shown (an ``(n, k)`` array, NaN-free, maybe empty).
        blank_x: the two x values of the blank points shown while there are fewer than two.
        time_x: x is Unix time (a clock axis).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        series: tuple[viser.uplot.Series, ...],
        x_axis: viser.uplot.Axis,
        y_label: str,
        y_ticks: Callable[[np.ndarray], Ticks],
        blank_x: tuple[float, float],
        time_x: bool,
        **kwargs,
    ):
        self._n, self._x_axis, self._y_ticks = len(series), x_axis, y_ticks
        self._blank_x, self._time_x = blank_x, time_x
        self._sent: tuple[np.ndarray, ...] = tuple(np.zeros(0) for _ in series)
        self.ticks = y_ticks(np.zeros((0, 1)))
        page_data = self._page_data(self._sent)
        self._options_sent = (self.ticks, y_label, self._x_range(page_data[0]))
        axes, scales = self._options(*self._options_sent)
        self.handle = gui.add_uplot(
            page_data, series=series, axes=axes, scales=scales, padding=(10, 12, 0, 0), **kwargs
        )

    @staticmethod
    def _x_range(x: np.ndarray) -> tuple[float, float]:
        """The x scale: the data's extent widened to whole ``X_RANGE_STEP_S``, given explicitly. viser's
        page keeps an automatic x scale at the same place relative to the data, from bounds it measured
        earlier; across a chart rebuilt for new ticks those came out wrong (a cut's deviation at -400 s).
        An explicit range it leaves alone; whole steps change it (and so rebuild the chart, which new
        options cost in viser's page) once per step, not on every update."""
        return (
            math.floor(float(x[0]) / X_RANGE_STEP_S) * X_RANGE_STEP_S,
            math.ceil(float(x[-1]) / X_RANGE_STEP_S) * X_RANGE_STEP_S,
        )

    def _options(
        self, ticks: Ticks, y_label: str, x_range: tuple[float, float]
    ) -> tuple[tuple[viser.uplot.Axis, ...], dict]:
        y: viser.uplot.Axis = {
            "label": y_label,
            "labelSize": LABEL_PX,
            "stroke": AXIS_STROKE,
            "grid": GRID,
            "ticks": TICKS,
            "size": ticks.width_px,
            "splits": list(ticks.values),
            "values": list(ticks.labels),
        }
        return (self._x_axis, y), {"x": {"time": self._time_x, "range": x_range}, "y": {"range": (ticks.lo, ticks.hi)}}

    def _page_data(self, data: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        if len(data[0]) >= 2:
            return data
        return (np.array(self._blank_x, dtype=np.float64), *(np.full(2, np.nan) for _ in range(self._n - 1)))

    def show(self, data: Sequence[np.ndarray], y_label: str | None = None) -> bool:
        """Send ``data`` (x first; what the value axis fits) and ``y_label`` unless both are what was sent;
        True when anything was sent."""
        data = tuple(np.asarray(a, dtype=np.float64) for a in data)
        y_label = self._options_sent[1] if y_label is None else y_label
        ys = np.column_stack(data[1:]) if len(data[0]) else np.zeros((0, self._n - 1))
        ticks = self._y_ticks(ys[np.isfinite(ys).all(axis=1)])
        page_data = self._page_data(data)
        options = (ticks, y_label, self._x_range(page_data[0]))
        sent = False
        if options != self._options_sent:  # the options first: the data then lands on its scales
            self.ticks, self._options_sent = ticks, options
            self.handle.axes, self.handle.scales = self._options(*options)
            sent = True
        if len(data) == len(self._sent) and all(np.array_equal(a, b) for a, b in zip(data, self._sent, strict=True)):
            return sent
        self._sent = data
        self.handle.data = page_data
        return True

    @property
    def sent(self) -> tuple[np.ndarray, ...]:
        """The data last shown (x first; empty arrays when none: the page then has two blank points)."""
        return self._sent

    def remove(self) -> None:
        self.handle.remove()


def _x_axis(label: str | None) -> viser.uplot.Axis:
    """An x axis: clock time (``label`` None) or seconds, labelled."""
    if label is None:
        return {
            "stroke": AXIS_STROKE,
            "grid": GRID,
            "ticks": TICKS,
            "size": 28,
            "values": CLOCK_VALUES,
            "space": CLOCK_SPACE_PX,
        }
    return {
        "stroke": AXIS_STROKE,
        "grid": GRID,
        "ticks": TICKS,
        "size": 26,
        "label": label,
        "labelSize": LABEL_PX,
        "labelGap": 0,
    }


def _from_zero_ticks(min_span: float) -> Callable[[np.ndarray], Ticks]:
    """Ticks from 0 (or below, for negative values) to above the largest value, at least ``min_span`` wide."""

    def ticks(ys: np.ndarray) -> Ticks:
        lo = min(0.0, float(ys.min())) if ys.size else 0.0
        hi = max(lo + min_span, float(ys.max()) if ys.size else 0.0)
        return nice_ticks(lo, hi, Y_MAX_TICKS, min_span)

    return ticks


class _RateLimited:
    """``update(now_s)`` at most once per ``UPDATE_PERIOD_S`` of ``now_s``."""

    def __init__(self) -> None:
        self._last_update_s = -math.inf

    def _due(self, now_s: float) -> bool:
        if abs(now_s - self._last_update_s) < UPDATE_PERIOD_S * 0.95:  # 5 %: a 2 Hz caller's jitter
            return False
        self._last_update_s = now_s
        return True


class JointPlots(_RateLimited):
    """Per joint, its target and its telemetered position over the last ``window_s`` of telemetry.

    Both come from ``P/tm/joint_states`` (``target``: where the arm is going, onboard; ``position``),
    on the onboard time axis, in the console's unit.

    Args:
        gui: where the plots go (``server.gui``; built inside a tab or folder, they go there).
        client: the ground client (a listener is added; ``close()`` removes it).
        unit: the unit to show angles in, or a callable returning it (read at every update: a change
            re-sends the plots in the new unit).
        window_s: span shown (s).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        client: TeleopClient,
        unit: AngleUnitLike | Callable[[], AngleUnitLike],
        window_s: float = WINDOW_S,
    ):
        super().__init__()
        self.client = client
        self.window_s = float(window_s)
        self._unit_source = unit if callable(unit) else (lambda: unit)
        self._lock = threading.Lock()
        maxlen = math.ceil(window_s / JOINT_SAMPLE_PERIOD_S) + 3
        self._history = StripHistory(2 * len(JOINT_NAMES), JOINT_SAMPLE_PERIOD_S, maxlen, JOINT_HOLD_TOL_RAD)
        self._shown: tuple[int, str, float] | None = None  # (history version, unit symbol, per_rad) sent
        unit_now = self._unit_source()
        self.plots = [
            _Plot(
                gui,
                (
                    {"label": "onboard time"},
                    {"label": "target", "stroke": TARGET_STROKE, "width": 1.5, "dash": (6.0, 4.0)},
                    {"label": "telemetry", "stroke": TELEMETRY_STROKE, "width": 1.5},
                ),
                _x_axis(None),
                self._y_label(name, unit_now),
                self._ticks,
                blank_x=(time.time() - self.window_s, time.time()),
                time_x=True,
                title=f"{name}: target and telemetry",
                aspect=2.5,
            )
            for name in JOINT_NAMES
        ]
        client.add_listener(self._on_telemetry)

    @property
    def sample_count(self) -> int:
        """How many joint states the plots hold now (those within the window, thinned)."""
        with self._lock:
            return len(self._history)

    @staticmethod
    def _y_label(name: str, unit: AngleUnitLike) -> str:
        return f"{name} ({unit.symbol.strip()})"

    def _ticks(self, ys: np.ndarray) -> Ticks:
        """Ticks about the angles shown, at least ``JOINT_MIN_SPAN_RAD`` apart end to end (in the unit)."""
        min_span = JOINT_MIN_SPAN_RAD * float(self._unit_source().per_rad)
        if not ys.size:
            return nice_ticks(-0.5 * min_span, 0.5 * min_span, Y_MAX_TICKS, min_span)
        return nice_ticks(float(ys.min()), float(ys.max()), Y_MAX_TICKS, min_span)

    def _on_telemetry(self, kind: str, body: dict) -> None:
        if kind != "joint_states":
            return
        values = np.concatenate([np.asarray(body["target"], float), np.asarray(body["position"], float)])
        if not np.all(np.isfinite(values)) or np.abs(values).max() > 1e6:
            return  # odd telemetry (the client lets absurd angles through): not plotted
        with self._lock:
            self._history.add(float(body["stamp"]), values)

    def update(self, now_s: float | None = None) -> int:
        """Send the plots whose data changed since the last update; returns how many were sent.

        ``now_s``: Unix wall-clock seconds (default ``time.time()``), only for the rate limit.
        """
        if not self._due(time.time() if now_s is None else now_s):
            return 0
        unit = self._unit_source()
        with self._lock:
            shown = (self._history.version, unit.symbol, float(unit.per_rad))
            if shown == self._shown:
                return 0
            latest = self._history.latest_t()
            t, v = self._history.window(None if latest is None else latest - self.window_s)
        self._shown = shown
        n = len(JOINT_NAMES)
        sent = 0
        for j, (name, plot) in enumerate(zip(JOINT_NAMES, self.plots, strict=True)):
            sent += plot.show((t, v[:, j] * unit.per_rad, v[:, n + j] * unit.per_rad), self._y_label(name, unit))
        return sent

    def close(self) -> None:
        self.client.remove_listener(self._on_telemetry)
        for plot in self.plots:
            plot.remove()


class AgePlot(_RateLimited):
    """The telemetry age (``now - stamp`` of the latest sample, s) over the last ``window_s``.

    Sampled at each update, at its ``now_s``; it rises steadily while no telemetry arrives.

    Args:
        gui: where the plot goes.
        client: the ground client.
        kind: whose age (``joint_states``, ``task``, ``camera/tool``…).
        window_s: span shown (s).
    """

    def __init__(self, gui: viser.GuiApi, client: TeleopClient, kind: str = "joint_states", window_s: float = WINDOW_S):
        super().__init__()
        self.client, self.kind, self.window_s = client, kind, float(window_s)
        maxlen = math.ceil(window_s / (0.95 * UPDATE_PERIOD_S)) + 3
        self._history = StripHistory(1, 0.95 * UPDATE_PERIOD_S, maxlen)
        self.plot = _Plot(
            gui,
            ({"label": "ground time"}, {"label": "age (s)", "stroke": AGE_STROKE, "width": 1.5}),
            _x_axis(None),
            "age (s)",
            _from_zero_ticks(AGE_MIN_SPAN_S),
            blank_x=(time.time() - self.window_s, time.time()),
            time_x=True,
            title=f"Telemetry age ({kind}, s)",
            aspect=2.5,
        )

    def update(self, now_s: float | None = None) -> int:
        """Sample the age at ``now_s`` (Unix wall-clock seconds, default ``time.time()``) and send the plot."""
        now_s = time.time() if now_s is None else float(now_s)
        if not self._due(now_s):
            return 0
        age = self.client.telemetry_age(self.kind)  # at time.time(): moved to now_s, where it is plotted
        if age is not None and math.isfinite(age):
            self._history.add(now_s, [age + (now_s - time.time())])
        t, v = self._history.window(now_s - self.window_s)
        return int(self.plot.show((t, v[:, 0])))

    def close(self) -> None:
        self.plot.remove()


class CutPlots(_RateLimited):
    """During a cut, its lateral deviation (mm) and completion (%) against the time since it started.

    * Deviation: the onboard RMS and maximum so far (``P/tm/task``), and, per sample, the lateral
      deviation of the telemetered blade tip (``P/tm/joint_states`` ``tool.position``) from the
      line, computed on the ground as onboard (``lateral_deviation_m``), over the cutting phase. The
      task telemetry has no per-sample deviation and no line: the line is the one this client sent
      (its accepted ``P/tc/cut`` start) or, for a cut sent by someone else, the one the cut's end
      event reports; until then only RMS and maximum are shown.
    * Completion: the fraction of the line cut, and the planned time of the task passed (progress).
    * Force: the cutting force the onboard detector measured (``P/tm/task`` ``cut_force``: in the
      blanket plane, the tool's weight and inertia compensated), its band (``cut_force_band``, dashed:
      wide while it learns over the first 2 cm) and expectation, while cutting or held; a hold's force (felt
      on a tick between two samples) is drawn as it was felt.

    Everything is cleared when a new cut starts; after a cut ends its plots stay until the next.

    Args:
        gui: where the two plots go.
        client: the ground client (a listener is added; ``close()`` removes it).
        blanket: the blanket (its normal defines "lateral").
    """

    def __init__(self, gui: viser.GuiApi, client: TeleopClient, blanket: Blanket):
        super().__init__()
        self.client, self.blanket = client, blanket
        self._lock = threading.Lock()
        # Deviation samples (cutting phase): x, tip position (3), RMS, max (m).
        self._deviation = StripHistory(5, CUT_SAMPLE_PERIOD_S, CUT_HISTORY)
        # Completion samples (the whole task): x, completion, progress (0..1).
        self._completion = StripHistory(2, CUT_SAMPLE_PERIOD_S, CUT_HISTORY)
        # Force samples (cutting, held): x, measured, expected, band low, band high (N).
        self._force = StripHistory(4, CUT_SAMPLE_PERIOD_S, CUT_HISTORY)
        self._hold_plotted = None  # the last hold whose force was drawn
        self._running = False
        self._task: dict | None = None  # the latest task sample of the current cut
        self._last_joint: tuple[float, float] | None = None  # (stamp, sim_time) of the latest joint sample
        self._t0_sim: float | None = None  # sim time at which the current cut started
        self._cut_stamp: float | None = None  # onboard stamp of the first task sample of the cut seen
        self._cut_count = 0
        self._line: tuple[np.ndarray, np.ndarray] | None = None
        self._shown: tuple | None = None
        self._lateral_shown = True
        self.deviation_unit: LengthUnit = MICROMETRES  # the deviation plot's unit (deviation_unit of its largest)
        self.deviation_plot = _Plot(
            gui,
            self._deviation_series(),
            _x_axis("s since the cut started"),
            self._deviation_label(),
            _from_zero_ticks(DEVIATION_MIN_SPAN),
            blank_x=(0.0, 1.0),
            time_x=False,
            title="Cut: lateral deviation",
            aspect=2.0,
        )
        self.completion_plot = _Plot(
            gui,
            (
                {"label": "since start (s)"},
                {"label": "line cut (%)", "stroke": COMPLETION_STROKE, "width": 1.5},
                {"label": "time through plan (%)", "stroke": PROGRESS_STROKE, "width": 1.0, "dash": (4.0, 4.0)},
            ),
            _x_axis("s since the cut started"),
            "%",
            lambda _ys: nice_ticks(0.0, 100.0, Y_MAX_TICKS),
            blank_x=(0.0, 1.0),
            time_x=False,
            title="Cut: completion",
            aspect=2.0,
        )
        self.force_plot = _Plot(
            gui,
            (
                {"label": "since start (s)"},
                {"label": "cutting force (N)", "stroke": NORM_STROKE, "width": 1.5},
                {"label": "expected (N)", "stroke": COMPLETION_STROKE, "width": 1.0},
                {"label": "band low (N)", "stroke": LIMIT_STROKE, "width": 1.0, "dash": (4.0, 4.0)},
                {"label": "band high (N)", "stroke": LIMIT_STROKE, "width": 1.0, "dash": (4.0, 4.0)},
            ),
            _x_axis("s since the cut started"),
            "N",
            _from_zero_ticks(FORCE_MIN_SPAN_N),
            blank_x=(0.0, 1.0),
            time_x=False,
            title="Cut: force and the detector's band",
            aspect=2.0,
        )
        client.add_listener(self._on_telemetry)

    def _deviation_series(self) -> tuple[viser.uplot.Series, ...]:
        u = self.deviation_unit.symbol
        return (
            {"label": "since start (s)"},
            {"label": f"lateral ({u})", "stroke": LATERAL_STROKE, "width": 1.5, "show": self._lateral_shown},
            {"label": f"RMS onboard ({u})", "stroke": RMS_STROKE, "width": 1.5},
            {"label": f"max onboard ({u})", "stroke": MAX_STROKE, "width": 1.5, "dash": (6.0, 4.0)},
        )

    def _deviation_label(self) -> str:
        return f"deviation ({self.deviation_unit.symbol})"

    # -- samples (Zenoh's thread) ----------------------------------------------------------------
    def _on_telemetry(self, kind: str, body: dict) -> None:
        if kind == "task":
            self._on_task(body)
        elif kind == "joint_states":
            self._on_joints(body)

    def _on_task(self, body: dict) -> None:
        state, duration = str(body["state"]), body.get("duration_s")
        running = state not in FINISHED_STATES
        with self._lock:
            previous = self._task
            restarted = (
                previous is not None
                and duration is not None
                and previous.get("duration_s") is not None
                and duration < previous["duration_s"] - 1e-6
            )
            if running and (not self._running or restarted):
                self._start_cut(body)
            was_running, self._running = self._running, running
            if self._cut_stamp is None or duration is None or not (running or was_running):
                return  # no cut yet, or the 1 Hz repeats after it ended
            self._task = body
            if self._t0_sim is None and self._last_joint is not None:
                self._t0_sim = self._last_joint[1] - float(duration)
            values = [body.get("completion") or 0.0, body.get("progress", 0.0)]
            self._completion.add(float(duration), values, force=not running)  # the final sample is kept
            band = body.get("cut_force_band")
            if body.get("cut_force") is not None and band is not None:
                measured, expected = float(body["cut_force"]), body.get("cut_force_expected") or 0.0
                hold = body.get("hold")
                new_hold = isinstance(hold, dict) and hold.get("force") is not None
                new_hold = new_hold and hold["hold"] != self._hold_plotted
                if new_hold:  # the force the hold was felt at (a tick between two 10 Hz samples): drawn
                    self._hold_plotted, measured = hold["hold"], max(measured, float(hold["force"]))
                self._force.add(float(duration), [measured, expected, *band], force=new_hold)

    def _start_cut(self, body: dict) -> None:
        """A new cut: forget the last one (lock held)."""
        self._deviation.clear()
        self._completion.clear()
        self._force.clear()
        self._cut_count += 1
        self._cut_stamp = float(body["stamp"])
        self._line = None
        self._task = body
        duration = float(body["duration_s"])
        self._t0_sim = None if self._last_joint is None else self._last_joint[1] - duration

    def _on_joints(self, body: dict) -> None:
        with self._lock:
            self._last_joint = (float(body["stamp"]), float(body["sim_time"]))
            task = self._task
            if not self._running or task is None or task.get("phase") != "cutting" or self._t0_sim is None:
                return
            x = float(body["sim_time"]) - self._t0_sim
            tip = body["tool"]["position"]
            self._deviation.add(x, [*tip, task["deviation_rms_m"], task["deviation_max_m"]])

    # -- the line ------------------------------------------------------------------------------
    def _find_line(self, cut_stamp: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The current cut's line (world, m): from its end event's result, else from this client's
        accepted cut start whose answer came within 2 s of the cut's first task sample."""
        for event in reversed(self.client.events(50)):
            result = event.get("result")
            if (
                event.get("code") in ("cut_done", "cut_aborted", "cut_failed")
                and isinstance(result, dict)
                and float(event.get("stamp", 0.0)) >= cut_stamp - 2.0
                and "start" in result
                and "end" in result
            ):
                return np.array(result["start"], float), np.array(result["end"], float)
        for sent in reversed(self.client.sent_commands()):
            answer = sent.answer or {}
            if (
                sent.key.endswith("/tc/cut")
                and sent.payload.get("action") == "start"
                and answer.get("code") == "accepted"
                and abs(float(answer.get("stamp", -1e9)) - cut_stamp) <= 2.0
            ):
                return np.array(sent.payload["start"], float), np.array(sent.payload["end"], float)
        return None

    # -- update (refresh thread) ---------------------------------------------------------------
    def update(self, now_s: float | None = None) -> int:
        """Send the two plots if their data changed; returns how many were sent.

        ``now_s``: Unix wall-clock seconds (default ``time.time()``), only for the rate limit.
        """
        if not self._due(time.time() if now_s is None else now_s):
            return 0
        with self._lock:
            cut_stamp, count, line = self._cut_stamp, self._cut_count, self._line
        if cut_stamp is not None and line is None:
            line = self._find_line(cut_stamp)
        with self._lock:
            if count == self._cut_count and line is not None:
                self._line = line
            shown = (
                self._cut_count,
                self._deviation.version,
                self._completion.version,
                self._force.version,
                line is not None,
            )
            if shown == self._shown:
                return 0
            self._shown = shown
            xd, dev = self._deviation.window()
            xc, comp = self._completion.window()
            xf, force = self._force.window()
        if line is not None and len(dev):
            lateral_m = lateral_deviation_m(dev[:, :3], line[0], line[1], self.blanket.normal)
        else:
            lateral_m = dev[:, 4]  # a placeholder, hidden (uPlot needs a value per x)
        largest_m = float(np.abs(np.concatenate([lateral_m, dev[:, 3], dev[:, 4]])).max()) if len(dev) else 0.0
        unit = deviation_unit(largest_m)
        if self._lateral_shown != (line is not None) or unit != self.deviation_unit:
            self._lateral_shown, self.deviation_unit = line is not None, unit
            self.deviation_plot.handle.series = self._deviation_series()
        k = unit.per_m
        deviation = _thinned((xd, k * lateral_m, k * dev[:, 3], k * dev[:, 4]), CUT_MAX_SENT_POINTS)
        completion = _thinned((xc, 100.0 * comp[:, 0], 100.0 * comp[:, 1]), CUT_MAX_SENT_POINTS)
        forces = _thinned((xf, *force.T), CUT_MAX_SENT_POINTS)
        sent = self.deviation_plot.show(deviation, self._deviation_label())
        return int(sent) + int(self.completion_plot.show(completion)) + int(self.force_plot.show(forces))

    @property
    def line_known(self) -> bool:
        """Whether the current cut's line is known (so the per-sample lateral deviation is shown)."""
        with self._lock:
            return self._line is not None

    def close(self) -> None:
        self.client.remove_listener(self._on_telemetry)
        self.deviation_plot.remove()
        self.completion_plot.remove()
        self.force_plot.remove()


#: One wrench sample per this many seconds of onboard time is plotted: the one of largest force
#: norm among those received in it (a 10 ms spike at 100 Hz still shows).
WRENCH_SAMPLE_PERIOD_S = 0.1
#: The least span of the force and torque plots' value axes (N; N·m).
FORCE_MIN_SPAN_N, TORQUE_MIN_SPAN_NM = 0.1, 0.01
AXIS_STROKES = ("rgb(230, 90, 70)", "rgb(40, 200, 80)", "rgb(120, 170, 255)")  # x, y, z: RGB as in 3D
NORM_STROKE = TELEMETRY_STROKE
LIMIT_STROKE = "rgb(255, 80, 80)"


class WrenchPlots(_RateLimited):
    """The wrist sensor's force (N) and torque (N·m) over the last ``window_s`` of onboard time: the
    three components in the sensor's frame, the norm, and the onboard limit (dashed) once known.

    From ``P/tm/wrench`` (100 Hz), thinned to the sample of largest force norm per
    ``WRENCH_SAMPLE_PERIOD_S`` (a spike is never thinned away), on the onboard ``stamp`` axis.

    Args:
        gui: where the two plots go.
        client: the ground client (a listener is added; ``close()`` removes it).
        window_s: span shown (s).
    """

    def __init__(self, gui: viser.GuiApi, client: TeleopClient, window_s: float = WINDOW_S):
        super().__init__()
        self.client, self.window_s = client, float(window_s)
        self._lock = threading.Lock()
        maxlen = math.ceil(window_s / WRENCH_SAMPLE_PERIOD_S) + 3
        self._history = StripHistory(8, 0.0, maxlen)  # fx, fy, fz, |f|, tx, ty, tz, |t|
        self._bin: tuple[float, np.ndarray] | None = None  # (bin start stamp, its peak sample)
        self._shown: tuple | None = None
        self.limits: tuple[float, float] | None = None  # (N, N·m), from P/sim/info
        now = time.time()
        self.plots = [
            _Plot(
                gui,
                (
                    {"label": "onboard time"},
                    *(
                        {"label": f"{name} {axis}", "stroke": stroke, "width": 1.2}
                        for axis, stroke in zip("xyz", AXIS_STROKES, strict=True)
                    ),
                    {"label": f"|{name}|", "stroke": NORM_STROKE, "width": 1.8},
                    {"label": "limit", "stroke": LIMIT_STROKE, "width": 1.0, "dash": (6.0, 4.0)},
                ),
                _x_axis(None),
                label,
                _from_zero_ticks(min_span),
                blank_x=(now - self.window_s, now),
                time_x=True,
                title=title,
                aspect=2.5,
            )
            for name, label, min_span, title in (
                ("F", "force (N)", FORCE_MIN_SPAN_N, "Wrist force, sensor frame"),
                ("τ", "torque (N·m)", TORQUE_MIN_SPAN_NM, "Wrist torque, sensor frame"),
            )
        ]
        client.add_listener(self._on_telemetry)

    def set_limits(self, force_n: float, torque_nm: float) -> None:
        """The onboard limits to draw (``P/sim/info`` ``wrench``)."""
        with self._lock:
            self.limits = (float(force_n), float(torque_nm))

    @property
    def sample_count(self) -> int:
        with self._lock:
            return len(self._history)

    def _on_telemetry(self, kind: str, body: dict) -> None:
        if kind != "wrench":
            return
        force, torque = np.asarray(body["force"], float), np.asarray(body["torque"], float)
        values = np.concatenate([force, [np.linalg.norm(force)], torque, [np.linalg.norm(torque)]])
        if not np.all(np.isfinite(values)) or np.abs(values).max() > 1e6:
            return  # odd telemetry: not plotted
        stamp = float(body["stamp"])
        with self._lock:
            if self._bin is not None and stamp - self._bin[0] >= WRENCH_SAMPLE_PERIOD_S:
                self._history.add(self._bin[0], self._bin[1])
                self._bin = None
            if self._bin is None:
                self._bin = (stamp, values)
            elif values[3] > self._bin[1][3]:
                self._bin = (self._bin[0], values)

    def update(self, now_s: float | None = None) -> int:
        """Send the plots whose data changed; how many were sent (``now_s`` only for the rate limit)."""
        if not self._due(time.time() if now_s is None else now_s):
            return 0
        with self._lock:
            shown = (self._history.version, self.limits)
            if shown == self._shown:
                return 0
            latest = self._history.latest_t()
            t, v = self._history.window(None if latest is None else latest - self.window_s)
            limits = self.limits
        self._shown = shown
        sent = 0
        for k, plot in enumerate(self.plots):
            limit = np.full(len(t), np.nan if limits is None else limits[k])
            sent += plot.show((t, *(v[:, 4 * k + i] for i in range(4)), limit))
        return sent

    def close(self) -> None:
        self.client.remove_listener(self._on_telemetry)
        for plot in self.plots:
            plot.remove()
