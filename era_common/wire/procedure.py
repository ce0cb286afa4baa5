"""``P/tc/procedure``: a servicing procedure the arm runs onboard, stopping at gates and on anomalies.

A procedure is a named list of steps, each a JSON object with its ``kind`` and that kind's fields, and
optionally ``"gate": true`` (hold before it until the ground says ``go``):

* ``{"kind": "cut", "start", "end", "speed"?}``: the autonomous cut, fields as ``P/tc/cut`` start;
* ``{"kind": "move", "position", "wxyz", "path", ...}``: a tool pose, fields as ``P/tc/tool_pose``;
  or ``{"kind": "move", "joints"}``: a joint move, as ``P/tc/joints`` (``position`` there);
* ``{"kind": "wait"}``: a gate and nothing else;
* ``{"kind": "tool_change", "tool"}`` and ``{"kind": "fold", "edge" | "flap", "angle_deg"}`` (as
  ``P/tc/fold``): the tools' and the blanket flaps'. A fold names a flap the procedure's own cuts free by
  its free ``edge``: the load checks that the cuts before it free one with that edge.

Each step is checked here as the command it stands for would be (its own field checks, the joint
limits), so a step's reason reads as that command's, prefixed with the step (``steps[2]: 'speed' must
be within 0.005..0.1``). What only the arm can tell (reach, clearance, from where the previous step
leaves it) is checked onboard when the procedure is loaded and again when it starts.

The actions: ``load`` (``name``, ``steps``, ``autonomy``), ``start``, ``go`` and ``skip`` (each naming the
hold it answers: ``hold``), ``abort``. ``autonomy``: where the arm adds gates itself: ``step`` (before
every step), ``contact`` (before every step that touches the client or a tool: cut, tool_change,
fold), ``anomaly`` (none: it stops only on anomalies).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal

from era_common.wire.codec import Bounds, wire
from era_common.wire.common import HoldId, Name
from era_common.wire.telecommands import (
    MAX_FOLD_DEG,
    TELECOMMANDS,
    UPLINK,
    CutStartCommand,
    FoldCommand,
    JointLimits,
    JointsCommand,
    Rejected,
    TelecommandMessage,
    ToolPoseCommand,
    check,
    shown,
)

#: The most steps a procedure holds: the flap procedure is 5 to 7; 32 leaves room and bounds a load's work.
MAX_STEPS = 32
Autonomy = Literal["step", "contact", "anomaly"]
AUTONOMY_LEVELS: tuple[str, ...] = ("step", "contact", "anomaly")
#: The step kinds, and those that touch the client or a tool (``autonomy`` ``contact`` gates them).
STEP_KINDS = ("cut", "move", "wait", "tool_change", "fold")
CONTACT_KINDS = frozenset({"cut", "tool_change", "fold"})


@dataclass(frozen=True)
class Step:
    """One checked step: its ``kind``, whether the sender gated it, the command it stands for (``cut``:
    ``CutStartCommand``; ``move``: ``ToolPoseCommand`` or ``JointsCommand``; ``fold``: ``FoldCommand``; None
    for the others) and its
    raw fields (``tool_change``'s ``tool``, ``fold``'s edge and angle)."""

    kind: str
    gate: bool
    command: TelecommandMessage | None
    fields: dict[str, Any]

    def touches(self) -> bool:
        """The step touches the client or a tool (``autonomy`` ``contact`` gates it)."""
        return self.kind in CONTACT_KINDS

    def describe(self) -> str:
        """A few words for events and the console: ``cut 0.350 m``, ``move (line)``, ``tool_change to gripper``."""
        if self.kind == "cut":
            cmd = self.command
            length = float(((cmd.end_m - cmd.start_m) ** 2).sum() ** 0.5)
            return f"cut {length:.3f} m at {cmd.speed_mps:g} m/s"
        if self.kind == "move":
            return "move (joints)" if isinstance(self.command, JointsCommand) else f"move ({self.command.path})"
        if self.kind == "tool_change":
            return f"tool_change to {self.fields['tool']}"
        if self.kind == "fold":
            return f"fold to {self.fields['angle_deg']:g}°"
        return "wait"


def _command(cls: type[TelecommandMessage], obj: dict, path: str, limits: JointLimits) -> TelecommandMessage:
    """``obj`` checked and parsed as ``cls`` (its reasons prefixed with ``path``)."""
    try:
        check(cls, obj, UPLINK)
        return cls.parse(obj, {"seq": None, "stamp": None, "operator": None}, limits)
    except Rejected as exc:
        raise Rejected(f"{path}: {exc}") from None


def parse_step(obj: Any, index: int, limits: JointLimits) -> Step:
    """One step of a ``load``; ``Rejected`` with the reason, naming the step (``steps[index]``)."""
    path = f"steps[{index}]"
    if not isinstance(obj, dict):
        raise Rejected(f"{path} must be an object, got {type(obj).__name__}")
    kind = obj.get("kind")
    if kind not in STEP_KINDS:
        what = f"'{shown(kind, 40)}'" if isinstance(kind, str) else type(kind).__name__
        raise Rejected(f"{path}: unknown kind {what}; valid: {', '.join(STEP_KINDS)}")
    gate = obj.get("gate", False)
    if not isinstance(gate, bool):
        raise Rejected(f"{path}: 'gate' must be true or false, got {type(gate).__name__}")
    fields = {k: v for k, v in obj.items() if k not in ("kind", "gate")}
    command: TelecommandMessage | None = None
    if kind == "cut":
        command = _command(CutStartCommand, {**fields, "action": "start"}, path, limits)
    elif kind == "move":
        if "joints" in fields and "position" not in fields:
            command = _command(JointsCommand, {"position": fields.pop("joints"), **fields}, path, limits)
        else:
            command = _command(ToolPoseCommand, fields, path, limits)
    elif kind == "wait":
        if fields:
            raise Rejected(f"{path}: a wait takes no fields, got {', '.join(sorted(shown(k, 40) for k in fields))}")
    elif kind == "tool_change":
        tool = fields.get("tool")
        if set(fields) != {"tool"} or not isinstance(tool, str) or not 0 < len(tool) <= 64 or not tool.isprintable():
            raise Rejected(f"{path}: a tool_change takes 'tool', a tool's name (1-64 printable characters)")
    else:  # fold: as P/tc/fold
        _check_fold(fields, path)
        command = _command(FoldCommand, fields, path, limits)
    return Step(kind=kind, gate=gate, command=command, fields=fields)


def _check_fold(fields: dict, path: str) -> None:
    angle = fields.get("angle_deg")
    if isinstance(angle, bool) or not isinstance(angle, int | float) or not 0 < angle <= MAX_FOLD_DEG:
        raise Rejected(f"{path}: 'angle_deg' must be a number of degrees in (0, {MAX_FOLD_DEG:g}]")
    edge, flap = fields.get("edge"), fields.get("flap")
    if (edge is None) == (flap is None):
        raise Rejected(f"{path}: a fold names its 'flap' (an id) or its free 'edge' [[u, v], [u, v]], one of them")
    if edge is not None and not (
        isinstance(edge, list)
        and len(edge) == 2
        and all(isinstance(p, list) and len(p) == 2 for p in edge)
        and all(isinstance(x, int | float) and not isinstance(x, bool) for p in edge for x in p)
    ):
        raise Rejected(f"{path}: 'edge' must be two points [[u, v], [u, v]] in blanket coordinates (m)")
    if flap is not None and (isinstance(flap, bool) or not isinstance(flap, int) or flap < 0):
        raise Rejected(f"{path}: 'flap' must be a flap's id, an integer >= 0")


@dataclass(frozen=True, kw_only=True)
class ProcedureLoadCommand(TelecommandMessage):
    """``P/tc/procedure`` load: upload a procedure (checked whole onboard before it is kept)."""

    key: ClassVar[str] = "procedure"
    action: ClassVar[str] = "load"

    action_name: Literal["load"] = wire("action", default="load")
    name: Name = wire(doc="the procedure's name")
    steps_json: Annotated[list[dict[str, Any]], Bounds(max_items=MAX_STEPS)] = wire(
        "steps", f"the steps, 1..{MAX_STEPS}: each {{kind, ...its fields, gate?}} (docs/protocol.md)"
    )
    autonomy: Autonomy = wire(
        doc="where the arm adds gates: step (before every step), contact (before steps touching the client "
        "or a tool), anomaly (none)"
    )

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> ProcedureLoadCommand:
        steps_of(obj["steps"], limits)  # every step checked now: the answer names the first bad one
        return cls(**header, name=obj["name"], steps_json=obj["steps"], autonomy=obj["autonomy"])


def steps_of(raw: list, limits: JointLimits) -> tuple[Step, ...]:
    """The checked steps of a ``load``'s ``steps``; ``Rejected`` naming the first bad one."""
    if not raw:
        raise Rejected(f"'steps' must hold 1..{MAX_STEPS} steps, got none")
    return tuple(parse_step(step, i, limits) for i, step in enumerate(raw))


def gated(steps: tuple[Step, ...], autonomy: str, index: int) -> bool:
    """Whether the arm holds before step ``index``: the sender's gate, a wait, or ``autonomy``'s."""
    step = steps[index]
    return step.gate or step.kind == "wait" or autonomy == "step" or (autonomy == "contact" and step.touches())


@dataclass(frozen=True, kw_only=True)
class ProcedureStartCommand(TelecommandMessage):
    """``P/tc/procedure`` start: run the loaded procedure (checked again from where the arm is)."""

    key: ClassVar[str] = "procedure"
    action: ClassVar[str] = "start"

    action_name: Literal["start"] = wire("action", default="start")


@dataclass(frozen=True, kw_only=True)
class ProcedureGoCommand(TelecommandMessage):
    """``P/tc/procedure`` go: answer the hold ``hold``: past a gate, on after an anomaly, or retry a failed step."""

    key: ClassVar[str] = "procedure"
    action: ClassVar[str] = "go"

    action_name: Literal["go"] = wire("action", default="go")
    hold: HoldId = wire(doc="the id of the hold it answers (P/tm/procedure's)")

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> ProcedureGoCommand:
        return cls(**header, hold=int(obj["hold"]))


@dataclass(frozen=True, kw_only=True)
class ProcedureSkipCommand(TelecommandMessage):
    """``P/tc/procedure`` skip: answer the hold ``hold`` by leaving its step out (a running cut retracts first)."""

    key: ClassVar[str] = "procedure"
    action: ClassVar[str] = "skip"

    action_name: Literal["skip"] = wire("action", default="skip")
    hold: HoldId = wire(doc="the id of the hold it answers (P/tm/procedure's)")

    @classmethod
    def parse(cls, obj: dict, header: dict, limits: JointLimits) -> ProcedureSkipCommand:
        return cls(**header, hold=int(obj["hold"]))


@dataclass(frozen=True, kw_only=True)
class ProcedureAbortCommand(TelecommandMessage):
    """``P/tc/procedure`` abort: abort the running step as it would be alone, and drop the rest."""

    key: ClassVar[str] = "procedure"
    action: ClassVar[str] = "abort"

    action_name: Literal["abort"] = wire("action", default="abort")


PROCEDURE_COMMANDS = (
    ProcedureLoadCommand,
    ProcedureStartCommand,
    ProcedureGoCommand,
    ProcedureSkipCommand,
    ProcedureAbortCommand,
)
# Into the contract's registry (this module builds on telecommands.py's classes, so it registers its
# own; ``era_common.wire`` imports it, so whoever imports the wire layer sees them registered).
for _registered in PROCEDURE_COMMANDS:
    TELECOMMANDS.register(_registered)
