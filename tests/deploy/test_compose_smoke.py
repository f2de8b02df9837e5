"""`docker compose up` without an engine: the compose file's own commands, environment and
healthchecks as local processes on loopback, a real Zenoh router, 50 training steps, then
a clean stop (SIGTERM, exit code 0 everywhere, the session's checkpoint written)."""

import json
import signal
import urllib.request

import pytest
from local_stack import LocalStack
from navren_testing import wait_until

# Small budgets through the trainer's pass-through variables (a user's .env could say the same):
# 50 steps cover the expert phase, pre-training and online steps with learner updates. The online
# budget is far past 50 so that the session is still running when the stack is stopped: on a fast
# machine a 40-step budget finished first, and the stop then had nothing to stop.
BUDGET = {"NAVREN_TRAIN_EXPERT": "30", "NAVREN_TRAIN_PRETRAIN": "10", "NAVREN_TRAIN_ONLINE": "5000",
          "NAVREN_TRAIN_CHECKPOINT_EVERY": "20"}
STEPS = 50

pytestmark = [pytest.mark.process, pytest.mark.bus, pytest.mark.slow]  # the compose services as processes


def get(url: str):
    with urllib.request.urlopen(url, timeout=30) as r:
        return json.loads(r.read())


def wait_sessions(panel: str, n: int, steps: int, timeout_s: float) -> list[dict]:
    sessions: list[dict] = []

    def there():
        sessions[:] = get(panel + "/api/v1/sessions")
        assert not [s for s in sessions if s["state"] == "failed"], sessions
        return len(sessions) >= n and all(s["step"] >= steps for s in sessions)

    wait_until(there, timeout_s, lambda: f"{n} sessions at step {steps}, last seen {sessions}", poll_s=1.0)
    return sessions


@pytest.fixture
def stack(tmp_path):
    st = LocalStack(tmp_path, env=dict(BUDGET))
    try:
        yield st
    finally:
        st.down()  # after a failure; a passing test has stopped the stack itself


@pytest.mark.timeout(240)
def test_compose_stack_trains_50_steps_and_stops_cleanly(stack, tmp_path):
    stack.up()
    assert [r.service for r in stack.replicas] == ["access", "router", "sim", "server", "trainer"]
    stack.wait_healthy("trainer")
    panel = "http://" + stack.loopback("server", 8000)
    health = get(panel + "/api/v1/health")
    assert health["token_required"] is True and health["vehicles"] == 1

    (s,) = wait_sessions(panel, 1, STEPS, timeout_s=150)
    sim = next(r for r in stack.replicas if r.service == "sim")
    assert s["vehicle"] == f"sim-{sim.env['HOSTNAME']}" and s["arena"] == "hallway"
    assert s["running"] and s["online_points"] > 0 and s["config"]["expert_source"] == "scripted"

    # Without the token nothing changes; the token is in the volume, where the trainer read it.
    req = urllib.request.Request(panel + f"/api/v1/sessions/{s['id']}/stop", method="POST")
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=30)
    assert e.value.code == 401
    data = stack.volumes["navren-data"]
    assert (data / "panel-token").exists()
    bus = stack.volumes["navren-bus"]  # the bus had access control: every service signed in as its role
    assert {"users.txt", "server.password", "sims.password", "router.json5"} <= {f.name for f in bus.iterdir()}
    assert "access control from" in next(r for r in stack.replicas if r.service == "router").log.read_text()

    codes = stack.down()
    server_log = next(r for r in stack.replicas if r.service == "server").log.read_text()
    stack.replicas.clear()
    # uvicorn ends its graceful shutdown by re-raising the SIGTERM it caught (Docker: exit 143).
    assert codes.pop("server-1") in (0, -signal.SIGTERM)
    assert codes == {"trainer-1": 0, "sim-1": 0, "router-1": 0, "access-1": 0}, codes
    assert '"final": true' in server_log and '"state": "stopped"' in server_log and "Traceback" not in server_log
    assert (data / "replay.sqlite").exists()
    ckpt = data / "checkpoints" / s["id"]
    assert (ckpt / "learner.json").exists() and (ckpt / "learner.safetensors").stat().st_size > 0


@pytest.mark.timeout(300)
def test_scale_sim_4_trains_one_session_with_all_four(tmp_path):
    """Compose's trainer makes the sims one fleet: one session, one replay, one learner (NAVREN_TRAIN_FLEET)."""
    stack = LocalStack(tmp_path, env={"NAVREN_TRAIN_EXPERT": "10", "NAVREN_TRAIN_PRETRAIN": "5",
                                      "NAVREN_TRAIN_ONLINE": "10"}, scale={"sim": 4})
    try:
        stack.up()
        stack.wait_healthy("trainer")
        panel = "http://" + stack.loopback("server", 8000)
        sessions = wait_sessions(panel, 1, 8, timeout_s=200)
        sims = {f"sim-{r.env['HOSTNAME']}" for r in stack.replicas if r.service == "sim"}
        assert len(sims) == 4 and len(sessions) == 1 and set(sessions[0]["vehicles"]) == sims
        metrics = stack.volumes["navren-data"] / "sessions" / sessions[0]["id"] / "metrics.jsonl"

        def flown() -> set:  # the vehicles whose steps the one session has stored
            lines = metrics.read_text().splitlines() if metrics.exists() else []
            return {json.loads(x).get("vehicle") for x in lines if '"event": "step"' in x}
        wait_until(lambda: flown() >= sims, 60, lambda: f"steps of all four sims, seen {flown()}", poll_s=1.0)
    finally:
        codes = stack.down()
    assert all(c in (0, -signal.SIGTERM) for c in codes.values()), codes
