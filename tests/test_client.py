"""The SDK's typed control-plane replies (``era_client.TeleopClient``) against a real sim server, and
a reply without its message's shape refused with a reason."""

from __future__ import annotations

import json

import pytest
import zenoh

from era_client import BadReply, TeleopClient
from era_common.kinematics import JOINT_NAMES
from era_common.link_settings import LinkSettings
from era_common.wire import PROTOCOL_VERSION, ArmAuthority, AuthorityReply, AuthorityState, SimInfo
from era_common.zenoh_session import ZenohOptions
from tests.helpers import client_for, free_port, running_server

pytestmark = pytest.mark.realtime

LINK = LinkSettings(up_delay_s=0.03, down_delay_s=0.02, jitter_s=0.01, loss=0.0)


@pytest.fixture(scope="module")
def sim():
    """A real sim server (no cameras, a small link) and a client that has its telemetry."""
    with running_server(link=LINK, cameras=False) as (server, endpoint), client_for(endpoint) as client:
        client.wait_for(lambda c: c.state() is not None, timeout=30)
        yield server, endpoint, client


def test_sim_info_is_the_typed_sim_info_with_the_servers_values(sim):
    server, _endpoint, client = sim
    info = client.sim_info()
    assert isinstance(info, SimInfo)
    assert info.version == PROTOCOL_VERSION and info.prefix == "era"
    assert tuple(j.name for j in info.joints) == tuple(JOINT_NAMES)
    wire_joints = server.info()["joints"]
    assert [(j.lower_rad, j.upper_rad) for j in info.joints] == [(j["lower"], j["upper"]) for j in wire_joints]
    assert len(info.dh) == 6 and info.cameras == ()
    assert info.link == LINK and isinstance(info.link, LinkSettings)
    nobody = (ArmAuthority(arm="era", holder=None, since=None), ArmAuthority(arm="holder", holder=None, since=None))
    assert info.authority == AuthorityState(holder=None, since=None, arms=nobody)  # the first arm's, and per arm
    assert info.state_rate_hz == 50.0 and info.speed == 1.0
    assert client.info()["link"] == LINK.to_json()  # the dict form is still there, as scripts read it


def test_link_settings_is_the_typed_link(sim):
    _server, _endpoint, client = sim
    assert client.link_settings() == LINK
    assert client.link() == LINK.to_json()


def test_authority_replies_are_typed_claim_refusal_and_release(sim):
    _server, endpoint, client = sim
    nobody = ArmAuthority(arm="holder", holder=None, since=None)
    assert client.authority_state() == AuthorityState(
        holder=None, since=None, arms=(ArmAuthority(arm="era", holder=None, since=None), nobody)
    )
    claimed = client.request_authority("claim")
    assert isinstance(claimed, AuthorityReply)
    assert claimed.granted and claimed.holder == client.operator and claimed.since is not None
    era = ArmAuthority(arm="era", holder=client.operator, since=claimed.since)
    assert client.authority_state() == AuthorityState(holder=client.operator, since=claimed.since, arms=(era, nobody))
    with TeleopClient(ZenohOptions(mode="peer", connect=[endpoint]), operator="bob") as bob:
        refused = bob.request_authority("claim")
        assert not refused.granted and refused.holder == client.operator
        assert f"held by '{client.operator}'" in refused.message
    released = client.request_authority("release")
    assert released.granted and released.holder is None and released.since is None
    authority = client.authority()
    assert (authority["holder"], authority["since"]) == (None, None)  # the first arm's, as before two arms


@pytest.fixture
def fake_sim():
    """A session answering ``fake/sim/info`` and ``fake/sim/link`` with whatever ``replies`` holds, and
    a client on it."""
    replies: dict[str, dict] = {}
    session = ZenohOptions(mode="peer", listen=[f"tcp/127.0.0.1:{free_port()}"]).open()

    def answer(query: zenoh.Query) -> None:
        key = str(query.key_expr)
        query.reply(key, json.dumps(replies[key]).encode())

    queryables = [session.declare_queryable(key, answer) for key in ("fake/sim/info", "fake/sim/link")]
    try:
        with TeleopClient(session=session, prefix="fake") as client:
            yield replies, client
    finally:
        for queryable in queryables:
            queryable.undeclare()
        session.close()


def test_a_reply_without_its_messages_shape_is_a_bad_reply_naming_what_is_wrong(fake_sim):
    replies, client = fake_sim
    replies["fake/sim/info"] = {"version": "1.0", "prefix": "fake"}
    with pytest.raises(BadReply, match=r"SimInfo: missing field 'joints'"):
        client.sim_info()
    replies["fake/sim/link"] = LINK.to_json() | {"loss": 2.0}
    with pytest.raises(BadReply, match=r"LinkSettings: 'loss' must be within 0..1, got 2"):
        client.link_settings()
    replies["fake/sim/link"] = {"up_delay_s": 0.1}
    with pytest.raises(BadReply, match=r"LinkSettings: missing field 'down_delay_s'"):
        client.link_settings()
    replies["fake/sim/link"] = LINK.to_json() | {"jitter_s": float("nan")}
    with pytest.raises(BadReply, match=r"LinkSettings: 'jitter_s' is not finite"):
        client.link()  # the dict form is checked as well: nothing unchecked reaches a script
    replies["fake/sim/link"] = LINK.to_json()
    assert client.link_settings() == LINK


def test_console_client_still_exports_the_sdk():
    import console.client
    import era_client.client

    for name in console.client.__all__:
        assert getattr(console.client, name) is getattr(era_client.client, name), name
    assert console.client.TeleopClient is TeleopClient
