"""The compose files against the Compose specification's JSON schema (vendored, no network),
and every NAVREN_* variable they name against the project's settings classes."""

import copy
import json

import jsonschema
import pytest
from compose_file import COMPOSE, GPU, SCHEMA, env_names, load, variables

from protocol.bus import BusSettings
from server.cli.autotrain import AutoTrainSettings
from server.panel.settings import PanelSettings
from server.runtime.settings import FlightSettings
from sim_client.world import SimSettings

SETTINGS = (BusSettings, FlightSettings, PanelSettings, SimSettings, AutoTrainSettings)


@pytest.fixture(scope="module")
def validator():
    schema = json.loads(SCHEMA.read_text())
    jsonschema.Draft7Validator.check_schema(schema)
    return jsonschema.Draft7Validator(schema)


def errors(validator, doc) -> list[str]:
    return [f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in validator.iter_errors(doc)]


@pytest.mark.parametrize("path", [COMPOSE, GPU], ids=lambda p: p.name)
def test_compose_file_is_valid(validator, path):
    assert errors(validator, load(path)) == []


def test_the_schema_catches_mistakes(validator):
    doc = load()
    bad = copy.deepcopy(doc)
    bad["services"]["server"]["helthcheck"] = bad["services"]["server"].pop("healthcheck")
    assert any("helthcheck" in e for e in errors(validator, bad))
    bad = copy.deepcopy(doc)
    bad["services"]["trainer"]["depends_on"]["server"]["condition"] = "healthy"
    assert errors(validator, bad)


def test_every_service_has_a_healthcheck():
    for name, svc in load()["services"].items():
        assert svc.get("healthcheck", {}).get("test"), f"service {name} has no healthcheck"


def test_gpu_file_reserves_an_nvidia_gpu_for_the_server_only():
    gpu = load(GPU)["services"]
    assert set(gpu) == {"server"}
    (dev,) = gpu["server"]["deploy"]["resources"]["reservations"]["devices"]
    assert dev["driver"] == "nvidia" and "gpu" in dev["capabilities"] and dev["count"] == 1
    assert "deploy" not in load()["services"]["server"]  # without the file: the CPU


def navren_names(doc) -> set[str]:
    named = {v for v in variables(doc) if v.startswith("NAVREN_")}
    for svc in doc["services"].values():
        env = svc.get("environment") or {}
        keys = env if isinstance(env, dict) else [e.split("=", 1)[0] for e in env]
        named |= {k for k in keys if k.startswith("NAVREN_")}
    return named


def test_every_navren_variable_is_a_real_setting():
    real = set().union(*(env_names(cls) for cls in SETTINGS))
    named = navren_names(load()) | navren_names(load(GPU))
    assert named, "the compose files name no NAVREN_* variable"
    assert sorted(named - real) == []


def test_the_setting_registry_is_not_vacuous():
    real = set().union(*(env_names(cls) for cls in SETTINGS))
    assert {"NAVREN_ROUTER", "NAVREN_PANEL_TOKEN_FILE", "NAVREN_SIM_WIDTH", "NAVREN_TRAIN_EXPERT",
            "NAVREN_REWARD__D_THRESH"} <= real
    assert "NAVREN_PANEL_TOKENFILE" not in real
