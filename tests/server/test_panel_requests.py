"""The panel's request validation in process (FastAPI's TestClient; its bus a lone Zenoh peer, no
router, no vehicle): a malformed request gets a 422 that names each field at fault."""

import pytest
from fastapi.testclient import TestClient

from navren_testing import free_port
from protocol.bus import BusSettings
from server.panel.app import create_app
from server.panel.settings import PanelSettings

pytestmark = pytest.mark.bus  # the panel opens its Zenoh peer at start-up


@pytest.fixture
def client(tmp_path):
    bus = BusSettings(mode="peer", router=f"tcp/127.0.0.1:{free_port()}")  # nobody there: a bus of one
    with TestClient(create_app(PanelSettings(data_dir=tmp_path), bus), base_url="http://127.0.0.1") as c:
        yield c


def fields(r) -> set[str]:
    return {e["field"] for e in r.json()["errors"]}


def test_a_bad_session_body_names_every_field(client):
    r = client.post("/api/v1/sessions", json={"n_expert": -3, "colour": "red", "preset": "huge"})
    assert r.status_code == 422
    assert {"body.vehicle", "body.n_expert", "body.colour", "body.preset"} <= fields(r)
    assert "body.vehicle" in r.json()["detail"]


@pytest.mark.parametrize("body, named", [
    ({"vehicle": "sim0", "depth_estimator": "file"}, "depth_model"),  # a file estimator needs its model
    ({"vehicle": "sim0", "depth_estimator": "sonar"}, "depth_estimator"),
    ({"vehicle": "sim0", "checkpoint_every": 0}, "checkpoint_every"),
    ({"vehicle": "sim0", "method": "mine"}, "method"),
])
def test_each_bad_setting_is_named(client, body, named):
    r = client.post("/api/v1/sessions", json=body)
    assert r.status_code == 422 and named in r.text


def test_json_that_does_not_parse_and_a_bad_id_are_422s(client):
    r = client.post("/api/v1/sessions", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["errors"]
    r = client.get("/api/v1/sessions/bad%20id!")
    assert r.status_code == 422 and fields(r) == {"path.sid"}


def test_a_valid_body_reaches_the_manager_which_names_the_missing_vehicle(client):
    r = client.post("/api/v1/sessions", json={"vehicle": "nobody"})
    assert r.status_code == 404 and "nobody" in r.json()["detail"]
    assert client.get("/api/v1/health").json()["vehicles"] == 0  # and the panel goes on
