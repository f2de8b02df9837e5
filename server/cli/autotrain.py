"""`navren autotrain`: give every vehicle on the bus a training session.

It drives the panel's REST API (the server that owns sessions, replay and checkpoints),
so it is the compose stack's "a session starts as soon as everything is healthy". By default
each vehicle that appears gets its own session; with `fleet` (NAVREN_TRAIN_FLEET, compose's
default) the sims alive together become one session, one replay and one learner, once no new
one has appeared for `settle_s` (so that `--scale sim=4` trains one session with all four).
A real drone keeps a session of its own (its expert is teleop). A session that failed (a vehicle
restarted, say) is started again and resumes from its checkpoint; one that finished or that
someone stopped is left alone.
"""

import argparse
import itertools
import json
import logging
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Literal

from pydantic import AliasChoices, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from protocol.lifecycle import SAVE_GRACE_S, stop_on_signals
from server.panel.settings import read_token
from server.defaults import PRESETS, Estimator, Preset

log = logging.getLogger("navren.autotrain")
# Where a vehicle kind departs from the session config's defaults when nothing is set: a real drone
# has no scripted expert, so you fly its expert phase from the panel.
KIND_DEFAULTS = {"sim": {}, "ardrone": {"expert_source": "teleop"}}


class AutoTrainSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="NAVREN_TRAIN_", extra="ignore", populate_by_name=True,
                                      env_ignore_empty=True)
    panel: str = Field(default="http://127.0.0.1:8000", description="the panel's URL")
    token: str | None = Field(default=None, min_length=8, validation_alias=AliasChoices("token", "NAVREN_PANEL_TOKEN"))
    token_file: Path | None = Field(default=None, validation_alias=AliasChoices("token_file", "NAVREN_PANEL_TOKEN_FILE"),
                                    description="the panel's token file (shared volume), when no token is set")
    kinds: list[Literal["sim", "ardrone"]] = Field(default_factory=lambda: ["sim", "ardrone"])
    max_sessions: int = Field(default=0, ge=0, description="running sessions at most; 0: one per vehicle, no limit")
    expert: int | None = Field(default=None, ge=0, description="n_expert (default: the arena's budget)")
    online: int | None = Field(default=None, ge=0, description="online data points (default: the arena's budget)")
    pretrain: int | None = Field(default=None, ge=0, description="pre-training updates m (default: n_expert)")
    # Unset (None): the session config's default (server/runtime/session_config.py), as the panel fills it.
    preset: Preset | None = None
    expert_source: Literal["scripted", "teleop"] | None = None
    depth: Estimator | None = None
    depth_model: str | None = None
    checkpoint_every: int | None = Field(default=None, ge=1)
    poll_s: float = Field(default=2.0, gt=0.0)
    fleet: bool = Field(default=False, description="the sims alive together fly one session (a fleet)")
    settle_s: float = Field(default=10.0, ge=0.0, description="fleet: no new sim for this long before it starts")
    heartbeat: Path | None = Field(default=None, description="touched after each poll that reached the panel")


class PanelClient:
    def __init__(self, url: str, token: str | None, timeout_s: float = 30.0):
        self.url, self.token, self.timeout_s = url.rstrip("/"), token, timeout_s

    def call(self, method: str, path: str, body: dict | None = None):
        """(status, JSON answer); 4xx/5xx are answers too, only an unreachable panel raises OSError."""
        req = urllib.request.Request(self.url + path, method=method, data=None if body is None else json.dumps(body).encode())
        req.add_header("Content-Type", "application/json")
        if self.token:
            req.add_header("Authorization", f"Bearer {self.token}")
        try:
            with urllib.request.urlopen(req, timeout=self.timeout_s) as r:
                return r.status, json.loads(r.read() or b"null")
        except urllib.error.HTTPError as e:
            try:
                detail = json.loads(e.read()).get("detail")
            except ValueError:
                detail = e.reason
            return e.code, {"detail": detail}


class TokenRefused(RuntimeError):
    pass


class AutoTrainer:
    def __init__(self, s: AutoTrainSettings):
        self.s, self.api = s, PanelClient(s.panel, s.token)
        self.seeds = itertools.count()
        self._said: dict[str, str] = {}  # vehicle -> the last thing logged about it (no repeats every poll)
        self._waiting: tuple[tuple[str, ...], float] | None = None  # fleet: the sims seen, since when

    def say(self, key: str, msg: str, level=logging.INFO) -> None:
        if self._said.get(key) != msg:
            self._said[key] = msg
            log.log(level, "%s", msg)

    def poll(self) -> None:
        """One look at the panel: start what should run. Raises OSError when the panel is unreachable."""
        if self.api.token is None and self.s.token_file is not None and self.s.token_file.exists():
            self.api.token = read_token(self.s.token_file)  # the panel writes it on its first start
        _, vehicles = self._get("/api/v1/vehicles")
        _, sessions = self._get("/api/v1/sessions")
        latest = {vid: ps for ps in sorted(sessions, key=lambda ps: ps["created"])
                  for vid in ps.get("vehicles") or [ps["vehicle"]]}
        running = sum(ps["running"] for ps in sessions)
        fleet: list[str] = []  # fleet mode: the sims with no session yet
        for v in vehicles:
            vid, kind = v["id"], (v.get("info") or {}).get("kind")
            if kind is None:
                self.say(vid, f"{vid}: no vehicle info yet ({v.get('info_error')})")
                continue
            if kind not in self.s.kinds:
                self.say(vid, f"{vid}: kind {kind} is not trained here (NAVREN_TRAIN_KINDS={self.s.kinds})")
                continue
            ps = latest.get(vid)
            if ps is not None and ps["state"] in ("starting", "running", "stopping", "finished", "stopped"):
                self.say(vid, f"{vid}: session {ps['id']} {ps['state']}")
                continue
            if self.s.fleet and kind == "sim" and ps is None:
                fleet.append(vid)
                continue
            if self.s.max_sessions and running >= self.s.max_sessions:
                self.say(vid, f"{vid}: not trained, {running} sessions run already "
                              f"(NAVREN_TRAIN_MAX_SESSIONS={self.s.max_sessions})", logging.WARNING)
                continue
            if self._start(vid, kind, ps):
                running += 1
        if fleet:
            self._start_fleet(sorted(fleet), running)

    def _start_fleet(self, sims: list[str], running: int) -> None:
        """One session for the sims, once the set has held still for settle_s (a scale-up is still arriving)."""
        seen, now = tuple(sims), time.monotonic()
        if self._waiting is None or self._waiting[0] != seen:
            self._waiting = (seen, now)
        key = "fleet:" + ",".join(sims)
        if now - self._waiting[1] < self.s.settle_s:
            self.say(key, f"fleet of {len(sims)} ({', '.join(sims)}): starting once no new sim appears for "
                          f"{self.s.settle_s:.0f} s")
            return
        if self.s.max_sessions and running >= self.s.max_sessions:
            self.say(key, f"fleet {sims}: not trained, {running} sessions run already", logging.WARNING)
            return
        if self._start(sims[0], "sim", None, more=sims[1:]):
            self._waiting = None

    def _get(self, path: str):
        status, body = self.api.call("GET", path)
        if status != 200:
            raise OSError(f"GET {path}: {status} {body}")
        return status, body

    def _start(self, vid: str, kind: str, ps: dict | None, more: list[str] = ()) -> bool:
        if ps is None:  # a new vehicle: its own session (with `more`: a fleet's); a failed one resumes
            status, body = self.api.call("POST", "/api/v1/sessions", {**self._body(vid, kind),
                                                                       **({"vehicles": list(more)} if more else {})})
            if status == 401:
                raise TokenRefused(body["detail"])
            if status != 201:
                self.say(vid, f"{vid}: session refused ({status}): {body['detail']}", logging.WARNING)
                return False
            ps = body
        status, body = self.api.call("POST", f"/api/v1/sessions/{ps['id']}/start")
        if status == 401:
            raise TokenRefused(body["detail"])
        if status != 200:
            self.say(vid, f"{vid}: session {ps['id']} did not start ({status}): {body['detail']}", logging.WARNING)
            return False
        cfg = body["config"]
        fleet = f" with {', '.join(more)}" if more else ""
        self.say(vid, f"{vid}: session {ps['id']} started{fleet} ({kind}, expert {cfg['expert_source']} "
                      f"{cfg['n_expert']}, online {cfg['n_online']}, depth {cfg['depth_estimator']})")
        return True

    def _body(self, vid: str, kind: str) -> dict:
        s = self.s
        body = {"vehicle": vid, "preset": s.preset, "n_expert": s.expert, "n_online": s.online, "m_pretrain": s.pretrain,
                "expert_source": s.expert_source or KIND_DEFAULTS[kind].get("expert_source"),
                "depth_estimator": s.depth, "depth_model": s.depth_model,
                "checkpoint_every": s.checkpoint_every, "seed": next(self.seeds)}  # replicas explore differently
        return {k: v for k, v in body.items() if v is not None}

    def run(self, stop: threading.Event) -> int:
        log.info("autotrain: watching %s for vehicles (%s)", self.s.panel, ", ".join(self.s.kinds))
        while not stop.is_set():
            try:
                self.poll()
                if self.s.heartbeat:
                    self.s.heartbeat.touch()
                self._said.pop("panel", None)
            except OSError as e:
                self.say("panel", f"panel {self.s.panel} unreachable: {e}", logging.WARNING)
            except TokenRefused as e:
                log.error("autotrain: the panel refused our token: %s", e)
                return 2
            except ValueError as e:  # an unreadable token file
                log.error("autotrain: %s", e)
                return 2
            stop.wait(self.s.poll_s)
        return 0


def add_autotrain_parser(sub) -> None:
    p = sub.add_parser("autotrain", help="give every vehicle a training session on the panel (compose's trainer)")
    p.add_argument("--panel", help="panel URL (default NAVREN_TRAIN_PANEL or http://127.0.0.1:8000)")
    p.add_argument("--expert", type=int, help="n_expert per session (default NAVREN_TRAIN_EXPERT or the arena's)")
    p.add_argument("--online", type=int, help="online data points (default NAVREN_TRAIN_ONLINE or the arena's)")
    p.add_argument("--pretrain", type=int, help="pre-training updates (default NAVREN_TRAIN_PRETRAIN or n_expert)")
    p.add_argument("--preset", choices=PRESETS, help="learner preset (default NAVREN_TRAIN_PRESET or cpu)")
    p.add_argument("--max-sessions", type=int, help="running sessions at most (default 0: one per vehicle)")
    p.add_argument("--heartbeat", help="file touched after each poll that reached the panel (a healthcheck reads it)")
    p.add_argument("--fleet", action=argparse.BooleanOptionalAction, default=None,
                   help="the sims alive together fly one session (default NAVREN_TRAIN_FLEET or off)")
    p.add_argument("--settle-s", type=float, help="fleet: start once no new sim appeared for this long (default 10)")
    p.set_defaults(func=cmd_autotrain)


def cmd_autotrain(args) -> int:
    over = {k: getattr(args, k) for k in ("panel", "expert", "online", "pretrain", "preset", "max_sessions", "heartbeat",
                                          "fleet", "settle_s") if getattr(args, k) is not None}
    try:
        trainer = AutoTrainer(AutoTrainSettings(**over))
    except ValueError as e:
        log.error("autotrain: %s", e)
        return 2
    stop = threading.Event()
    stop_on_signals(stop.set, SAVE_GRACE_S)
    return trainer.run(stop)
