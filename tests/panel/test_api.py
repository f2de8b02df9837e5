"""The panel's REST API against a real panel process, router and sim client."""

import sqlite3

import cv2
import numpy as np
import pytest

from panel_util import new_session, sse, stop_and_delete, wait_for

pytestmark = [pytest.mark.process, pytest.mark.bus]  # the panel stack (tests/panel/conftest.py)


def test_health_and_vehicles_from_liveliness(stack):
    with stack.client() as c:
        h = c.get("/health").json()
        assert h["ok"] and h["vehicles"] == 1 and h["token_required"] is False
        (v,) = c.get("/vehicles").json()
        assert v["id"] == "sim0" and v["alive"]
        assert v["info"]["kind"] == "sim" and v["info"]["arena"] == "hallway" and v["info"]["starts"] >= 5
        wait_for(lambda: c.get("/vehicles/sim0").json()["telemetry"], 10, "telemetry")
        plan = c.get("/vehicles/sim0/arena").json()
        assert plan["name"] == "hallway" and len(plan["walls"]) > 4 and plan["starts"]
        r = c.get("/vehicles/ghost")
        assert r.status_code == 404 and "ghost" in r.json()["detail"] and "sim0" in r.json()["detail"]


def test_malformed_requests_get_field_paths_and_the_panel_keeps_running(stack):
    with stack.client() as c:
        r = c.post("/sessions", json={"n_expert": -3, "colour": "red"})
        assert r.status_code == 422
        fields = {e["field"] for e in r.json()["errors"]}
        assert {"body.vehicle", "body.n_expert", "body.colour"} <= fields
        assert "body.vehicle" in r.json()["detail"]
        r = c.post("/sessions", content=b"{not json", headers={"content-type": "application/json"})
        assert r.status_code == 422 and r.json()["errors"]
        r = c.post("/sessions", json={"vehicle": "sim0", "depth_estimator": "file"})
        assert r.status_code == 422 and "depth_model" in r.json()["detail"]
        for model in (None, "lots", "5"):  # the sim's depth with an error needs the error's σ
            r = c.post("/sessions", json={"vehicle": "sim0", "depth_estimator": "oracle-noise", "depth_model": model})
            assert r.status_code == 422 and "σ" in r.json()["detail"], model
        r = c.get("/sessions/bad%20id!")
        assert r.status_code == 422 and r.json()["errors"][0]["field"] == "path.sid"
        r = c.post("/sessions", json={"vehicle": "nobody"})
        assert r.status_code == 404 and "nobody" in r.json()["detail"]
        for method, path in (("GET", "/sessions/none"), ("POST", "/sessions/none/start"),
                             ("POST", "/sessions/none/stop"), ("DELETE", "/sessions/none"),
                             ("GET", "/sessions/none/frame.jpg"), ("GET", "/datasets/none/export")):
            r = c.request(method, path)
            assert r.status_code == 404 and "none" in r.json()["detail"], (method, path, r.text)
        r = c.post("/sessions", json={"vehicle": "sim0", "arenas": "procedural:1000000"})
        assert r.status_code == 422 and "held out for evaluation" in r.json()["detail"]
        r = c.post("/sessions", json={"vehicle": "sim0", "arenas": "everywhere"})
        assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.arenas"
        r = c.post("/sessions", json={"vehicle": "sim0", "arena": "sc_room"})
        assert r.status_code == 409 and "hallway" in r.json()["detail"]
        assert c.get("/health").json()["ok"]


def test_session_lifecycle_live_views_and_dataset_export(stack):
    with stack.client() as c:
        s = new_session(c, session="life", n_expert=5000, n_online=10)
        assert s["state"] == "created" and s["config"]["n_expert"] == 5000 and s["config"]["m_pretrain"] == 5000
        assert c.post("/sessions", json={"vehicle": "sim0", "session": "life"}).status_code == 409
        assert c.get("/sessions/life/frame.jpg").status_code == 404  # nothing flown yet
        r = c.post("/sessions/life/start")
        assert r.status_code == 200 and r.json()["state"] == "running", r.text
        r = c.post("/sessions/life/start")
        assert r.status_code == 409 and "running" in r.json()["detail"]
        r = c.delete("/sessions/life")
        assert r.status_code == 409 and "stop it first" in r.json()["detail"]
        new_session(c, session="other")
        r = c.post("/sessions/other/start")
        assert r.status_code == 409 and "flown by session life" in r.json()["detail"]
        assert c.delete("/sessions/other").status_code == 204

        events = sse(c, "life", 5)
        assert events[0][0] == "state" and events[0][1]["state"] == "running"
        status = [d for e, d in events if e == "status"]
        steps = [d["step"] for d in status]
        assert steps == sorted(steps) and steps[-1] > steps[0]
        last = status[-1]
        assert last["phase"] == "expert" and last["depth_estimator"] == "learned"  # the default
        for k in ("d_l", "d_c", "d_r", "reward"):
            assert last[k] is not None
        assert set(last["windows"]) == {"left", "centre", "right"} and last["pose"]["x"] > 0
        assert "epsilon" in last and "q_values" in last and last["t_ns"] > 0

        frame = cv2.imdecode(np.frombuffer(c.get("/sessions/life/frame.jpg").content, np.uint8), cv2.IMREAD_COLOR)
        assert frame.shape == (90, 160, 3)
        r = c.get("/sessions/life/depth.png")
        assert r.headers["content-type"] == "image/png"
        depth = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
        assert depth.shape == (270, 480, 3)
        assert c.get("/sessions/life/trajectory").json()["points"]

        r = c.post("/sessions/life/stop")
        assert r.status_code == 200 and r.json()["state"] == "stopped" and r.json()["expert_points"] > 0
        assert c.post("/sessions/life/stop").status_code == 409
        flown = r.json()["expert_points"]

        (ds,) = [d for d in c.get("/datasets").json() if d["session"] == "life"]
        assert ds["expert"] == flown
        r = c.get("/datasets/life/export")
        assert r.status_code == 200 and int(r.headers["x-transitions"]) == flown
        out = stack.logs / "life-expert.sqlite"
        out.write_bytes(r.content)
        db = sqlite3.connect(out)
        assert db.execute("SELECT COUNT(*) FROM transitions WHERE expert=1").fetchone()[0] == flown
        db.close()

        # Start again: the session resumes from its checkpoint, its data kept.
        assert c.post("/sessions/life/start").json()["state"] == "running"
        wait_for(lambda: c.get("/sessions/life").json()["expert_points"] > flown, 60, "resumed flight")
        stop_and_delete(c, "life")
        assert c.get("/sessions/life").status_code == 404
        r = c.post("/sessions", json={"vehicle": "sim0", "session": "life"})
        assert r.status_code == 409 and "resume" in r.json()["detail"]
