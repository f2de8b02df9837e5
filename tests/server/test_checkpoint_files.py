"""The safetensors + JSON pair that every checkpoint here is."""

import pytest

from server.rl.checkpoint_files import MissingCheckpoint, read_pair_json


def test_each_kind_of_bad_pair_is_named(tmp_path):
    p = tmp_path / "c"
    with pytest.raises(MissingCheckpoint, match="needs c.json and c.safetensors") as e:
        read_pair_json(p, "x/1", "trunk")
    assert isinstance(e.value, FileNotFoundError) and isinstance(e.value, ValueError)
    (tmp_path / "c.safetensors").write_bytes(b"")
    (tmp_path / "c.json").write_text("{not json")
    with pytest.raises(ValueError, match="is not a trunk JSON"):
        read_pair_json(p, "x/1", "trunk")
    (tmp_path / "c.json").write_text('{"format": "y/1"}')
    with pytest.raises(ValueError, match="is not a x/1 checkpoint \\(format 'y/1'\\)"):
        read_pair_json(p, "x/1", "trunk")
    (tmp_path / "c.json").write_text('{"format": "x/1", "k": 2}')
    info, st = read_pair_json(p, "x/1", "trunk")
    assert info["k"] == 2 and st == tmp_path / "c.safetensors"


def test_a_learner_checkpoint_is_found_from_what_a_user_types(tmp_path):
    from server.rl.checkpoint_files import resolve_learner

    folder = tmp_path / "checkpoints" / "S"
    folder.mkdir(parents=True)
    for name in ("learner.json", "learner.safetensors", "learner.prev.json", "learner.prev.safetensors"):
        (folder / name).write_text("{}")
    stem = folder / "learner"
    for given in (stem, str(stem) + ".json", str(stem) + ".safetensors", folder, "S"):
        assert resolve_learner(given, data_dir=tmp_path) == stem, given
    assert resolve_learner(str(folder / "learner.prev.json"), data_dir=tmp_path) == folder / "learner.prev"
    with pytest.raises(MissingCheckpoint, match="no learner checkpoint at 'T'.*session id"):
        resolve_learner("T", data_dir=tmp_path)
    with pytest.raises(ValueError, match="the folder that holds it"):  # a ValueError too, for the CLIs
        resolve_learner(tmp_path / "nowhere", data_dir=tmp_path)
