"""The trainer's decisions per vehicle, against a recorded panel (its REST answers)."""

import logging

import pytest

from server.cli.autotrain import AutoTrainer, AutoTrainSettings


class FakePanel:
    def __init__(self, vehicles, sessions=(), refuse=None):
        self.vehicles, self.sessions, self.refuse, self.calls = list(vehicles), list(sessions), refuse, []
        self.token = "t" * 8

    def call(self, method, path, body=None):
        self.calls.append((method, path, body))
        if method == "GET":
            return 200, self.vehicles if path.endswith("/vehicles") else self.sessions
        if self.refuse:
            return self.refuse
        if path.endswith("/sessions"):
            s = {"id": f"{body['vehicle']}-1", "vehicle": body["vehicle"], "state": "created", "running": False,
                 "created": len(self.sessions)}
            self.sessions.append(s)
            return 201, s
        return 200, {"config": {"expert_source": "scripted", "n_expert": 1, "n_online": 1, "depth_estimator": "oracle"}}


def vehicle(vid, kind="sim"):
    return {"id": vid, "info": {"kind": kind}}


def session(vid, state, n=1):
    return {"id": f"{vid}-{n}", "vehicle": vid, "state": state, "running": state == "running", "created": n}


def trainer(panel, **s) -> AutoTrainer:
    t = AutoTrainer(AutoTrainSettings(**s))
    t.api = panel
    return t


def posts(panel):
    return [(p, b) for m, p, b in panel.calls if m == "POST"]


def test_one_session_per_new_vehicle_with_the_kinds_defaults_and_distinct_seeds():
    panel = FakePanel([vehicle("sim-a"), vehicle("sim-b"), vehicle("drone0", "ardrone")])
    trainer(panel, expert=30).poll()
    created = [b for p, b in posts(panel) if p == "/api/v1/sessions"]
    assert [b["vehicle"] for b in created] == ["sim-a", "sim-b", "drone0"]
    assert [b["seed"] for b in created] == [0, 1, 2] and all(b["n_expert"] == 30 for b in created)
    # A drone gets the teleop expert; the depth is left to the session config's default (learned).
    assert created[2]["expert_source"] == "teleop" and "depth_estimator" not in created[2]
    assert "expert_source" not in created[0] and "depth_estimator" not in created[0]  # a sim: the config's
    assert "n_online" not in created[0]
    assert [p for p, _ in posts(panel) if p.endswith("/start")] == [f"/api/v1/sessions/{v}-1/start"
                                                                    for v in ("sim-a", "sim-b", "drone0")]


def test_running_finished_and_stopped_sessions_are_left_alone_a_failed_one_resumes():
    panel = FakePanel([vehicle(v) for v in "abcd"],
                      [session("a", "running"), session("b", "finished"), session("c", "stopped"), session("d", "failed")])
    trainer(panel).poll()
    assert posts(panel) == [("/api/v1/sessions/d-1/start", None)]


def test_extra_vehicles_are_refused_clearly_over_max_sessions(caplog):
    panel = FakePanel([vehicle("a"), vehicle("b"), vehicle("c")], [session("a", "running")])
    with caplog.at_level(logging.WARNING, "navren.autotrain"):
        trainer(panel, max_sessions=2).poll()
    assert [b["vehicle"] for p, b in posts(panel) if p == "/api/v1/sessions"] == ["b"]
    assert "c: not trained, 2 sessions run already (NAVREN_TRAIN_MAX_SESSIONS=2)" in caplog.text


def test_kinds_not_trained_and_vehicles_without_info_wait():
    panel = FakePanel([vehicle("drone0", "ardrone"), {"id": "x", "info": None, "info_error": "no answer"}])
    trainer(panel, kinds=["sim"]).poll()
    assert posts(panel) == []


def test_a_refused_token_ends_the_trainer_with_its_reason(caplog):
    import threading

    panel = FakePanel([vehicle("a")], refuse=(401, {"detail": "wrong bearer token"}))
    with caplog.at_level(logging.ERROR, "navren.autotrain"):
        assert trainer(panel).run(threading.Event()) == 2
    assert "wrong bearer token" in caplog.text


def test_settings_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("NAVREN_TRAIN_EXPERT", "12")
    monkeypatch.setenv("NAVREN_TRAIN_KINDS", '["sim"]')
    monkeypatch.setenv("NAVREN_PANEL_TOKEN_FILE", str(tmp_path / "t"))
    monkeypatch.setenv("NAVREN_TRAIN_ONLINE", "")  # compose's empty value: unset
    s = AutoTrainSettings()
    assert (s.expert, s.kinds, s.token_file, s.online) == (12, ["sim"], tmp_path / "t", None)
    monkeypatch.setenv("NAVREN_TRAIN_PRESET", "gpu")
    with pytest.raises(ValueError, match="preset"):
        AutoTrainSettings()


def test_a_fleet_is_one_session_for_the_sims_once_no_new_one_appears():
    import time

    panel = FakePanel([vehicle("sim-a"), vehicle("drone0", "ardrone")])
    t = trainer(panel, fleet=True, settle_s=0.3)
    t.poll()  # the drone gets its own session at once; the sims wait for the scale-up to settle
    assert [b["vehicle"] for p, b in posts(panel) if p == "/api/v1/sessions"] == ["drone0"]
    panel.vehicles.append(vehicle("sim-b"))
    time.sleep(0.2)
    t.poll()  # a new sim: the wait starts again
    assert len([p for p, _ in posts(panel) if p == "/api/v1/sessions"]) == 1
    time.sleep(0.35)
    t.poll()
    created = [b for p, b in posts(panel) if p == "/api/v1/sessions"]
    assert (created[1]["vehicle"], created[1]["vehicles"]) == ("sim-a", ["sim-b"])
    panel.sessions[-1].update(vehicles=["sim-a", "sim-b"], state="running", running=True)
    t.poll()  # both are flown by it now: nothing more
    assert len([p for p, _ in posts(panel) if p == "/api/v1/sessions"]) == 2
