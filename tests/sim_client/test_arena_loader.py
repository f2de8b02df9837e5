"""Arena files: bad ones are refused with an ArenaError naming the file and the field."""

import copy
import json

import pytest

from sim_client.arena import Arena, ArenaError, arena_names, load_arena

GOOD = {
    "name": "tiny",
    "flight_height": 1.0,
    "walls": [{"from": [0, 0], "to": [3, 0], "height": 2.5, "thickness": 0.1, "color": [0.5, 0.5, 0.5]}],
    "objects": [
        {"kind": "box", "center": [1, 1, 0.5], "size": [0.5, 0.5, 1.0], "yaw_deg": 30},
        {"kind": "cylinder", "center": [2, 1, 0.5], "radius": 0.2, "height": 1.0},
    ],
    "starts": [{"xy": [0.5, 0.5], "yaw_deg": 90}],
}


def write(tmp_path, data, name="arena.json"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return path


def mutated(fn):
    data = copy.deepcopy(GOOD)
    fn(data)
    return data


def refused(path) -> str:
    with pytest.raises(ArenaError) as e:
        load_arena(path)
    msg = str(e.value)
    assert str(path) in msg, f"message does not name the file: {msg}"
    return msg


def test_good_file_loads_by_path(tmp_path):
    path = write(tmp_path, GOOD)
    for arg in (path, str(path)):
        a = load_arena(arg)
        assert isinstance(a, Arena)
        assert a.name == "tiny" and a.flight_height == 1.0
        assert a.walls[0].from_ == [0, 0] and a.walls[0].glass is False
        assert [o.kind for o in a.objects] == ["box", "cylinder"]
        assert a.starts[0].yaw_deg == 90


def test_good_file_without_json_suffix_loads(tmp_path):
    path = write(tmp_path, GOOD, name="arena.txt")
    assert load_arena(path).name == "tiny"


def test_invalid_json(tmp_path):
    msg = refused(write(tmp_path, '{"name": "x", '))
    assert "JSON" in msg


def test_non_utf8_file(tmp_path):
    path = tmp_path / "latin.json"
    path.write_bytes(b'{"name": "caf\xe9"}')
    refused(path)


@pytest.mark.parametrize("field, fn", [
    ("starts", lambda d: d.pop("starts")),
    ("starts", lambda d: d.update(starts=[])),
    ("walls.0.height", lambda d: d["walls"][0].update(height=-1.0)),
    ("walls.0.thickness", lambda d: d["walls"][0].update(thickness=0)),
    ("flight_height", lambda d: d.update(flight_height=0)),
    ("objects.0", lambda d: d["objects"][0].update(kind="sphere")),
    ("walls.0.colour", lambda d: d["walls"][0].update(colour=[1, 1, 1])),
    ("wheels", lambda d: d.update(wheels=4)),
    ("walls.0.color.1", lambda d: d["walls"][0].update(color=[0.5, 1.5, 0.5])),
    ("floor_color.0", lambda d: d.update(floor_color=[-0.1, 0.5, 0.5])),
    ("walls.0.color", lambda d: d["walls"][0].update(color=[0.5, 0.5])),
    ("starts.0.xy", lambda d: d["starts"][0].update(xy=[1, 2, 3])),
    ("objects.1.cylinder.radius", lambda d: d["objects"][1].update(radius=-0.2)),
], ids=lambda v: v if isinstance(v, str) else "")
def test_bad_field_is_named(tmp_path, field, fn):
    msg = refused(write(tmp_path, mutated(fn)))
    assert f"'{field}'" in msg, msg


def test_negative_wall_height_message(tmp_path):
    msg = refused(write(tmp_path, mutated(lambda d: d["walls"][0].update(height=-2.0))))
    assert "walls.0.height" in msg and "greater than 0" in msg


def test_unknown_object_kind_message_lists_kinds(tmp_path):
    msg = refused(write(tmp_path, mutated(lambda d: d["objects"][0].update(kind="sphere"))))
    assert "sphere" in msg and "box" in msg and "cylinder" in msg


def test_several_problems_are_counted(tmp_path):
    def two(d):
        d["walls"][0]["height"] = -1
        d.pop("starts")
    msg = refused(write(tmp_path, mutated(two)))
    assert "1 more" in msg


def test_nan_is_refused(tmp_path):
    msg = refused(write(tmp_path, json.dumps(GOOD).replace('"flight_height": 1.0', '"flight_height": NaN')))
    assert "flight_height" in msg


def test_json_not_an_object(tmp_path):
    refused(write(tmp_path, "[1, 2, 3]"))


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.json"
    msg = refused(path)
    assert "no such" in msg


def test_directory_is_refused(tmp_path):
    (tmp_path / "dir.json").mkdir()
    refused(tmp_path / "dir.json")


def test_unknown_shipped_name_lists_known_names():
    with pytest.raises(ArenaError) as e:
        load_arena("no_such_arena")
    msg = str(e.value)
    assert "no_such_arena" in msg
    for name in ("hallway", "sc_room"):
        assert name in msg


def test_shipped_names():
    names = arena_names()
    assert {"hallway", "sc_room"} <= set(names)
    for n in names:
        assert load_arena(n).name == n


def test_arena_error_is_a_value_error():
    assert issubclass(ArenaError, ValueError)
