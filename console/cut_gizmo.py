"""The cut-line gizmo: two draggable handles held on the blanket, the line between them, and a
local feasibility check by the onboard planner's own code (no round trip).

Handles live on the blanket's mid-plane (the cut depth) and are clamped to its outline. The
planner runs in a worker thread; only the latest request is planned, so dragging stays smooth.
Coordinates: world frame (m); ``(u, v)`` are the blanket's in-plane coordinates (m) about its centre.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from era_common.cut import CutInfeasible, CutPlan, plan_cut
from era_common.model import Blanket, SceneModel
from era_common.rotations import matrix_to_wxyz

FEASIBLE_RGB = (40, 200, 80)
INFEASIBLE_RGB = (230, 50, 40)
PENDING_RGB = (240, 200, 40)
EDGE_MARGIN_M = 0.001
HANDLE_RADIUS_M = 0.03  # the discs marking the line's ends, on the blanket
HANDLE_THICKNESS_M = 0.006

log = logging.getLogger("era.console.cut_gizmo")


@dataclass(frozen=True)
class Feasibility:
    """Result of the local planner check for one line."""

    start_m: tuple[float, ...]
    end_m: tuple[float, ...]
    feasible: bool | None  # None: not checked yet
    reason: str = ""
    duration_s: float = 0.0
    plan: CutPlan | None = None  # the onboard plan, when feasible (for the preview)
    speed_mps: float = 0.0  # the speed the line was checked at


class CutGizmo:
    """Two transform handles on the blanket plus the line between them.

    Args:
        server: the viser server.
        scene_model: the scene (blanket geometry, planner model).
        on_change: called with the ``Feasibility`` of the line whenever a check is asked for (not
            checked yet) and whenever one finishes.
        q_current: callable returning the arm's latest telemetered joints (rad) for planning.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        scene_model: SceneModel,
        on_change: Callable[[Feasibility], None],
        q_current: Callable[[], np.ndarray | None],
    ):
        self.server = server
        self.scene_model = scene_model
        self.blanket: Blanket = scene_model.blanket
        self.on_change = on_change
        self.q_current = q_current
        self._lock = threading.Condition()
        self._request: tuple[np.ndarray, np.ndarray, float] | None = None
        self._stop = False
        self.speed_mps = 0.1
        self.result = Feasibility((), (), None, "not checked yet")
        half_u, half_v = self.blanket.size[0] / 2, self.blanket.size[1] / 2
        # Initial line: 0.4 m across the middle of the blanket, along u.
        self._uv = {"start": np.array([-0.2, 0.0]), "end": np.array([0.2, 0.0])}
        # Handles stay 1 mm inside the outline, so rounding never puts an end point off the blanket.
        self._limits_uv = np.array([half_u, half_v]) - EDGE_MARGIN_M
        rotation = np.column_stack([self.blanket.u, self.blanket.v, self.blanket.normal])
        self._wxyz = matrix_to_wxyz(rotation)
        self.handles: dict[str, viser.TransformControlsHandle] = {}
        self.discs: dict[str, viser.CylinderHandle] = {}
        lift_m = self.blanket.thickness / 2 + HANDLE_THICKNESS_M
        for name in ("start", "end"):
            # A plane handle only (no axis arrows: red and green arrows read as a verdict), in the
            # blanket plane, with a disc on it in the line's colour: what the operator grabs.
            handle = server.scene.add_transform_controls(
                f"/cut_gizmo/{name}",
                scale=0.2,
                disable_rotations=True,
                disable_axes=True,
                active_axes=(True, True, False),
                wxyz=self._wxyz,
                position=self.point(name),
            )
            handle.on_update(lambda _event, n=name: self._on_drag(n))
            self.handles[name] = handle
            self.discs[name] = server.scene.add_cylinder(  # viser's cylinder axis: the node's z, the normal
                f"/cut_gizmo/{name}/disc",
                radius=HANDLE_RADIUS_M,
                height=HANDLE_THICKNESS_M,
                color=PENDING_RGB,
                position=(0.0, 0.0, lift_m),
                cast_shadow=False,
            )
        self._line = server.scene.add_line_segments(
            "/cut_gizmo/line", points=self._segment(), colors=PENDING_RGB, thickness=0.012
        )
        self._worker = threading.Thread(target=self._work, name="cut-planner", daemon=True)
        self._worker.start()
        self.request_check()

    # -- geometry ----------------------------------------------------------------------------
    def point(self, name: str) -> np.ndarray:
        """World position (m) of a handle: on the blanket mid-plane."""
        u, v = self._uv[name]
        return self.blanket.from_plane(np.array([u, v, 0.0]))

    def uv(self, name: str) -> np.ndarray:
        return self._uv[name].copy()

    def _segment(self) -> np.ndarray:
        lift = self.blanket.normal * (self.blanket.thickness / 2 + 0.004)
        return np.array([[self.point("start") + lift, self.point("end") + lift]])

    def set_uv(self, name: str, uv) -> None:
        """Place a handle at blanket coordinates ``(u, v)`` (m), clamped to the outline."""
        self._uv[name] = np.clip(np.asarray(uv, dtype=float), -self._limits_uv, self._limits_uv)
        self.handles[name].position = self.point(name)
        self._line.points = self._segment()
        self.request_check()

    def _on_drag(self, name: str) -> None:
        u, v, _n = self.blanket.to_plane(np.asarray(self.handles[name].position))
        clamped = np.clip([u, v], -self._limits_uv, self._limits_uv)
        self._uv[name] = clamped
        # Hold the handle on the blanket: snap it back onto the plane and into the outline.
        if not np.allclose(self.handles[name].position, self.point(name), atol=1e-6):
            self.handles[name].position = self.point(name)
        self._line.points = self._segment()
        self.request_check()

    # -- feasibility -------------------------------------------------------------------------
    def _colour(self, rgb: tuple[int, int, int]) -> None:
        self._line.colors = np.tile(np.array(rgb, dtype=np.uint8), (1, 2, 1))
        for disc in self.discs.values():
            disc.color = rgb

    def request_check(self) -> None:
        """Check the line as it is now (in the checker thread); ``on_change`` hears at once that it is
        being checked (``checked``: feasible None), and again with the verdict."""
        self._colour(PENDING_RGB)
        with self._lock:
            self._request = (self.point("start"), self.point("end"), self.speed_mps)
            self._lock.notify()
        self.on_change(self.checked)

    def _work(self) -> None:
        while True:
            with self._lock:
                while self._request is None and not self._stop:
                    self._lock.wait()
                if self._stop:
                    return
                start, end, speed = self._request
                self._request = None
            try:
                plan = plan_cut(start, end, speed, scene=self.scene_model, q_current=self.q_current())
                result = Feasibility(tuple(start), tuple(end), True, "", plan.duration_s, plan, speed)
            except CutInfeasible as exc:
                result = Feasibility(tuple(start), tuple(end), False, str(exc), speed_mps=speed)
            except Exception as exc:  # the worker must outlive any input (odd telemetry included)
                log.exception("cut planner failed")
                reason = f"planner failed: {type(exc).__name__}: {exc}"
                result = Feasibility(tuple(start), tuple(end), False, reason, speed_mps=speed)
            with self._lock:
                stale = self._request is not None
                closed = self._stop
            if closed:
                return  # closed while it planned (longer than close waits): viser may be gone, no one waits
            if stale:
                continue  # a newer line is waiting: don't flash an outdated colour
            self.result = result
            self._colour(FEASIBLE_RGB if result.feasible else INFEASIBLE_RGB)
            self.on_change(result)

    @property
    def checked(self) -> Feasibility:
        """The check of the line the handles hold now, at the speed set now: ``result`` when it is of
        that line, else not checked yet (``feasible`` None). What may be sent: an operator who moved a
        handle and pressed Start at once must never have the line before it cut."""
        result, start, end = self.result, self.point("start"), self.point("end")
        if (
            len(result.start_m) == 3
            and np.allclose(result.start_m, start, rtol=0, atol=1e-9)
            and np.allclose(result.end_m, end, rtol=0, atol=1e-9)
            and result.speed_mps == self.speed_mps
        ):
            return result
        return Feasibility(tuple(start), tuple(end), None, "checking the line", speed_mps=self.speed_mps)

    @property
    def checker_alive(self) -> bool:
        """The checker thread runs (until ``close``; a check that raised must not end it)."""
        return self._worker.is_alive()

    def close(self) -> None:
        """End the checker thread: at once when idle; a check in progress is waited for (up to 1 s),
        so that it ends before viser stops."""
        with self._lock:
            self._stop = True
            self._lock.notify()
        if self._worker is not threading.current_thread():
            self._worker.join(timeout=1.0)
