"""The in-process link: a sim vehicle in this process, over the Gymnasium env (no bus).

It answers as the sim's bus bridge does (sim_client/bridge.py): a move is executed, a contact
restarts the vehicle at the next start unless `stay_on_collision`, and every observation goes
through the wire codec, so that a session or an evaluation gives the same numbers for a seed
in process as over the bus (tests/server/test_sim_link.py).
"""

import threading
import time

import gymnasium as gym

from protocol import Action, Observation, Pose, SessionStatus, VehicleInfo, decode, encode
from protocol.codec import WIRE_JPEG_QUALITY
from protocol.messages import MOVES

ENV_ID = "sim_client:navren/Arena-v0"


class SimLink:
    """`arena`: a shipped name or a JSON file; `seed` and `start`: as `navren sim --seed --start`."""

    def __init__(self, arena: str, seed: int | None = 0, start: int | None = 0, vehicle: str = "sim0",
                 frame_encoding: str = "jpeg", jpeg_quality: int = WIRE_JPEG_QUALITY, stay_on_collision: bool = False,
                 sim: dict | None = None):
        self.vid, self.frame_encoding, self.jpeg_quality = vehicle, frame_encoding, jpeg_quality
        self.stay_on_collision = stay_on_collision
        # Unwrapped: a contact ends no episode here (the link restarts the vehicle, as the sim does).
        self.env = gym.make(ENV_ID, arena=arena, settings=sim, max_steps=10**9).unwrapped
        self.world = self.env.world
        self._frame, self._info = self.env.reset(seed=seed, options={"start": start})
        s = self.world.s
        self.info = VehicleInfo(vehicle=vehicle, kind="sim", camera_width=s.width, camera_height=s.height,
                                hfov_deg=self.world.hfov_deg, vfov_deg=self.world.vfov_deg,
                                primitives=list(Action), frame_encoding=frame_encoding,
                                arena=self.world.arena.name, starts=len(self.world.arena.starts))
        self.present = threading.Event()
        self.present.set()  # it cannot leave
        self.arrivals, self.rejects, self.rtt_ns = 1, 0, []
        self.by_reason: dict[str, int] = {}
        self.seq = self.cmd_seq = 0
        self._next_start = 0
        self._flying = True  # takeoff/land/emergency as the bridge keeps them: moves only while flying
        self.last_status: SessionStatus | None = None

    def request(self, action: Action, last: Observation | None = None) -> Observation:
        self.cmd_seq += 1
        collided = False
        if action in MOVES and self._flying:
            self._frame, _, collided, _, self._info = self.env.move(action.value)
            if collided and not self.stay_on_collision:
                self._next_start = (self._next_start + 1) % self.info.starts
                self._frame, self._info = self.env.reset(options={"start": self._next_start})
        elif action in (Action.takeoff, Action.land, Action.emergency):
            self._flying = action == Action.takeoff
        return self._observation(bool(collided))

    def publish(self, action: Action, last: Observation | None = None) -> None:
        """As the bus link's: the move is executed on `reply` (this process is the vehicle)."""
        self._pending = (action, last)

    def reply(self) -> Observation:
        return self.request(*self._pending)

    def reset(self, start: int | None = None, seed: int | None = None,
              free_pose_seed: int | None = None, arena_seed: int | None = None,
              arena: str | None = None) -> Observation:
        self._frame, self._info = self.env.reset(seed=seed, options={"start": start, "free_pose_seed": free_pose_seed,
                                                                     "arena_seed": arena_seed, "arena": arena})
        if arena_seed is not None or arena is not None:
            self.world = self.env.world
            self.info = self.info.model_copy(update={"arena": self.world.arena.name,
                                                     "starts": len(self.world.arena.starts)})
        self._flying = True
        self.cmd_seq += 1
        return self._observation(False)

    def at(self, x: float, y: float, yaw_deg: float) -> Observation:
        """The observation from this pose, without a move (the depth flight-pose set renders its poses so)."""
        self._frame, self._info = self.env.reset(options={"pose": (x, y, yaw_deg)})
        self.cmd_seq += 1
        return self._observation(False)

    def preview(self, action: Action):
        """(frame, depth, collided) after `action`, without taking it (search policies: server/runtime/policies.py)."""
        from protocol.messages import LEARNED_ACTIONS

        frame, depth, collided = self.env.preview(LEARNED_ACTIONS.index(action))
        obs = self._encoded(frame, depth, collided)
        return obs.frame, obs.depth, collided

    def watch(self) -> None:
        pass

    def publish_status(self, status: SessionStatus) -> None:
        self.last_status = status

    def close(self) -> None:
        self.env.close()

    def _observation(self, collided: bool) -> Observation:
        return self._encoded(self._frame, self._info["depth"], collided, self._info["pose"])

    def _encoded(self, frame, depth, collided: bool, pose=None) -> Observation:
        """Through the codec and back: the frame and depth a bus server would decode."""
        self.seq += 1
        s = self.world.s
        now = time.time_ns()
        obs = Observation(vehicle=self.vid, seq=self.seq, cmd_seq=self.cmd_seq, t_capture_ns=now, t_send_ns=now,
                          width=s.width, height=s.height, collided=collided,
                          pose=Pose(x=pose[0], y=pose[1], z=pose[2], yaw_deg=pose[3]) if pose else None,
                          frame=frame, depth=depth)
        payload, att = encode(obs, frame_encoding=self.frame_encoding, jpeg_quality=self.jpeg_quality)
        return decode(payload, att, Observation, camera=(s.width, s.height))
