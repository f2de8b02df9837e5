"""How a training session acts (server/runtime/session.py): each tick, which vehicles fly, what each is
told (a teleop command, the scripted expert, or ε-greedy on one batch of Q-values), and what becomes of
a vehicle that stops answering (docs/architecture.md, "A fleet").

A mixin of TrainingSession: it reads the session's state, config, learner, worker and runs, and calls
its `_step` (what a command stores) and `_end_episode`; it stores each view a vehicle sends, on its path.
"""

import json
import logging
import queue

import numpy as np

from protocol import Action, Observation
from protocol.messages import LEARNED_ACTIONS
from server.rl.replay import frame_encoding
from server.rl.reward import depth_values
from server.rl.schedule import greedy_probability
from server.runtime.fleet import VehicleRun, batched_depth
from server.runtime.link import VehicleLost

log = logging.getLogger("navren.session")


class Acting:
    def _tick(self) -> bool:
        """One command of Algorithm 2 for each vehicle flying: every move is sent before any answer is
        awaited, and the answers are taken in the vehicles' order (one vehicle: one command). A vehicle
        lost costs its pending move, nothing committed. False when the session ends (a teleop land)."""
        if self.hub is not None:  # the actors fly: this session stores what they send
            return self.hub.tick(self)
        self._rejoin()
        flying = [run for run in self.runs if run.away is None]
        if not flying:  # every vehicle away: wait for one
            for run in self.runs:
                self._publish_status(run, None, None, phase="waiting")
            self.stop_event.wait(1.0)
            return True
        flying = flying[:self._room()]  # each command makes at most one flown data point: never over budget
        choices = self._choose(flying)
        for run, (action, _, _) in zip(flying, choices):
            run.last = LEARNED_ACTIONS.index(action) if action in LEARNED_ACTIONS else None
            run.stepper.send(action)
        answers: list = []
        for run in flying:
            try:
                answers.append(run.receive())
            except VehicleLost as e:
                answers.append(e)
        got = [(run, a) for run, a in zip(flying, answers) if not isinstance(a, VehicleLost)]
        depths = dict(zip((id(run) for run, _ in got), batched_depth(*zip(*got)) if got else ()))
        for run, (action, q, greedy), answer in zip(flying, choices, answers):
            try:
                if isinstance(answer, VehicleLost):
                    raise answer
                if not self._step(run, action, q, greedy, run.stepper.complete(answer, depths[id(run)])):
                    return False
            except VehicleLost as e:
                # Everything committed stays; the pending move is dropped and a new episode
                # starts where the vehicle is when it answers again.
                if not self._lost(run, e):
                    return False
        return True

    def _room(self) -> int:
        st, cfg = self.state, self.cfg
        return max(1, cfg.n_expert - st.n_expert_done if st.phase == "expert" else cfg.n_online - st.n_online_done)

    def _lost(self, run: VehicleRun, why: VehicleLost) -> bool:
        """One vehicle waits until it answers again (False: stopped meanwhile); in a fleet the others fly on."""
        if len(self.runs) > 1:
            log.warning(json.dumps({"event": "vehicle away", "session": self.sid, "vehicle": run.vid, "why": str(why)}))
            run.left(why)
            return True
        obs = self._wait_for_vehicle(run, why)
        if obs is None:
            return False
        if not self._end_episode(run, obs):
            run.s_id = self._store_obs(run, obs, fresh=True)
        return True

    def _rejoin(self) -> None:
        for run in self.runs:
            if run.away is not None and (obs := run.back()) is not None:
                log.info(json.dumps({"event": "vehicle back", "session": self.sid, "vehicle": run.vid}))
                if not self._end_episode(run, obs):
                    run.s_id = self._store_obs(run, obs, fresh=True)

    def _new_place(self, run: VehicleRun) -> bool:
        """Training across places (`arenas`): the vehicle's next episode starts at a random free pose of
        the next procedural arena, one arena per episode over the fleet. False where it stays."""
        if self.cfg.arenas is None or self.stop_event.is_set():
            return False
        seed, arena = self.cfg.place(self.state.places)
        # A free pose of the place, drawn from its seed (a shipped arena's: from the count of places so far).
        pose_seed = seed if seed is not None else (self.cfg.seed * 1_000_003 + self.state.places) % 2**32
        obs = run.stepper.reset(free_pose_seed=pose_seed, arena_seed=seed, arena=arena)
        self.state.places += 1
        self.state.steps += 1
        self._write(self._tagged(run, {"event": "place", "episode": run.episode, "arena_seed": seed,
                                       "arena": run.stepper.link.info.arena}))
        run.s_id = self._store_obs(run, obs, fresh=True)
        return True

    def _p_greedy(self, i: int) -> float:
        """The paper's ε (the greedy action's probability) of the i-th data point from now."""
        return greedy_probability(self.state.n_online_done + 1 + i, self.cfg.b_eps or max(1, self.cfg.n_online))

    def _wait_for_vehicle(self, run: VehicleRun, why: VehicleLost) -> Observation | None:
        """Pauses (status `waiting`) until the vehicle answers again; None if stopped meanwhile."""
        tick = lambda: self._publish_status(run, None, None, phase="waiting")  # noqa: E731
        return run.stepper.wait_back(why, self.stop_event, tick, f"session {self.sid} ({self.state.phase})")

    def _teleop_expert(self) -> bool:
        return self.state.phase == "expert" and self.cfg.expert_source == "teleop"

    def _choose(self, flying: list[VehicleRun]) -> list[tuple]:
        """(action, q, greedy) for each vehicle: a teleop command goes to the session's first vehicle (in
        a fleet's teleop expert phase the others fly the scripted expert, a move per command); the
        Q-values of all the others come from one batch."""
        first = self._command(flying[0]) if flying[0] is self.runs[0] else None
        if self.stop_event.is_set():
            return [(Action.hover, None, None)] * len(flying)
        rest = flying[1:] if first else flying
        return ([first] if first else []) + self._policy(rest)

    def _command(self, run: VehicleRun) -> tuple | None:
        st = self.state
        while not self.stop_event.is_set():
            if self._new_episode.is_set():
                self._new_episode.clear()
                self._end_episode(run, run.stepper.obs)
            teleop = self._teleop_expert()
            try:  # the teleop expert is waited for; in other phases a pending control goes first
                a = self.expert_commands.get(timeout=0.2) if teleop else self.expert_commands.get_nowait()
            except queue.Empty:
                if teleop:
                    continue
                break
            if a not in LEARNED_ACTIONS or teleop:
                return a, None, None
            log.info("session %s: teleop %s ignored in the %s phase", self.sid, a.value, st.phase)
        return None

    def _policy(self, runs: list[VehicleRun]) -> list[tuple]:
        st = self.state
        if not runs:
            return []
        if st.phase == "expert":
            return [(self.expert.act(run.stepper.obs.frame, run.stepper.obs.depth, run.stepper.mask), None, None)
                    for run in runs]
        # Acting waits only while the learner is behind the update-to-data ratio (one
        # update of slack, so the last update overlaps this step's acting; none in lock-step).
        self.worker.wait_until(self._update_target() - (0 if self.cfg.lockstep else 1), self.stop_event,
                               watch=self.link.watch if len(self.runs) == 1 else None)
        with self.worker.lock:
            q = self.learner.q_values(np.stack([run.history.state() if run.history else run.stepper.obs.frame
                                                for run in runs]))
        out = []
        for i, run in enumerate(runs):
            p = self._p_greedy(i)
            masked = {LEARNED_ACTIONS.index(a) for a in run.stepper.mask if a in LEARNED_ACTIONS} \
                | self.learner.reversal(run.last)
            a, greedy, qa = self.learner.act_on(q[i], p, self.rng, masked)
            out.append((LEARNED_ACTIONS[a], qa, greedy))
        return out

    def _store_obs(self, run: VehicleRun, obs: Observation, fresh: bool = False) -> int:
        """The frame's wire bytes as they arrived: learning reads what acting decoded (docs/architecture.md,
        "One world"), linked to the view before it on the vehicle's path unless `fresh` (a reset)."""
        if obs.wire_frame is None:  # every link decodes its frames from the wire; a frame made here has none
            raise ValueError(f"observation {obs.seq} of {obs.vehicle} has no wire frame to store")
        w = depth_values(obs.depth, self.cfg.reward).scaled
        enc = frame_encoding(obs.wire_encoding, obs.width, obs.height)
        run.path_id = self.store.add_observation(self.sid, obs.wire_frame, w, run.episode, self.state.steps, enc,
                                                 prev=None if fresh else run.path_id)
        if run.history is not None:
            run.history.push(obs.frame, fresh)
        return run.path_id
