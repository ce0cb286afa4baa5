"""Telecommand validation: every malformed command is rejected with a reason."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from era_common.wire import (
    CutAbortCommand,
    CutStartCommand,
    HeartbeatCommand,
    JointsCommand,
    Keys,
    Rejected,
    StopCommand,
    ToolPoseCommand,
    parse_link_update,
    parse_telecommand,
)
from era_common.wire.telecommands import DEFAULT_ANGULAR_SPEED_DPS, MAX_TELECOMMAND_BYTES

pytestmark = [pytest.mark.unit]

LOWER, UPPER = np.full(6, -np.pi / 2), np.full(6, np.pi / 2)

#: The start of a valid tool_pose payload of each path, to be closed with more fields.
TOOL_JOINT = b'{"position": [1, 2, 3], "wxyz": [1, 0, 0, 0], "path": "joint"'
TOOL_LINE = b'{"position": [1, 2, 3], "wxyz": [1, 0, 0, 0], "path": "line"'

#: (telecommand name, payload, fragment of the reason)
MALFORMED = [
    ("joints", b"not json", "not valid UTF-8 JSON"),
    ("joints", b"\xff\xfe", "not valid UTF-8 JSON"),
    ("joints", b"[1, 2, 3]", "must be a JSON object"),
    ("joints", b"{}", "missing field 'position'"),
    ("joints", b'{"position": [0, 0, 0]}', "list of 6 numbers, got a list of 3"),
    ("joints", b'{"position": "fast"}', "list of 6 numbers, got str"),
    ("joints", b'{"position": [0, 0, 0, 0, 0, "a"]}', "'position[5]' must be a number, got str"),
    ("joints", b'{"position": [0, 0, 0, 0, 0, true]}', "'position[5]' must be a number, got bool"),
    ("joints", b'{"position": [NaN, 0, 0, 0, 0, 0]}', "'position[0]' holds NaN or infinity"),
    ("joints", b'{"position": [-Infinity, 0, 0, 0, 0, 0]}', "'position[0]' holds NaN or infinity"),
    ("cut", b'{"action": "start", "start": [0, 0, 0], "end": [0, NaN, 0]}', "'end[1]' holds NaN"),
    ("joints", b'{"position": [1e999, 0, 0, 0, 0, 0]}', "NaN or infinity"),
    # An integer no float holds (float() raises OverflowError), and one past Python's digit limit.
    ("joints", b'{"seq": 7, "position": [1' + b"0" * 400 + b", 0, 0, 0, 0, 0]}", "401 digits: no float holds it"),
    ("joints", b'{"position": [1' + b"0" * 5000 + b", 0, 0, 0, 0, 0]}", "not valid UTF-8 JSON"),
    ("cut", b'{"action": "start", "start": [0, 0, 0], "end": [0, 0, 0], "speed": 1' + b"0" * 400 + b"}", "no float"),
    ("joints", b'{"stamp": 1' + b"0" * 400 + b', "position": [0, 0, 0, 0, 0, 0]}', "'stamp' holds an integer"),
    ("joints", b'{"position": [1e308, 0, 0, 0, 0, 0]}', "joint1=1e+308 not in [-1.571, 1.571]"),
    ("joints", b'{"position": [2.0, 0, 0, 0, 0, 0]}', "joint1=2 not in [-1.571, 1.571]"),
    ("joints", b'{"seq": "one", "position": [0, 0, 0, 0, 0, 0]}', "'seq' must be an integer"),
    ("joints", b'{"seq": -1, "position": [0, 0, 0, 0, 0, 0]}', "'seq' must be an integer in 0..9223372036854775807"),
    ("joints", b'{"seq": 1' + b"0" * 30 + b', "position": [0, 0, 0, 0, 0, 0]}', "'seq' must be an integer in"),
    ("joints", b'{"stamp": "now", "position": [0, 0, 0, 0, 0, 0]}', "'stamp' must be a number, got str"),
    ("joints", b'{"operator": 5, "position": [0, 0, 0, 0, 0, 0]}', "'operator' must be a printable string"),
    ("stop", b'{"operator": "a\\u0000b"}', "'operator' must be a printable string"),
    ("cut", b'{"action": "abort", "operator": ""}', "'operator' must be a printable string"),
    ("cut", b'{"action": "explode"}', "unknown cut action 'explode'; valid: start, abort, resume"),
    # tc/cut resume (docs/protocol.md): the hold it answers, a positive integer.
    ("cut", b'{"action": "resume"}', "missing field 'hold'"),
    ("cut", b'{"action": "resume", "hold": 0}', "'hold' must be an integer in 1.."),
    ("cut", b'{"action": "resume", "hold": -3}', "'hold' must be an integer in 1.."),
    ("cut", b'{"action": "resume", "hold": 1.5}', "'hold' must be an integer"),
    ("cut", b'{"action": "resume", "hold": true}', "'hold' must be an integer"),
    ("cut", b'{"action": "resume", "hold": "1"}', "'hold' must be an integer"),
    ("cut", b'{"action": "resume", "hold": 1' + b"0" * 30 + b"}", "'hold' must be an integer in 1.."),
    ("cut", b"{}", "unknown cut action NoneType"),
    ("cut", b'{"action": ["start"]}', "unknown cut action list"),
    ("cut", b'{"action": "start", "start": [0, 0, 0]}', "missing field 'end'"),
    ("cut", b'{"action": "start", "start": [0, 0], "end": [0, 0, 0]}', "list of 3 numbers"),
    ("cut", b'{"action": "start", "start": [0, 0, 0], "end": [0, 0, 0], "speed": "slow"}', "'speed' must be a number"),
    # tc/procedure (docs/protocol.md): the load's fields, then each step as the command it stands for.
    ("procedure", b'{"action": "start", "x": NaN}', "'x' holds NaN or infinity"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step"}', "missing field 'steps'"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": []}', "'steps' must hold 1..32 steps"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "full", "steps": [{"kind": "wait"}]}',
     "'autonomy' must be one of step, contact, anomaly"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": [' + b'{"kind": "wait"}, ' * 32
     + b'{"kind": "wait"}]}', "'steps' holds 33 items, more than 32"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": [{"kind": "zap"}]}',
     "steps[0]: unknown kind 'zap'; valid: cut, move, wait, tool_change, fold"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": [{"kind": "wait", "gate": 1}]}',
     "steps[0]: 'gate' must be true or false"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": [{"kind": "wait", "x": 1}]}',
     "steps[0]: a wait takes no fields, got x"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": [{"kind": "cut", "start": '
     b'[0, 0, 0]}]}',
     "steps[0]: missing field 'end'"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": [{"kind": "move", "joints": '
     b'[2, 0, 0, 0, 0, 0]}]}', "steps[0]: joint target outside the limits (rad): joint1=2 not in"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": [{"kind": "move", "position": '
     b'[1, 2, 3], "wxyz": [1, 0, 0, 0], "path": "line"}]}', "steps[0]: 'speed' is required for path 'line'"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": [{"kind": "fold", "flap": 1, '
     b'"angle_deg": 270}]}', "steps[0]: 'angle_deg' must be a number of degrees in (0, 180]"),
    ("procedure", b'{"action": "load", "name": "p", "autonomy": "step", "steps": [{"kind": "tool_change"}]}',
     "steps[0]: a tool_change takes 'tool'"),
    ("procedure", b'{"action": "go"}', "missing field 'hold'"),
    ("procedure", b'{"action": "skip", "hold": 0}', "'hold' must be an integer in 1.."),
    # tc/tool_pose (docs/protocol.md): each bad input names its field.
    ("tool_pose", b'{"position": [1, 2, 3], "wxyz": [1, 0, 0, 0.1], "path": "joint"}', "'wxyz' must be a unit quat"),
    ("tool_pose", b'{"position": [1, 2, 3], "wxyz": [0, 0, 0, 0], "path": "joint"}', "its norm is 0"),
    ("tool_pose", b'{"position": [1, 2, 3], "wxyz": [1, 0, 0], "path": "joint"}', "'wxyz' must be a list of 4"),
    ("tool_pose", b'{"position": [1, NaN, 3], "wxyz": [1, 0, 0, 0], "path": "joint"}', "'position[1]' holds NaN"),
    ("tool_pose", b'{"position": [1, 2, 3], "wxyz": [Infinity, 0, 0, 0], "path": "joint"}', "'wxyz[0]' holds NaN"),
    ("tool_pose", TOOL_LINE + b', "speed": NaN}', "'speed' holds NaN or infinity"),
    ("tool_pose", TOOL_LINE + b', "speed": 0.05, "angular_speed_dps": -Infinity}', "'angular_speed_dps' holds NaN"),
    ("tool_pose", TOOL_JOINT + b', "joints": [0, 0, NaN, 0, 0, 0]}', "'joints[2]' holds NaN or infinity"),
    ("tool_pose", TOOL_JOINT + b', "extra": [NaN]}', "'extra[0]' holds NaN or infinity"),
    ("tool_pose", TOOL_LINE + b"}", "'speed' is required for path 'line'"),
    ("tool_pose", TOOL_LINE + b', "speed": null}', "'speed' is required for path 'line'"),
    ("tool_pose", TOOL_LINE + b', "speed": 0.5}', "'speed' must be within 0.005..0.1, got 0.5"),
    ("tool_pose", TOOL_LINE + b', "speed": 0.001}', "'speed' must be within 0.005..0.1, got 0.001"),
    ("tool_pose", TOOL_LINE + b', "speed": 0.05, "angular_speed_dps": 30}', "'angular_speed_dps' must be within 0.1"),
    ("tool_pose", TOOL_LINE + b', "speed": 0.05, "joints": [0, 0, 0, 0, 0, 0]}', "'joints' is for path 'joint'"),
    ("tool_pose", b'{"position": [1, 2, 3], "wxyz": [1, 0, 0, 0], "path": "arc"}', "'path' must be one of joint, line"),
    ("tool_pose", b'{"position": [1, 2, 3], "wxyz": [1, 0, 0, 0]}', "missing field 'path'"),
    ("tool_pose", b'{"wxyz": [1, 0, 0, 0], "path": "joint"}', "missing field 'position'"),
    ("tool_pose", TOOL_JOINT + b', "joints": [2, 0, 0, 0, 0, 0]}', "'joints' outside the limits (rad): joint1=2 not"),
    ("tool_pose", TOOL_JOINT + b', "joints": [0, 0, 0]}', "'joints' must be a list of 6 numbers"),
    ("tool_pose", TOOL_JOINT + b', "speed": 0.05}', "'speed' is for path 'line' only"),
    ("tool_pose", TOOL_JOINT + b', "angular_speed_dps": 1}', "'angular_speed_dps' is for path 'line' only"),
    # tc/tool (docs/protocol.md, Tools): the action and a tool's name; which tools exist is checked onboard.
    ("tool", b'{"tool": "gripper"}', "unknown tool action NoneType; valid: change"),
    ("tool", b'{"action": "swap", "tool": "gripper"}', "unknown tool action 'swap'; valid: change"),
    ("tool", b'{"action": "change"}', "missing field 'tool'"),
    ("tool", b'{"action": "change", "tool": 3}', "'tool' must be a printable string of 1..64"),
    ("tool", b'{"action": "change", "tool": ""}', "'tool' must be a printable string of 1..64"),
    ("dance", b"{}", "unknown telecommand 'tc/dance'"),
    ("x" * 500, b"{}", "unknown telecommand 'tc/xxxxxxxx"),
    # A key P/tc/** matched that is not under P/tc/ (the bare P/tc, a wildcard put): rejected, not dropped.
    (None, b'{"action": "abort"}', "not a telecommand key; valid: tc/joints"),
    ("joints", b'{"position": ' + b"[" * 100_000 + b"]" * 100_000 + b"}", "exceeds"),
    ("joints", b"[" * 5000 + b"]" * 5000, "not valid UTF-8 JSON"),
]


@pytest.mark.parametrize(("name", "payload", "reason"), MALFORMED, ids=[m[2][:30] for m in MALFORMED])
def test_malformed_telecommands_are_rejected_with_a_reason(name, payload, reason):
    with pytest.raises(Rejected) as info:
        parse_telecommand(name, payload, LOWER, UPPER)
    assert reason in str(info.value)


def test_rejection_carries_the_seq_when_it_could_be_read():
    with pytest.raises(Rejected) as info:
        parse_telecommand("joints", b'{"seq": 41, "position": [9, 0, 0, 0, 0, 0]}', LOWER, UPPER)
    assert info.value.seq == 41
    with pytest.raises(Rejected) as info:
        parse_telecommand("joints", b'{"seq": 7, "position": [1' + b"0" * 400 + b", 0, 0, 0, 0, 0]}", LOWER, UPPER)
    assert info.value.seq == 7
    with pytest.raises(Rejected) as info:
        parse_telecommand(None, b'{"seq": 12, "position": [0, 0, 0, 0, 0, 0]}', LOWER, UPPER)
    assert info.value.seq == 12


def test_every_telecommand_carries_its_operator_and_only_a_stop_and_a_heartbeat_need_no_authority():
    for name, body in (
        ("joints", {"position": [0.0] * 6}),
        ("cut", {"action": "start", "start": [0, 0, 0], "end": [1, 0, 0]}),
        ("cut", {"action": "abort"}),
        ("cut", {"action": "resume", "hold": 1}),
        ("stop", {}),
        ("heartbeat", {}),
        ("tool_pose", {"position": [1, 2, 3], "wxyz": [1, 0, 0, 0], "path": "joint"}),
        ("procedure", {"action": "start"}),
        ("procedure", {"action": "go", "hold": 1}),
    ):
        cmd = parse_telecommand(name, json.dumps({"operator": "alice", **body}).encode(), LOWER, UPPER)
        assert cmd.operator == "alice"
        assert cmd.needs_authority is not isinstance(cmd, StopCommand | HeartbeatCommand)
        assert cmd.answered is not isinstance(cmd, HeartbeatCommand)  # a heartbeat is accepted silently


def test_valid_telecommands_parse():
    joints = parse_telecommand(
        "joints", json.dumps({"seq": 1, "stamp": 2.0, "position": [0.1] * 6}).encode(), LOWER, UPPER
    )
    assert isinstance(joints, JointsCommand) and joints.seq == 1 and joints.position_rad.tolist() == [0.1] * 6
    cut = parse_telecommand("cut", b'{"action": "start", "start": [1, 2, 3], "end": [4, 5, 6]}', LOWER, UPPER)
    assert isinstance(cut, CutStartCommand) and cut.speed_mps == 0.1
    assert isinstance(parse_telecommand("cut", b'{"action": "abort"}', LOWER, UPPER), CutAbortCommand)
    assert isinstance(parse_telecommand("stop", b"{}", LOWER, UPPER), StopCommand)
    line = parse_telecommand("tool_pose", TOOL_LINE + b', "speed": 0.02, "wxyz": [0.9999, 0, 0, 0]}', LOWER, UPPER)
    assert isinstance(line, ToolPoseCommand) and line.path == "line" and line.speed_mps == 0.02
    assert line.world_q_tool_wxyz == (1.0, 0.0, 0.0, 0.0)  # within 1e-3 of unit: normalised
    assert line.line_angular_speed_dps == DEFAULT_ANGULAR_SPEED_DPS and line.joints_rad is None
    joint = parse_telecommand("tool_pose", TOOL_JOINT + b', "joints": [0.1, 0, 0, 0, 0, 0]}', LOWER, UPPER)
    assert joint.path == "joint" and joint.joints_rad.tolist() == [0.1, 0, 0, 0, 0, 0] and joint.speed_mps is None


def test_payload_size_limit():
    assert MAX_TELECOMMAND_BYTES >= 1024
    with pytest.raises(Rejected, match="exceeds"):
        parse_telecommand("stop", b" " * (MAX_TELECOMMAND_BYTES + 1), LOWER, UPPER)


def test_link_update_validation():
    assert parse_link_update(b'{"up_delay_s": 0.5}') == {"up_delay_s": 0.5}
    for bad, reason in [
        (b'{"up": 1}', "unknown link field(s) 'up'"),
        (b'{"loss": 3}', "'loss' must be within 0..1, got 3"),
        (b'{"down_delay_s": -1}', "'down_delay_s' must be within 0..3600 s, got -1"),
        (b'{"up_delay_s": 3601}', "'up_delay_s' must be within 0..3600 s, got 3601"),
        (b'{"up_delay_s": 1e308}', "within 0..3600 s, got 1e+308"),
        (b'{"up_delay_s": 1' + b"0" * 400 + b"}", "no float holds it"),
        (b'{"jitter_s": NaN}', "NaN or infinity"),
        (b'{"jitter_s": true}', "must be a number, got bool"),
    ]:
        with pytest.raises(Rejected, match=re.escape(reason)):
            parse_link_update(bad)


def test_keys_follow_the_prefix():
    k = Keys("fleet/arm2")
    assert k.joint_states == "fleet/arm2/tm/joint_states"
    assert k.camera("tool") == "fleet/arm2/tm/camera/tool"
    assert k.tc_name("fleet/arm2/tc/joints") == "joints"
    with pytest.raises(ValueError, match="invalid key prefix"):
        Keys("era/*")
