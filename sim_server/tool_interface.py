"""The tool interface onboard: which tool the flange holds, which are stowed, and the welds that hold them.

Every tool is a free body welded either to the flange (``hold_<tool>``, site ``wrist_ft`` to its mount
site) or to its slot (``stow_<tool>``, the slot's site to its mount site): exactly one of its two welds
is on at any time, so a tool never floats (``era_common.tools``). ``capture`` and ``stow`` switch
them, both in the same tick, and only when the two frames being joined are inside the capture
envelope (``CAPTURE_TOL_M``, ``CAPTURE_TOL_DEG``): the weld then pulls the tool onto its new frame,
as the alignment guides of a real tool changer would, and the wrist sensor sees that pull. Outside
the envelope nothing changes and ``CaptureRefused`` carries the measured misalignment.

A model error on purpose (``era-sim --tool-misalign MM,DEG[,SEED]``, ``ToolMisalign``): every slot's
site stands MM millimetres and DEG degrees from its nominal pose (the registry's, which the ground
and the onboard planner use), in a direction and about an axis drawn per slot from the seed. The
tools start stowed where the slots really are; the arm, aiming at the nominal slots, finds them off.

Used on the physics thread only. World frame, m, rad (deg where a name says so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from era_common.model import SceneModel
from era_common.tools import CAPTURE_TOL_DEG, CAPTURE_TOL_M, DEFAULT_TOOL, TOOLS, tool_spec
from era_common.wire import ToolMisalignment, ToolState

#: ``--tool-misalign`` bounds: at most this far (mm) and this much turned (deg). Chosen here: ten times
#: the capture envelope, far enough to try both sides of it, near enough to stay a small model error.
MAX_MISALIGN_MM = 50.0
MAX_MISALIGN_DEG = 20.0


class CaptureRefused(Exception):  # noqa: N818 - the outcome, as ``CutInfeasible``
    """A capture or stow outside the capture envelope: nothing moved. ``misalignment`` says by how much."""

    def __init__(self, misalignment: ToolMisalignment):
        self.misalignment = misalignment
        super().__init__(
            f"{misalignment.action} of the {misalignment.tool} refused: {describe(misalignment)} "
            f"(the envelope: {CAPTURE_TOL_M * 1e3:g} mm, {CAPTURE_TOL_DEG:g}°)"
        )


def describe(misalignment: ToolMisalignment) -> str:
    """``'3.2 mm and 0.41° off'``: a misalignment as a reason or a log line says it."""
    return f"{misalignment.position_m * 1e3:.1f} mm and {misalignment.angle_deg:.2f}° off"


@dataclass(frozen=True)
class ToolMisalign:
    """``--tool-misalign MM,DEG[,SEED]``: every slot off its nominal pose by ``offset_m`` (m) along a
    random unit direction and turned by ``angle_rad`` about a random unit axis, both drawn per slot
    from ``seed``. Raises ValueError (naming the flag) for values out of range."""

    offset_m: float
    angle_rad: float
    seed: int = 0

    def __post_init__(self):
        mm, deg = self.offset_m * 1e3, math.degrees(self.angle_rad)
        if not (math.isfinite(mm) and 0.0 <= mm <= MAX_MISALIGN_MM):
            raise ValueError(f"--tool-misalign: MM must be within 0..{MAX_MISALIGN_MM:g}, got {mm:g}")
        if not (math.isfinite(deg) and 0.0 <= deg <= MAX_MISALIGN_DEG):
            raise ValueError(f"--tool-misalign: DEG must be within 0..{MAX_MISALIGN_DEG:g}, got {deg:g}")
        if not 0 <= self.seed < 2**32:
            raise ValueError(f"--tool-misalign: SEED must be within 0..{2**32 - 1}, got {self.seed}")

    @classmethod
    def parse(cls, text: str) -> ToolMisalign:
        """``MM,DEG[,SEED]`` as the flag gives it (ValueError naming the flag otherwise)."""
        parts = text.split(",")
        if len(parts) not in (2, 3):
            raise ValueError(f"--tool-misalign: expected MM,DEG[,SEED], got {text!r}")
        try:
            mm, deg = float(parts[0]), float(parts[1])
            seed = int(parts[2]) if len(parts) == 3 else 0
        except ValueError:
            raise ValueError(f"--tool-misalign: expected numbers MM,DEG[,SEED], got {text!r}") from None
        return cls(mm / 1e3, math.radians(deg), seed)

    def apply(self, model: mujoco.MjModel, scene: SceneModel) -> None:
        """Move every slot's site on ``model`` (the sim's own copy of the scene's)."""
        rng = np.random.default_rng([self.seed, 24])
        quat, turn = np.zeros(4), np.zeros(4)
        for ids in scene.tools.values():
            direction = rng.normal(size=3)
            axis = rng.normal(size=3)
            model.site_pos[ids.slot_site] += self.offset_m * direction / np.linalg.norm(direction)
            mujoco.mju_axisAngle2Quat(turn, axis / np.linalg.norm(axis), self.angle_rad)
            mujoco.mju_mulQuat(quat, turn, model.site_quat[ids.slot_site].copy())
            model.site_quat[ids.slot_site] = quat


def frame_misalignment(data: mujoco.MjData, site_a: int, site_b: int) -> tuple[float, float]:
    """(distance (m), angle (rad)) between two sites' frames in ``data`` (as last computed)."""
    distance = float(np.linalg.norm(data.site_xpos[site_a] - data.site_xpos[site_b]))
    r_ab = data.site_xmat[site_a].reshape(3, 3).T @ data.site_xmat[site_b].reshape(3, 3)
    angle = math.acos(min(1.0, max(-1.0, (float(np.trace(r_ab)) - 1.0) / 2.0)))
    return distance, angle


class ToolInterface:
    """The welds of ``data``: ``in_hand``, ``slots``, ``capture``/``stow`` within the capture envelope.

    Args:
        scene: the scene model (the tools' ids).
        model, data: the simulation's (``model`` may be the sim's own copy, its slots moved on purpose).
    """

    def __init__(self, scene: SceneModel, model: mujoco.MjModel, data: mujoco.MjData):
        self.scene, self.model, self.data = scene, model, data
        self.in_hand: str | None = DEFAULT_TOOL
        self.last: ToolMisalignment | None = None
        #: Counts every change (a capture, a stow, a reset): the telemetry is sent when it moves.
        self.version = 0

    def reset(self, in_hand: str | None = DEFAULT_TOOL) -> None:
        """Every tool at rest in its slot but ``in_hand`` (None: none), on the flange, for ``data``'s joints
        as they are (the sim's reset: ``DEFAULT_TOOL``)."""
        if in_hand is not None:
            tool_spec(in_hand)
        self.scene.place_tools(self.data, in_hand, self.model)
        self.in_hand, self.last = in_hand, None
        self.version += 1

    @property
    def slots(self) -> dict[str, str | None]:
        """Each slot: the tool stowed in it, or None (its tool is in hand)."""
        return {t.slot: (None if t.name == self.in_hand else t.name) for t in TOOLS}

    @property
    def tip_site(self) -> int:
        """The site of the tool tip in hand (D-H frame n); the flange's with none in hand."""
        return self.scene.wrist_site if self.in_hand is None else self.scene.tools[self.in_hand].tip_site

    def misalignment(self, tool: str, action: str) -> ToolMisalignment:
        """How far the frames a ``capture`` (the flange, the tool's mount) or a ``stow`` (the tool's mount,
        its slot) of ``tool`` would join are apart now, and whether that is inside the envelope."""
        ids = self.scene.tools[tool]
        other = self.scene.wrist_site if action == "capture" else ids.slot_site
        distance_m, angle_rad = frame_misalignment(self.data, other, ids.mount_site)
        within = distance_m <= CAPTURE_TOL_M and math.degrees(angle_rad) <= CAPTURE_TOL_DEG
        return ToolMisalignment(
            tool=tool, action=action, position_m=distance_m, angle_deg=math.degrees(angle_rad), within=within
        )

    def capture(self, tool: str) -> ToolMisalignment:
        """Take ``tool`` from its slot onto the flange (hold weld on, stow weld off), if inside the envelope;
        else ``CaptureRefused`` and nothing changes. ValueError for a tool unknown or not in its slot."""
        tool_spec(tool)
        if self.in_hand is not None:
            raise ValueError(f"the flange holds the {self.in_hand} already")
        return self._switch(tool, "capture", hold=True)

    def stow(self) -> ToolMisalignment:
        """Put the tool in hand into its slot (stow weld on, hold weld off), if inside the envelope; else
        ``CaptureRefused`` and nothing changes. ValueError with none in hand."""
        if self.in_hand is None:
            raise ValueError("no tool in hand to stow")
        return self._switch(self.in_hand, "stow", hold=False)

    def _switch(self, tool: str, action: str, hold: bool) -> ToolMisalignment:
        found = self.last = self.misalignment(tool, action)
        self.version += 1
        if not found.within:
            raise CaptureRefused(found)
        ids = self.scene.tools[tool]
        self.data.eq_active[ids.hold_eq] = hold
        self.data.eq_active[ids.stow_eq] = not hold
        self.in_hand = tool if hold else None
        return found

    def telemetry(self) -> ToolState:
        """``P/tm/tool`` now (``seq`` and ``stamp`` set when queued)."""
        return ToolState(in_hand=self.in_hand, slots=self.slots, misalignment=self.last)
