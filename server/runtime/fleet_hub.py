"""The learner's side of a fleet across machines (docs/architecture.md, "A fleet across machines").

Actors (`navren actor`, server/runtime/actor.py) fly the vehicles near them and send what they stored
each tick as one TransitionBatch (protocol/fleet.py). The hub, in the learner's session:

- stores each batch in one transaction (ReplayStore.add_batch): all of it or none; the sampler never
  sees half a batch. An actor's own observation ids, episodes and steps become the session's;
- counts its data points into the session's state, so that Algorithm 2's phases, budgets and the
  learner's replay ratio run as for the session's own vehicles;
- grants each live actor the data points it may fly (FleetProgress): never past the phase's budget,
  and online only as far as the learner has kept up (utd updates per data point, two ticks of slack
  per actor, so that acting overlaps learning). That is how one replay ratio holds over every vehicle on every machine;
- publishes the online weights every K updates, with blocking congestion control (a dropped weights
  message is gone for good), and answers a late actor's query with the newest at once.

A batch from an actor not in the session's list, from an old learner run, or naming observations the
hub does not know is refused with its reason and counted; nothing of it is stored.
"""

import logging
import math
import queue
import threading
import time
import uuid
from collections import OrderedDict

import zenoh

from protocol import ProtocolError, decode, encode
from protocol.bus import BusSettings, put
from protocol.errors import Rejects
from protocol.fleet import FleetProgress, Grant, TransitionBatch, Weights
from server.rl.replay import TransitionRow

log = logging.getLogger("navren.fleet")

WEIGHTS_MAX_BYTES = 512 * 1024 * 1024  # the paper preset's online network is ~55 MB
KNOWN_IDS = 50_000  # an actor's observation ids remembered (a batch's rows name the last tick's s)


class ActorBook:
    """What the hub knows of one actor: its process run, the ids it has sent, what it was granted."""

    def __init__(self, run: str, vehicles: int):
        self.run, self.vehicles = run, vehicles
        self.seq = 0
        self.allowed = self.ingested = 0
        self.obs: OrderedDict[int, int] = OrderedDict()  # its id -> the store's
        self.steps: OrderedDict[int, int] = OrderedDict()  # its step -> the session's
        self.episodes: dict[int, int] = {}


class FleetHub:
    def __init__(self, zsession: zenoh.Session, bus: BusSettings, sid: str, actors: list[str], weights_every: int = 50):
        if not actors or len(set(actors)) != len(actors):
            raise ValueError(f"a fleet's actor ids must be given and differ: {actors}")
        self.zs, self.bus, self.sid, self.ids = zsession, bus, sid, list(actors)
        self.weights_every = max(1, int(weights_every))
        self.run = uuid.uuid4().hex[:12]  # this learner run: grants and ids count from here
        self.rejected = Rejects(log, f"session {sid} fleet")
        self.books: dict[str, ActorBook] = {}
        self.alive: set[str] = set()
        self._inbox: queue.Queue = queue.Queue(maxsize=256)
        self._weights: tuple[bytes, bytes] | None = None
        self._weights_at = -1
        self._where, self._published = None, 0.0  # what progress last said, and when
        self._lock = threading.Lock()
        k = bus.keys
        self._progress = zsession.declare_publisher(k.fleet_progress(sid), congestion_control=zenoh.CongestionControl.BLOCK)
        self._weights_pub = zsession.declare_publisher(k.fleet_weights(sid),
                                                       congestion_control=zenoh.CongestionControl.BLOCK)
        self._queryable = zsession.declare_queryable(k.fleet_weights(sid), self._on_query)
        self._sub = zsession.declare_subscriber(k.fleet_transitions(sid), self._on_batch)
        self._alive = zsession.liveliness().declare_subscriber(k.alive_actor(sid), self._on_token, history=True)

    # -- bus callbacks (Zenoh's threads): decode, check the sender, queue -----------------------------
    def _on_batch(self, sample) -> None:
        try:
            att = sample.attachment.to_bytes() if sample.attachment is not None else None
            b = decode(sample.payload.to_bytes(), att, TransitionBatch, self.bus.max_payload_bytes)
            if b.session != self.sid or b.actor not in self.ids:
                raise ProtocolError("value", f"actor {b.actor!r} of session {b.session!r} is not one of "
                                             f"{self.sid!r}'s actors {self.ids}")
            if str(sample.key_expr).rsplit("/", 1)[-1] != b.actor:
                raise ProtocolError("value", f"batch of actor {b.actor!r} on another actor's key")
            self._inbox.put_nowait(b)
        except queue.Full:
            self.rejected.add("overflow", sample.key_expr, "fleet inbox full, batch dropped")
        except Exception as e:  # noqa: BLE001 - counted by reason; the learner goes on
            self.rejected.error(e, sample.key_expr)

    def _on_token(self, sample) -> None:
        actor = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(actor)
            else:
                self.alive.discard(actor)
                log.warning("session %s: actor %s left (its liveliness token is gone)", self.sid, actor)

    def _on_query(self, query) -> None:
        with self._lock:
            w = self._weights
        if w is not None:
            query.reply(query.key_expr, w[0], attachment=w[1])

    # -- the session's thread ---------------------------------------------------------------------------
    def start(self, session) -> None:
        self.publish(session, weights=True)

    def tick(self, session) -> bool:
        """Stores what arrived (waiting up to 10 ms), then says where the session stands whenever that
        changed (a batch stored, an update done: a grant may follow) and twice a second regardless."""
        try:
            batches = [self._inbox.get(timeout=0.01)]
        except queue.Empty:
            batches = []
        while True:
            try:
                batches.append(self._inbox.get_nowait())
            except queue.Empty:
                break
        for b in batches:
            try:
                self._ingest(session, b)
            except ValueError as e:
                self.rejected.add("value", self.bus.keys.fleet_transitions(self.sid, b.actor), e)
        st, now = session.state, time.monotonic()
        where = (session.learner.updates, st.n_expert_done, st.n_online_done, st.phase)
        if batches or where != self._where or now - self._published > 0.5:
            self._where, self._published = where, now
            self.publish(session, weights=session.learner.updates - self._weights_at >= self.weights_every)
        return True

    def finish(self, session) -> None:
        """The budget spent: the actors stop. Stopped before (a resume follows): they are granted nothing
        more and, once the learner is silent, hover until a learner run answers again."""
        st, cfg = session.state, session.cfg
        if st.n_online_done >= cfg.n_online and st.n_expert_done >= cfg.n_expert:
            self.publish(session, weights=True, phase="stopped")
            return
        for book in self.books.values():
            book.allowed = book.ingested
        put(self._progress, self._progress_msg(session, "online" if st.resume_phase == "recover" else
                                               st.resume_phase or "online", frozen=True))

    def _book(self, b: TransitionBatch) -> ActorBook:
        book = self.books.get(b.actor)
        if book is None or book.run != b.run:  # a new actor process: its ids begin again
            book = self.books[b.actor] = ActorBook(b.run, b.vehicles)
        book.vehicles = b.vehicles
        return book

    def _ingest(self, s, b: TransitionBatch) -> None:
        book = self._book(b)
        if b.seq <= book.seq:
            raise ValueError(f"batch {b.seq} of actor {b.actor} is a repeat (last {book.seq})")
        book.seq = b.seq
        if not b.rows and not b.observations:
            return  # a hello: it is here, with its vehicles
        if b.learner_run != self.run:
            raise ValueError(f"batch of actor {b.actor} was flown under learner run {b.learner_run!r}, this is "
                             f"{self.run!r}")
        st, cfg = s.state, s.cfg
        points = b.data_points
        expert = [r.expert for r in b.rows if not r.aggregated]
        room = cfg.n_expert - st.n_expert_done if st.phase == "expert" else cfg.n_online - st.n_online_done
        if st.phase not in ("expert", "online") or points > room or any(e != (st.phase == "expert") for e in expert):
            raise ValueError(f"batch of actor {b.actor} ({points} data points) does not fit the {st.phase} phase "
                             f"({room} left)")
        frames = b.frames()
        mine = {o.local: -1 - i for i, o in enumerate(b.observations)}

        def stored(local: int) -> int:
            if local in mine:
                return mine[local]
            if local not in book.obs:
                raise ValueError(f"batch of actor {b.actor} names observation {local}, which it never sent")
            return book.obs[local]
        episode = {}
        for o in b.observations:
            if o.episode not in book.episodes:
                st.episode += 1
                book.episodes[o.episode] = st.episode
            episode[o.episode] = book.episodes[o.episode]
        rows = [TransitionRow(stored(r.s), r.action, r.reward, stored(r.s2), terminal=r.terminal, expert=r.expert,
                              aggregated=r.aggregated, episode=book.episodes.get(r.episode, st.episode), step=0)
                for r in b.rows]
        steps = {}
        for o in b.observations:
            st.steps += 1
            steps[o.step] = st.steps
        rows = [r._replace(step=steps.get(x.step, book.steps.get(x.step, st.steps))) for r, x in zip(rows, b.rows)]
        def path(prev: int | None) -> int | None:  # a view the learner no longer knows starts a new path
            return mine.get(prev, book.obs.get(prev)) if prev is not None else None
        ids = s.store.add_batch(self.sid, [(f, (o.d_l, o.d_c, o.d_r), episode[o.episode], steps[o.step], o.encoding,
                                            path(o.prev)) for f, o in zip(frames, b.observations)], rows)
        for o, i in zip(b.observations, ids):
            book.obs[o.local] = i
            book.steps[o.step] = steps[o.step]
        for d in (book.obs, book.steps):
            while len(d) > KNOWN_IDS:
                d.popitem(last=False)
        book.ingested += points
        st.crashes += b.crashes
        st.collisions += b.collisions
        before = st.n_expert_done + st.n_online_done
        for e in expert:
            s._count_data_point(e)
        last = s.worker.last
        s._write({"event": "batch", "actor": b.actor, "seq": b.seq, "points": points, "rows": len(b.rows),
                  "phase": st.phase, "expert_points": st.n_expert_done, "online_points": st.n_online_done,
                  "updates": s.learner.updates, "loss": last.get("loss"), "mean_max_q": last.get("mean_max_q")})
        for e in b.episodes:
            s._write({"event": "episode", "episode": book.episodes.get(e.episode, e.episode), "return": e.ret,
                      "length": e.length, "distance_m": e.distance_m, "phase": st.phase, "actor": b.actor,
                      "vehicle": e.vehicle})
        if (before + points) // cfg.checkpoint_every > before // cfg.checkpoint_every:
            s.checkpoint()

    def _grant(self, s) -> dict[str, Grant]:
        st, cfg = s.state, s.cfg
        with self._lock:
            alive = set(self.alive)
        live = [self.books[a] for a in self.ids if a in alive and a in self.books]
        for book in self.books.values():
            if book not in live:  # gone: what it was granted and did not send is free again
                book.allowed = book.ingested
        # Two ticks of slack: an actor flies its next tick while the learner does the last one's updates.
        room = grantable(st.phase, cfg.n_expert - st.n_expert_done, cfg.n_online - st.n_online_done,
                         st.n_online_done, s.learner.updates - cfg.m_pretrain, cfg.utd,
                         2 * sum(b.vehicles for b in live))
        share(room, live)
        return {a: Grant(run=b.run, allowed=b.allowed, ingested=b.ingested) for a, b in self.books.items()}

    def publish(self, s, weights: bool = False, phase: str | None = None) -> None:
        if weights:
            self._publish_weights(s)
        put(self._progress, self._progress_msg(s, phase or ("online" if s.state.phase == "recover" else s.state.phase)))

    def _progress_msg(self, s, phase: str, frozen: bool = False) -> FleetProgress:
        st = s.state
        grants = {} if phase == "stopped" else (
            {a: Grant(run=b.run, allowed=b.allowed, ingested=b.ingested) for a, b in self.books.items()} if frozen
            else self._grant(s))
        return FleetProgress(session=self.sid, learner_run=self.run, phase=phase, updates=s.learner.updates,
                             n_expert_done=st.n_expert_done, n_online_done=st.n_online_done,
                             loss=s.worker.last.get("loss"), grants=grants)

    def _publish_weights(self, s) -> None:
        from safetensors.torch import save

        with s.worker.lock:
            tensors = {k: v.detach().cpu().contiguous() for k, v in s.learner.online.state_dict().items()}
            updates = s.learner.updates
        msg = Weights(session=self.sid, learner_run=self.run, updates=updates,
                      learner=s.learner.cfg.model_dump(mode="json"), config=s.cfg.model_dump(mode="json"),
                      blobs={"tensors": save(tensors)})
        payload, att = encode(msg)
        with self._lock:
            self._weights = (payload, att)
        self._weights_at = updates
        self._weights_pub.put(payload, attachment=att)

    def close(self) -> None:
        for x in (self._alive, self._sub, self._queryable, self._weights_pub, self._progress):
            x.undeclare()


def grantable(phase: str, expert_left: int, online_left: int, online_done: int, online_updates: int, utd: float,
              slack: int) -> int:
    """Data points the live actors may hold granted at once: what is left of the phase's budget and,
    online, no more than the learner has kept up with (`online_updates` / utd), plus `slack` (one tick
    of every live actor's vehicles, so that acting overlaps the last updates)."""
    if phase == "expert":
        return max(0, expert_left)
    if phase == "online":
        return max(0, min(online_left, kept_up(online_updates, utd) + slack - online_done))
    return 0


def kept_up(online_updates: int, utd: float) -> int:
    """The most online data points whose updates are done: the largest D with round(utd · D) ≤ the
    updates (the session's own target, TrainingSession._update_target, rounds so too)."""
    d = max(0, math.floor((online_updates + 0.5) / utd))
    while d > 0 and round(utd * d) > online_updates:
        d -= 1
    while round(utd * (d + 1)) <= online_updates:
        d += 1
    return d


def share(room: int, books: list[ActorBook], ticks: int = 2) -> None:
    """Grants `room` data points among `books` in their order, each up to `ticks` ticks of its vehicles
    held; what they hold already (granted, not yet stored) counts against the room."""
    room -= sum(b.allowed - b.ingested for b in books)
    for b in books:
        more = max(0, min(room, ticks * b.vehicles - (b.allowed - b.ingested)))
        b.allowed += more
        room -= more


def latest_weights(zsession: zenoh.Session, bus: BusSettings, sid: str, timeout_s: float = 5.0) -> Weights | None:
    """The learner's newest weights, asked for (an actor that joins late has them at once)."""
    for reply in zsession.get(bus.keys.fleet_weights(sid), timeout=timeout_s):
        if reply.ok is not None:
            return decode(reply.ok.payload.to_bytes(), reply.ok.attachment.to_bytes(), Weights, WEIGHTS_MAX_BYTES)
    return None


def wait_weights(zsession, bus: BusSettings, sid: str, timeout_s: float, stop: threading.Event | None = None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not (stop and stop.is_set()):
        w = latest_weights(zsession, bus, sid, timeout_s=2.0)
        if w is not None:
            return w
        time.sleep(0.5)
    return None
