"""The docker/ topology on loopback, without docker: a router, the sim server and a console client.

The router is a Zenoh session in ``router`` mode opened from Python, configured from (a copy of)
``docker/router.json5`` with its endpoint moved to a free loopback port and its dictionary file to a
copy of ``docker/credentials.txt.example``. The sim server and the ``TeleopClient`` are Zenoh
*clients* built from ``docker/sim.json5`` and ``docker/console.json5`` as ``era-sim``/``era-console``
build them (``ZenohOptions(mode="client", config_file=...)``), connected to the router only. So the
placeholder credentials of the committed client configs are the ones checked here.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import zenoh

from console.client import TeleopClient
from era_common.link_settings import LinkSettings
from era_common.wire import Keys
from era_common.zenoh_session import ZenohOptions
from sim_server.server import ServerConfig, SimServer
from tests.helpers import free_port

pytestmark = [pytest.mark.process, pytest.mark.realtime]

DOCKER = Path(__file__).resolve().parent.parent / "docker"
UP, DOWN = 0.1, 0.1
CAMERA_W, CAMERA_H = 160, 120
# What a client whose credentials the router refuses gets from zenoh.open (client mode).
REFUSED = "Unable to connect to any of"


def config_copy(source: Path, destination: Path, values: dict) -> Path:
    """Write ``source`` (a Zenoh JSON5 config) to ``destination`` with ``values`` (key path -> JSON
    value) inserted, through ``zenoh.Config`` itself, so the copy is exactly what Zenoh read."""
    config = zenoh.Config.from_file(str(source))
    for key, value in values.items():
        config.insert_json5(key, json.dumps(value))
    destination.write_text(str(config))
    return destination


def client_options(endpoint: str, config_file: Path) -> ZenohOptions:
    """Options as ``era-console --mode client --connect ENDPOINT --zenoh-config FILE`` builds them."""
    return ZenohOptions(mode="client", connect=[endpoint], config_file=str(config_file))


@pytest.fixture(scope="module")
def topology(tmp_path_factory, scene):
    """Router (auth on) + sim server + console client on loopback; yields a dict of the parts."""
    tmp = tmp_path_factory.mktemp("router")
    dictionary = shutil.copy(DOCKER / "credentials.txt.example", tmp / "credentials.txt")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router_file = config_copy(
        DOCKER / "router.json5",
        tmp / "router.json5",
        {"listen/endpoints": [endpoint], "transport/auth/usrpwd/dictionary_file": str(dictionary)},
    )
    server_config = ServerConfig(
        link=LinkSettings(UP, DOWN),
        camera_width=CAMERA_W,
        camera_height=CAMERA_H,
        camera_fps=10,
        zenoh=client_options(endpoint, DOCKER / "sim.json5"),
    )
    with zenoh.open(zenoh.Config.from_file(str(router_file))) as router:
        server = SimServer(server_config, scene=scene)
        try:
            server.start()
            server.serve_in_thread()
            with (
                client_options(endpoint, DOCKER / "console.json5").open() as session,
                TeleopClient(session=session) as client,
            ):
                client.wait_for(lambda c: c.state() is not None, timeout=20)
                yield {"router": router, "endpoint": endpoint, "tmp": tmp, "session": session, "client": client}
        finally:
            server.stop()


def test_the_router_config_is_the_docker_one_on_loopback(topology):
    config = zenoh.Config.from_file(str(topology["tmp"] / "router.json5"))
    assert json.loads(config.get_json("mode")) == "router"
    assert json.loads(config.get_json("listen/endpoints")) == [topology["endpoint"]]
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("transport/auth/usrpwd/dictionary_file")).endswith("credentials.txt")


def test_the_console_is_a_client_of_the_router_and_of_nothing_else(topology):
    info = topology["session"].info
    assert [str(z) for z in info.routers_zid()] == [str(topology["router"].info.zid())]
    assert list(info.peers_zid()) == []
    sim_config = client_options(topology["endpoint"], DOCKER / "sim.json5").to_config()
    assert json.loads(sim_config.get_json("mode")) == "client"
    assert json.loads(sim_config.get_json("connect/endpoints")) == [topology["endpoint"]]


def test_joint_states_come_through_the_router_at_rate_and_with_the_down_delay(topology):
    client = topology["client"]
    ages = []

    def listener(kind, body):
        if kind == "joint_states":
            ages.append(time.time() - body["stamp"])

    client.add_listener(listener)
    try:
        client.wait_for(lambda c: len(ages) >= 50, timeout=10)
    finally:
        client.remove_listener(listener)
    state = client.state()
    assert state["name"] == [f"joint{i}" for i in range(1, 7)]
    assert len(state["position"]) == 6
    assert 0.7 * 50 < client.rate_hz("joint_states") < 1.2 * 50
    # age = down delay + physics pacing + two TCP hops through the router on loopback: never below
    # the delay, above it only by scheduling (loose, for a loaded 2-core machine)
    assert DOWN - 0.002 <= float(np.median(ages)) < DOWN + 0.06


def test_camera_frames_come_through_the_router(topology):
    client = topology["client"]
    client.wait_for(lambda c: c.latest_frame("tool") and c.latest_frame("base"), timeout=20)
    for name in ("tool", "base"):
        frame = client.latest_frame(name)
        image = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (CAMERA_H, CAMERA_W, 3)
        assert (frame.meta["width"], frame.meta["height"]) == (CAMERA_W, CAMERA_H)
        assert image.std() > 5  # not a blank image


def test_a_joint_telecommand_is_accepted_and_moves_the_arm(topology):
    client = topology["client"]
    q_goal = [0.15, -0.1, 0.1, 0.0, 0.1, 0.0]
    seq = client.move_joints(q_goal)
    event = client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=5)
    assert event["code"] == "accepted", event
    assert event["ref"]["key"] == "era/tc/joints"
    client.wait_for(lambda c: np.abs(np.array(c.state()["position"]) - q_goal).max() < 1e-3, timeout=20)


def test_the_control_plane_answers_through_the_router(topology):
    client = topology["client"]
    info = client.info()
    assert info["prefix"] == "era"
    assert {c["name"]: c["width"] for c in info["cameras"]} == dict.fromkeys(("tool", "base", "inspector"), CAMERA_W)
    assert info["link"] == {"up_delay_s": UP, "down_delay_s": DOWN, "jitter_s": 0.0, "loss": 0.0}
    client.set_link(jitter_s=0.01)
    client.wait_for(lambda c: c.link()["jitter_s"] == 0.01, timeout=5)
    client.set_link(jitter_s=0.0)
    client.wait_for(lambda c: c.link()["jitter_s"] == 0.0, timeout=5)
    client.move_joints([-0.2, 0, 0, 0, 0, 0])
    client.wait_for(lambda c: c.state()["position"][0] < -0.05, timeout=10)
    client.reset()
    client.wait_for(lambda c: abs(c.state()["position"][0]) < 1e-9 and c.state()["target"][0] == 0, timeout=10)


# -- authentication ---------------------------------------------------------------------------

CREDENTIALS = {
    "none": {"transport/auth/usrpwd/user": None, "transport/auth/usrpwd/password": None},
    "wrong password": {"transport/auth/usrpwd/password": "not-the-password"},
    "unknown user": {"transport/auth/usrpwd/user": "mallory"},
}


@pytest.mark.parametrize("credentials", list(CREDENTIALS))
def test_a_console_without_valid_credentials_cannot_open_its_session(topology, credentials):
    endpoint, tmp = topology["endpoint"], topology["tmp"]
    # Fail at once instead of retrying for the file's 10 s: the router answers, it refuses.
    fast = {"connect/timeout_ms": 0}
    good = config_copy(DOCKER / "console.json5", tmp / "good.json5", fast)
    bad = config_copy(DOCKER / "console.json5", tmp / "bad.json5", fast | CREDENTIALS[credentials])
    with TeleopClient(client_options(endpoint, good)) as control:  # the same file with the right ones opens
        control.wait_for(lambda c: c.state() is not None, timeout=10)
    with pytest.raises(zenoh.ZError, match=REFUSED):
        TeleopClient(client_options(endpoint, bad))


def test_a_sim_server_without_valid_credentials_cannot_join(topology, scene):
    bad = config_copy(
        DOCKER / "sim.json5",
        topology["tmp"] / "bad-sim.json5",
        {"connect/timeout_ms": 0} | CREDENTIALS["wrong password"],
    )
    impostor = SimServer(ServerConfig(cameras=False, zenoh=client_options(topology["endpoint"], bad)), scene=scene)
    try:
        with pytest.raises(zenoh.ZError, match=REFUSED):
            impostor.start()
    finally:
        impostor.stop()


def test_a_peer_without_credentials_neither_reads_telemetry_nor_commands_the_arm(topology):
    """A peer-mode session does open without a router (it does not exit on a failed connect), so it
    can try: it hears nothing and what it puts never reaches the arm."""
    client, keys = topology["client"], Keys("era")
    config = zenoh.Config.from_file(str(DOCKER / "console.json5"))
    for key, value in {
        "mode": "peer",
        "connect/endpoints": [topology["endpoint"]],
        "listen/endpoints": ["tcp/127.0.0.1:0"],
        "transport/auth/usrpwd/password": "not-the-password",
    }.items():
        config.insert_json5(key, json.dumps(value))
    q_held = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]  # away from home, so an intruder's reset would show
    client.wait_for_event("accepted", ref_seq=client.move_joints(q_held), timeout=5)
    heard = []
    marker = 424242
    with zenoh.open(config) as intruder:
        subscriber = intruder.declare_subscriber(keys.telemetry, heard.append)
        sent_s = time.time()
        intruder.put(keys.tc("joints"), json.dumps({"seq": marker, "stamp": sent_s, "position": [0.5, 0, 0, 0, 0, 0]}))
        # Long enough for the command to have reached the arm (UP) and its answer to be back (DOWN):
        # wait for telemetry sampled well after it would have acted, as seen by the real console.
        client.wait_for(lambda c: c.state()["stamp"] > sent_s + UP + 0.5, timeout=10)
        event_count = client.event_count
        reset_s = time.time()
        intruder.put(keys.sim_reset, b"{}")  # control plane: immediate, seen after DOWN
        client.wait_for(lambda c: c.state()["stamp"] > reset_s + 0.5, timeout=10)
        subscriber.undeclare()
        neighbours = list(intruder.info.routers_zid()) + list(intruder.info.peers_zid())
    assert heard == []
    assert [e for e in client.events() if (e.get("ref") or {}).get("seq") == marker] == []
    assert client.event_count == event_count
    assert client.state()["target"] == pytest.approx(q_held, abs=1e-12)
    assert neighbours == []  # it never had a session with the router
