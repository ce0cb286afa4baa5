"""Telecommand validation: every malformed command is rejected with a reason."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim_server.protocol import (
    MAX_TELECOMMAND_BYTES,
    CutAbortCommand,
    CutStartCommand,
    JointsCommand,
    Keys,
    Rejected,
    StopCommand,
    parse_link_update,
    parse_telecommand,
)

LOWER, UPPER = np.full(6, -np.pi / 2), np.full(6, np.pi / 2)

#: (telecommand name, payload, fragment of the reason)
MALFORMED = [
    ("joints", b"not json", "not valid UTF-8 JSON"),
    ("joints", b"\xff\xfe", "not valid UTF-8 JSON"),
    ("joints", b"[1, 2, 3]", "must be a JSON object"),
    ("joints", b"{}", "missing field 'position'"),
    ("joints", b'{"position": [0, 0, 0]}', "list of 6 numbers, got a list of 3"),
    ("joints", b'{"position": "fast"}', "list of 6 numbers, got str"),
    ("joints", b'{"position": [0, 0, 0, 0, 0, "a"]}', "only numbers"),
    ("joints", b'{"position": [0, 0, 0, 0, 0, true]}', "only numbers"),
    ("joints", b'{"position": [NaN, 0, 0, 0, 0, 0]}', "'position' holds NaN or infinity"),
    ("joints", b'{"position": [-Infinity, 0, 0, 0, 0, 0]}', "'position' holds NaN or infinity"),
    ("cut", b'{"action": "start", "start": [0, 0, 0], "end": [0, NaN, 0]}', "'end' holds NaN"),
    ("joints", b'{"position": [1e999, 0, 0, 0, 0, 0]}', "NaN or infinity"),
    ("joints", b'{"position": [2.0, 0, 0, 0, 0, 0]}', "joint1=2.0000 not in [-1.5708, 1.5708]"),
    ("joints", b'{"seq": "one", "position": [0, 0, 0, 0, 0, 0]}', "'seq' must be an integer"),
    ("joints", b'{"stamp": "now", "position": [0, 0, 0, 0, 0, 0]}', "'stamp' must be a finite number"),
    ("cut", b'{"action": "explode"}', "unknown cut action 'explode'; valid: start, abort"),
    ("cut", b"{}", "unknown cut action None"),
    ("cut", b'{"action": "start", "start": [0, 0, 0]}', "missing field 'end'"),
    ("cut", b'{"action": "start", "start": [0, 0], "end": [0, 0, 0]}', "list of 3 numbers"),
    ("cut", b'{"action": "start", "start": [0, 0, 0], "end": [0, 0, 0], "speed": "slow"}', "finite number"),
    ("dance", b"{}", "unknown telecommand 'tc/dance'"),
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


def test_valid_telecommands_parse():
    joints = parse_telecommand(
        "joints", json.dumps({"seq": 1, "stamp": 2.0, "position": [0.1] * 6}).encode(), LOWER, UPPER
    )
    assert isinstance(joints, JointsCommand) and joints.seq == 1 and joints.position_rad.tolist() == [0.1] * 6
    cut = parse_telecommand("cut", b'{"action": "start", "start": [1, 2, 3], "end": [4, 5, 6]}', LOWER, UPPER)
    assert isinstance(cut, CutStartCommand) and cut.speed_mps == 0.1
    assert isinstance(parse_telecommand("cut", b'{"action": "abort"}', LOWER, UPPER), CutAbortCommand)
    assert isinstance(parse_telecommand("stop", b"{}", LOWER, UPPER), StopCommand)


def test_payload_size_limit():
    assert MAX_TELECOMMAND_BYTES >= 1024
    with pytest.raises(Rejected, match="exceeds"):
        parse_telecommand("stop", b" " * (MAX_TELECOMMAND_BYTES + 1), LOWER, UPPER)


def test_link_update_validation():
    assert parse_link_update(b'{"up_delay_s": 0.5}') == {"up_delay_s": 0.5}
    for bad, reason in [
        (b'{"up": 1}', "unknown link field"),
        (b'{"loss": 3}', "within 0..1"),
        (b'{"down_delay_s": -1}', ">= 0"),
        (b'{"jitter_s": NaN}', "finite number"),
    ]:
        with pytest.raises(Rejected, match=reason):
            parse_link_update(bad)


def test_keys_follow_the_prefix():
    k = Keys("fleet/arm2")
    assert k.joint_states == "fleet/arm2/tm/joint_states"
    assert k.camera("tool") == "fleet/arm2/tm/camera/tool"
    assert k.tc_name("fleet/arm2/tc/joints") == "joints"
    with pytest.raises(ValueError, match="invalid key prefix"):
        Keys("era/*")
