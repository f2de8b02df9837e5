"""What a training session says as it flies (server/runtime/session.py): its metrics.jsonl records and
TensorBoard scalars, each command's SessionStatus on the bus, and the hooks a live view (the panel)
reads. A mixin of TrainingSession: it reads the session's state, config, worker and learner.
"""

import json
import time

from protocol import Action, SessionStatus
from server.rl.schedule import greedy_probability
from server.runtime.fleet import VehicleRun
from server.runtime.stepper import Step


class Reporting:
    def _tagged(self, run: VehicleRun, record: dict) -> dict:
        """A fleet's records say which vehicle (one vehicle's are as they always were)."""
        return {**record, "vehicle": run.vid} if len(self.runs) > 1 else record

    def _write(self, record: dict) -> None:
        self.metrics.write(json.dumps({"t": round(time.time(), 3), **record}) + "\n")
        self.tensorboard.record(record, self.state)
        if self.on_record:
            self.on_record(self, record)

    def _log_step(self, run: VehicleRun, action: Action, r, q, greedy, step: Step) -> None:
        st = self.state
        run.length += 1
        run.dist += step.forward_m
        last = self.worker.last
        rec = {"event": "step", "phase": st.phase, "step": st.steps, "episode": run.episode,
               "expert_points": st.n_expert_done, "online_points": st.n_online_done, "action": action.value,
               "greedy": greedy, "reward": round(r.value, 4), "d_c": round(r.d_c, 4), "crash": r.crashed,
               "updates": self.learner.updates, "loss": last.get("loss"), "mean_max_q": last.get("mean_max_q")}
        if st.phase == "online":
            rec["p_greedy"] = greedy_probability(st.n_online_done, self.cfg.b_eps or max(1, self.cfg.n_online))
        self._write(self._tagged(run, rec))
        self._publish_status(run, action, r, q, rec.get("p_greedy"))
        if self.on_step:
            self.on_step(self)

    def _publish_status(self, run: VehicleRun, action, r, q=None, p_greedy=None, phase: str | None = None) -> None:
        st = self.state
        status = SessionStatus(
            session=self.sid, vehicle=run.vid, phase=phase or st.phase, step=st.steps, episode=run.episode,
            p_greedy=p_greedy, loss=self.worker.last.get("loss"), action=action,
            reward=None if r is None else r.value, q_values=[] if q is None else [float(x) for x in q],
            d_l=None if r is None else r.d_l, d_c=None if r is None else r.d_c, d_r=None if r is None else r.d_r,
            crashed=bool(r and r.crashed), virtual_crashes=st.crashes, collisions=st.collisions,
            distance_m=run.dist,
            rejects=run.link.rejects, depth_estimator=self.depth.name)
        run.link.publish_status(status)
        if self.on_status:
            self.on_status(self, status)
