"""The arm's tools and the box they stow in, in one table (as ``era_common.cameras`` is for cameras).

Every tool is a body of its own in the model (``era_common/assets/build.py`` writes it from this
table), held either on the tool flange or in its slot of the tool box by a site-to-site weld
(``sim_server.tool_interface``), never floating.

Conventions, for every tool:
    * its body frame is its **mount frame**: the origin on the interface plate that mates with the
      tool flange, the axes those of D-H frame n (the flange's, ``era_common.kinematics``); held, the
      mount frame is the flange's (site ``wrist_ft``), so the tool's weight and load reach the wrist
      sensor through the weld;
    * its **tip** lies on the flange's axis, ``length_m`` beyond the flange along ``-x_n``, with the
      flange's axes: D-H frame n of the tool in hand is the tool's tip, and a tool changes only
      ``tool_length_m`` of the kinematics (the cutter's is the default: today's numbers);
    * stowed, the mount frame is its slot's frame (site ``slot_<slot>`` on the box); every slot has the
      same orientation (``TOOL_BOX.world_R_slot``): the tool hangs tip down into the box.

World frame (= the arm base D-H frame 0), m, kg, rad unless a name says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from era_common.kinematics import CUTTER_LENGTH_M

#: The capture envelope of the tool interface: a weld is switched on (a capture, a stow) only when the
#: interface frames (the flange and the tool's mount, or the tool's mount and its slot) are within
#: both tolerances; the misalignment is the distance between their origins and the angle of the
#: rotation between them. Chosen here, after the alignment guides of tool changers (cone and pin
#: lead-ins take a few millimetres and degrees): 5 mm and 2 degrees.
CAPTURE_TOL_M = 0.005
CAPTURE_TOL_DEG = 2.0

#: The tool in hand at start-up and after every reset.
DEFAULT_TOOL = "cutter"

#: What a tool can do (``P/sim/info`` ``tools[].capabilities``): the commands that need it check it.
CUT, GRASP, INSPECT = "cut", "grasp", "inspect"


@dataclass(frozen=True)
class ToolSpec:
    """One tool.

    Args:
        name: the wire name (``P/tc/tool``, ``P/tm/tool``, ``P/sim/info``) and the MJCF body's name.
        label: what a console calls it.
        slot: its slot in the tool box.
        mass_kg: its mass (kg); its inertia follows from its mesh at uniform density (``build.py``).
        length_m: flange to tip along ``-x_n`` (m): its ``tool_length_m``.
        capabilities: what it can do (``CUT``, ``GRASP``, ``INSPECT``).

    A camera a tool carries is an entry of the camera table (``era_common.cameras.CAMERAS``, its
    ``tool`` this tool's name): the inspector's ``inspector``.
    """

    name: str
    label: str
    slot: str
    mass_kg: float
    length_m: float
    capabilities: tuple[str, ...]

    @property
    def mount_site(self) -> str:
        """The MJCF site at the tool's mount frame (the welds' second site)."""
        return f"{self.name}_mount"

    @property
    def tip_site(self) -> str:
        """The MJCF site at the tool's tip (the cutter's keeps its name of before: ``tool_tip``)."""
        return "tool_tip" if self.name == "cutter" else f"{self.name}_tip"

    @property
    def hold_weld(self) -> str:
        """The MJCF weld that holds the tool on the flange."""
        return f"hold_{self.name}"

    @property
    def stow_weld(self) -> str:
        """The MJCF weld that holds the tool in its slot."""
        return f"stow_{self.name}"


#: The tools, in slot order. Masses: the cutter's is the seed's (Table 2.2); the others are chosen
#: here, of the order of RRM's hand tools (a few kg on Earth), light enough for the seed's gains.
#: The third tool is an inspection camera (after RRM's VIPIR borescope): once the blanket is cut and
#: folded back, the next step is to look at what is under it, which neither the cutter's nor the
#: end-effector's cameras can do closely; a wire cutter would repeat what the cutter already does.
TOOLS: tuple[ToolSpec, ...] = (
    ToolSpec("cutter", "MLI cutter", "slot1", 0.0192, CUTTER_LENGTH_M, (CUT,)),
    ToolSpec("gripper", "blanket tool", "slot2", 0.8, 0.30, (GRASP,)),
    ToolSpec("inspector", "inspection camera", "slot3", 0.5, 0.22, (INSPECT,)),
)

#: Wire names of the tools, in order.
TOOL_NAMES: tuple[str, ...] = tuple(t.name for t in TOOLS)
#: Slot names, in order.
SLOT_NAMES: tuple[str, ...] = tuple(t.slot for t in TOOLS)


def tool_spec(name: str) -> ToolSpec:
    """The tool called ``name``; ValueError naming the valid ones otherwise."""
    for tool in TOOLS:
        if tool.name == name:
            return tool
    raise ValueError(f"unknown tool {name!r}; valid: {', '.join(TOOL_NAMES)}")


def needs(capability: str, task: str, in_hand: str | None) -> str | None:
    """Why ``task`` (``"the cut"``) cannot run with ``in_hand`` (a tool's name or None): it needs a tool that
    can ``capability``; None when the tool in hand can. E.g. ``the cut needs the cutter; in hand: gripper``."""
    able = [t.name for t in TOOLS if capability in t.capabilities]
    if in_hand in able:
        return None
    return f"{task} needs the {' or the '.join(able)}; in hand: {in_hand or 'none'}"


def tool_length_m(name: str | None) -> float:
    """``tool_length_m`` of the kinematics with ``name`` in hand (m); 0 (frame n on the flange) with none."""
    return 0.0 if name is None else tool_spec(name).length_m


@dataclass(frozen=True)
class ToolBox:
    """The stowage box on the servicing satellite, carried by a strut from the bus's +X face.

    ``slot_positions_m`` are the slots' frames (where a stowed tool's mount, and the flange stowing
    it, are), world frame; ``yaw_rad`` turns every slot's ``y_n`` about world z from world x. The
    slots' ``x_n`` is world +z: the tool hangs tip down. Placed where the arm reaches it well with the
    seed's ±90° limits (every joint at least 0.25 rad inside them, the Jacobian's smallest singular
    value above 0.05): a tool's flange cannot come nearer than about 1.7 m to the arm base, so the box
    stands 2.5 m out from it, on the side away from the client (``era_common/assets/README.md``).
    """

    center_m: tuple[float, float, float]
    half_extent_m: tuple[float, float, float]
    slot_positions_m: dict[str, tuple[float, float, float]]
    yaw_rad: float

    @property
    def world_R_slot(self) -> np.ndarray:
        """The slots' orientation (3x3, world): ``x_n`` up, ``y_n`` at ``yaw_rad`` in the horizontal plane."""
        x = np.array([0.0, 0.0, 1.0])
        y = np.array([math.cos(self.yaw_rad), math.sin(self.yaw_rad), 0.0])
        return np.column_stack([x, y, np.cross(x, y)])

    def world_T_slot(self, slot: str) -> np.ndarray:
        """The nominal pose (4x4, world) of ``slot``'s frame."""
        world_T = np.eye(4)
        world_T[:3, :3] = self.world_R_slot
        world_T[:3, 3] = self.slot_positions_m[slot]
        return world_T


TOOL_BOX = ToolBox(
    center_m=(2.5, -1.15, -0.1),
    half_extent_m=(0.16, 0.42, 0.12),
    slot_positions_m={"slot1": (2.5, -0.9, 0.25), "slot2": (2.5, -1.15, 0.25), "slot3": (2.5, -1.4, 0.25)},
    yaw_rad=math.radians(60.0),
)
