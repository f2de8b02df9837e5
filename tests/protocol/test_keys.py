"""Key expressions of protocol v1 (docs/architecture.md, The wire contract) under the default and a custom prefix."""

import pytest
import zenoh

from protocol.keys import Keys

PREFIXES = ["navren", "lab/a"]


def expected(prefix: str) -> dict:
    return {
        "obs": f"{prefix}/vehicle/d1/obs",
        "cmd": f"{prefix}/vehicle/d1/cmd",
        "telemetry": f"{prefix}/vehicle/d1/telemetry",
        "info": f"{prefix}/vehicle/d1/info",
        "sim_reset": f"{prefix}/vehicle/d1/sim/reset",
        "sim_pose": f"{prefix}/vehicle/d1/sim/pose",
        "alive_vehicle": f"{prefix}/alive/vehicle/d1",
        "alive_server": f"{prefix}/alive/server/d1",
        "session_status": f"{prefix}/session/d1/status",
    }


VEHICLE_KEYS = ["obs", "cmd", "telemetry", "info", "sim_reset", "sim_pose"]


def test_default_prefix_is_navren():
    assert Keys().prefix == "navren"
    assert Keys().obs("d1") == "navren/vehicle/d1/obs"
    assert Keys() == Keys("navren")


@pytest.mark.parametrize("prefix", PREFIXES)
@pytest.mark.parametrize("fn", list(expected("x")))
def test_key_layout(prefix, fn):
    keys = Keys(prefix)
    key = getattr(keys, fn)("d1")
    assert key == expected(prefix)[fn]
    zenoh.KeyExpr(key)  # a valid Zenoh key expression


@pytest.mark.parametrize("prefix", PREFIXES)
def test_keys_are_distinct(prefix):
    keys = Keys(prefix)
    got = [getattr(keys, fn)("d1") for fn in expected(prefix)]
    assert len(set(got)) == len(got)


@pytest.mark.parametrize("prefix", PREFIXES)
def test_wildcard_defaults(prefix):
    keys = Keys(prefix)
    assert keys.alive_vehicle() == f"{prefix}/alive/vehicle/*"
    assert keys.alive_server() == f"{prefix}/alive/server/*"
    assert keys.session_status() == f"{prefix}/session/*/status"
    # the wildcards match the concrete keys and nothing of another kind
    assert zenoh.KeyExpr(keys.alive_vehicle()).intersects(zenoh.KeyExpr(keys.alive_vehicle("d7")))
    assert zenoh.KeyExpr(keys.alive_server()).intersects(zenoh.KeyExpr(keys.alive_server("srv-1")))
    assert zenoh.KeyExpr(keys.session_status()).intersects(zenoh.KeyExpr(keys.session_status("s9")))
    assert not zenoh.KeyExpr(keys.alive_vehicle()).intersects(zenoh.KeyExpr(keys.alive_server("d7")))


def test_prefixes_isolate_each_other():
    a, b = Keys("lab/a"), Keys("lab/b")
    assert not zenoh.KeyExpr(a.obs("d1")).intersects(zenoh.KeyExpr(b.obs("d1")))
    assert not zenoh.KeyExpr(a.alive_vehicle()).intersects(zenoh.KeyExpr(b.alive_vehicle("d1")))


def test_vehicle_ids_with_allowed_characters():
    keys = Keys()
    assert keys.obs("sim-1.a_B9") == "navren/vehicle/sim-1.a_B9/obs"


@pytest.mark.parametrize("prefix", ["", "/navren", "navren/", "/", "nav*", "a/**", "a$b", "a?b", "a#b", "$*"])
def test_invalid_prefix(prefix):
    with pytest.raises(ValueError, match="prefix"):
        Keys(prefix)


@pytest.mark.parametrize("vid", ["", "a/b", "/", "*", "**", "d$1", "d?", "d#", "$*"])
@pytest.mark.parametrize("fn", VEHICLE_KEYS)
def test_invalid_vehicle_id(fn, vid):
    with pytest.raises(ValueError, match="vehicle id"):
        getattr(Keys(), fn)(vid)


def test_keys_are_frozen():
    keys = Keys("lab/a")
    with pytest.raises((AttributeError, TypeError, ValueError)):  # frozen: dataclass or pydantic
        keys.prefix = "other"
    assert keys.prefix == "lab/a"


@pytest.mark.parametrize("prefix", PREFIXES)
@pytest.mark.parametrize("fn", VEHICLE_KEYS + ["alive_vehicle"])
def test_vehicle_of(prefix, fn):
    keys = Keys(prefix)
    for vid in ("d1", "sim-7", "a.b_c"):
        key = getattr(keys, fn)(vid)
        assert keys.vehicle_of(key) == vid
        assert keys.vehicle_of(zenoh.KeyExpr(key)) == vid  # a Zenoh KeyExpr works too


def test_vehicle_of_a_vehicle_named_vehicle():
    keys = Keys()
    assert keys.vehicle_of(keys.obs("vehicle")) == "vehicle"
    assert keys.vehicle_of(keys.alive_vehicle("vehicle")) == "vehicle"


@pytest.mark.parametrize("prefix", ["fleet/vehicle", "vehicle", "a/vehicle/b"])
def test_vehicle_of_with_prefix_containing_vehicle(prefix):
    keys = Keys(prefix)
    assert keys.vehicle_of(keys.obs("d1")) == "d1"
    assert keys.vehicle_of(keys.alive_vehicle("d2")) == "d2"
    assert keys.vehicle_of(keys.sim_reset("d3")) == "d3"


@pytest.mark.parametrize("key", ["navren/alive/server/s1", "navren/session/s1/status", "navren/vehicle", "",
                                 "navren/alive/vehicle"])
def test_vehicle_of_rejects_keys_without_vehicle(key):
    with pytest.raises(ValueError, match="no vehicle id"):
        Keys().vehicle_of(key)
