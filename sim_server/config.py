"""``era-sim``'s settings (``ServerConfig``), checked when made; the CLI is built from its fields."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from era_common.cameras import DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX
from era_common.cut.force_band import ForceBandSettings
from era_common.link_settings import LinkSettings
from era_common.render_settings import RenderSettings
from era_common.wrench_settings import WrenchSettings
from era_common.zenoh_session import ZenohOptions
from sim_server.blanket_features import BlanketFeature
from sim_server.cutting_force import DEFAULT_MATERIAL, BlanketMaterial
from sim_server.procedure import LOST_GROUND_S
from sim_server.tool_interface import ToolMisalign

MAX_JOINT_OFFSET_RAD = np.radians(10.0)
#: ``--lost-ground`` (s): at least three heartbeats of one a second; at most ten minutes.
MIN_LOST_GROUND_S, MAX_LOST_GROUND_S = 3.0, 600.0  # a model error to study, not a different arm


@dataclass
class ServerConfig:
    """Settings of ``era-sim``; the CLI is built from these fields."""

    link: LinkSettings = field(default_factory=LinkSettings)
    speed: float = 1.0
    state_rate_hz: float = 50.0
    camera_fps: float = 15.0
    camera_width: int = DEFAULT_WIDTH_PX
    camera_height: int = DEFAULT_HEIGHT_PX
    cameras: bool = True
    #: The cameras' anti-aliasing and JPEG quality (``era-sim --camera-antialias --camera-jpeg-quality``).
    camera_render: RenderSettings = field(default_factory=RenderSettings)
    prefix: str = "era"
    zenoh: ZenohOptions = field(default_factory=lambda: ZenohOptions(mode="peer", listen=["tcp/127.0.0.1:7447"]))
    seed: int | None = None
    #: A deliberate onboard model error (``era-sim --joint-offset``): each joint's link angle minus its
    #: encoder reading (rad), unknown to the ground model (``sim_server.arm``). Zero: none.
    joint_offset_rad: tuple[float, ...] = (0.0,) * 6
    #: The wrist force/torque sensor: ``P/tm/wrench``'s rate, its noise and the onboard limit
    #: (``era-sim --wrench-*``). None: no sensor reading, no ``P/tm/wrench``, no limit (benchmarks).
    wrench: WrenchSettings | None = field(default_factory=WrenchSettings)
    #: The blanket's resistance to the blade (``sim_server.cutting_force``). None: the blade passes freely.
    blanket_material: BlanketMaterial | None = DEFAULT_MATERIAL
    #: Seams and hard points (``era-sim --blanket-feature``), onboard only: ``P/sim/info`` does not carry
    #: them, the ground learns of them through the wrist sensor (``sim_server.blanket_features``).
    blanket_features: tuple[BlanketFeature, ...] = ()
    #: The tool box's slots off their nominal poses on purpose (``era-sim --tool-misalign``), onboard only:
    #: the ground and the onboard planner aim at the nominal slots (``sim_server.tool_interface``). None: none.
    tool_misalign: ToolMisalign | None = None
    #: The cut's force anomaly detector (``era_common.cut.force_band``, ``sim_server.cut_monitor``): it
    #: holds a cut whose force leaves its band. None (``era-sim --cut-monitor off``): no holds. Needs
    #: the wrist sensor (``wrench``).
    cut_monitor: ForceBandSettings | None = field(default_factory=ForceBandSettings)
    #: A running procedure holds when the authority holder's heartbeat has not come for this long (s;
    #: ``era-sim --lost-ground``; ``sim_server.procedure``).
    lost_ground_s: float = LOST_GROUND_S

    def __post_init__(self):
        if not self.speed > 0:
            raise ValueError(f"speed must be > 0, got {self.speed}")
        if not 0 < self.state_rate_hz <= 500:
            raise ValueError(f"state rate must be within (0, 500] Hz, got {self.state_rate_hz}")
        if not MIN_LOST_GROUND_S <= self.lost_ground_s <= MAX_LOST_GROUND_S:
            low, high = MIN_LOST_GROUND_S, MAX_LOST_GROUND_S
            raise ValueError(f"--lost-ground must be within {low:g}..{high:g} s, got {self.lost_ground_s:g}")
        if not 0 < self.camera_fps <= 60:
            raise ValueError(f"camera fps must be within (0, 60], got {self.camera_fps}")
        offset = np.asarray(self.joint_offset_rad, dtype=float)
        if offset.shape != (6,) or not np.all(np.abs(offset) <= MAX_JOINT_OFFSET_RAD):
            raise ValueError(
                f"joint offsets must be 6 angles within ±{np.degrees(MAX_JOINT_OFFSET_RAD):g}° (rad), "
                f"got {self.joint_offset_rad!r}"
            )
