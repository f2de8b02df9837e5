"""Zenoh helpers: config, settings from the environment, and a real loopback round trip."""

import json
import queue

import numpy as np
import pydantic
import pytest
import zenoh

from protocol import bus
from navren_testing import free_port, wait_until
from protocol.bus import BusSettings, open_session, zenoh_config
from protocol.codec import DEFAULT_MAX_BYTES, decode, encode
from protocol.keys import Keys
from protocol.messages import Observation, Pose


def get(conf: zenoh.Config, key: str):
    return json.loads(conf.get_json(key))




# --------------------------------------------------------------------------- zenoh_config

@pytest.mark.parametrize("mode", ["client", "peer", "router"])
def test_zenoh_config_multicast_off_and_mode(mode):
    conf = zenoh_config(mode)
    assert get(conf, "mode") == mode
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "connect/endpoints") == []
    assert get(conf, "listen/endpoints") == []


def test_zenoh_config_client_endpoints_and_timeout():
    conf = zenoh_config("client", connect=["tcp/10.0.0.5:7447", "tcp/127.0.0.1:7448"])
    assert get(conf, "connect/endpoints") == ["tcp/10.0.0.5:7447", "tcp/127.0.0.1:7448"]
    assert get(conf, "listen/endpoints") == []
    assert get(conf, "connect/timeout_ms") == -1  # a client waits for its router


def test_zenoh_config_router_listens():
    conf = zenoh_config("router", listen=["tcp/0.0.0.0:7447"])
    assert get(conf, "mode") == "router"
    assert get(conf, "listen/endpoints") == ["tcp/0.0.0.0:7447"]
    assert get(conf, "connect/endpoints") == []
    assert get(conf, "scouting/multicast/enabled") is False


def test_zenoh_config_peer_connects_and_listens():
    conf = zenoh_config("peer", connect=("tcp/127.0.0.1:7447",), listen=("tcp/127.0.0.1:7450",))
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7450"]
    assert get(conf, "connect/timeout_ms") != -1  # only clients wait forever


# --------------------------------------------------------------------------- BusSettings

@pytest.fixture
def clean_env(monkeypatch):
    for var in ("NAVREN_ROUTER", "NAVREN_PREFIX", "NAVREN_MODE", "NAVREN_LISTEN", "NAVREN_MAX_PAYLOAD_BYTES"):
        monkeypatch.delenv(var, raising=False)
    return monkeypatch


def test_bus_settings_defaults(clean_env):
    s = BusSettings()
    assert s.prefix == "navren"
    assert s.mode == "client"
    assert s.router == "tcp/127.0.0.1:7447"
    assert s.listen == []
    assert s.max_payload_bytes == DEFAULT_MAX_BYTES
    assert s.keys == Keys("navren")


def test_bus_settings_from_env(clean_env):
    clean_env.setenv("NAVREN_ROUTER", "tcp/192.168.1.10:7999")
    clean_env.setenv("NAVREN_PREFIX", "lab/a")
    clean_env.setenv("NAVREN_MODE", "peer")
    clean_env.setenv("NAVREN_LISTEN", '["tcp/0.0.0.0:7450"]')
    clean_env.setenv("NAVREN_MAX_PAYLOAD_BYTES", "2048")
    s = BusSettings()
    assert s.router == "tcp/192.168.1.10:7999"
    assert s.prefix == "lab/a"
    assert s.mode == "peer"
    assert s.listen == ["tcp/0.0.0.0:7450"]
    assert s.max_payload_bytes == 2048
    assert s.keys.obs("d1") == "lab/a/vehicle/d1/obs"


def test_bus_settings_explicit_arguments_win(clean_env):
    clean_env.setenv("NAVREN_ROUTER", "tcp/192.168.1.10:7999")
    s = BusSettings(router="tcp/127.0.0.1:1")
    assert s.router == "tcp/127.0.0.1:1"


def test_bus_settings_ignores_unrelated_env(clean_env):
    clean_env.setenv("NAVREN_SOMETHING_ELSE", "x")
    assert BusSettings().prefix == "navren"


def test_bus_settings_validation(clean_env):
    clean_env.setenv("NAVREN_MODE", "satellite")
    with pytest.raises(pydantic.ValidationError):
        BusSettings()
    clean_env.setenv("NAVREN_MODE", "client")
    clean_env.setenv("NAVREN_MAX_PAYLOAD_BYTES", "100")
    with pytest.raises(pydantic.ValidationError):
        BusSettings()


def test_bus_settings_bad_prefix_fails_at_keys(clean_env):
    clean_env.setenv("NAVREN_PREFIX", "bad/*")
    with pytest.raises(ValueError, match="prefix"):
        _ = BusSettings().keys


# --------------------------------------------------------------------------- loopback

@pytest.mark.bus  # a router and two clients, in this process
@pytest.mark.timeout(30)
def test_loopback_observation_through_router(clean_env):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = Keys("test/loopback")
    sessions = []
    try:
        sessions.append(open_session(BusSettings(mode="router", router=endpoint)))
        sub_side = open_session(BusSettings(mode="client", router=endpoint))
        sessions.append(sub_side)
        pub_side = open_session(BusSettings(mode="client", router=endpoint))
        sessions.append(pub_side)

        got: queue.Queue = queue.Queue()

        def on_sample(sample):
            att = sample.attachment.to_bytes() if sample.attachment is not None else None
            got.put((str(sample.key_expr), sample.payload.to_bytes(), att))

        sub = sub_side.declare_subscriber(keys.obs("d1"), on_sample)
        pub = pub_side.declare_publisher(keys.obs("d1"))
        # A fresh publisher drops what it puts until it learns of a subscriber: wait for it.
        wait_until(lambda: pub.matching_status.matching, 10, "the subscriber on the router")

        frame = np.random.default_rng(3).integers(0, 256, size=(24, 32, 3), dtype=np.uint8)
        depth = np.linspace(0.0, 9.0, 24 * 32, dtype=np.float32).reshape(24, 32)
        obs = Observation(vehicle="d1", seq=42, cmd_seq=41, t_capture_ns=123_456_789, t_send_ns=5,
                          width=32, height=24, collided=False, pose=Pose(x=1, y=2, z=1, yaw_deg=30),
                          frame=frame, depth=depth)
        payload, att = encode(obs, frame_encoding="rgb8")
        pub.put(payload, attachment=att)

        key, p2, a2 = got.get(timeout=5.0)
        assert key == keys.obs("d1")
        assert keys.vehicle_of(key) == "d1"
        assert p2 == payload and a2 == att
        out = decode(p2, a2, expect=Observation)
        assert out.model_dump() == obs.model_dump()
        np.testing.assert_array_equal(out.frame, frame)
        assert np.max(np.abs(out.depth - depth)) <= 0.0005 + 1e-5

        # the bus.put helper encodes for us (JPEG by default)
        bus.put(pub, obs.model_copy(update={"seq": 43}))
        key, p3, a3 = got.get(timeout=5.0)
        out = decode(p3, a3, expect=Observation)
        assert out.seq == 43
        assert json.loads(a3)["parts"][0]["encoding"] == "jpeg"
        assert out.frame.shape == (24, 32, 3)

        # nothing else arrived
        with pytest.raises(queue.Empty):
            got.get(timeout=0.2)
        sub.undeclare()
        pub.undeclare()
    finally:
        for s in reversed(sessions):
            s.close()
