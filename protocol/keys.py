"""Key expressions of protocol v1 (docs/architecture.md, The wire contract), under a configurable prefix."""

from dataclasses import dataclass


@dataclass(frozen=True)
class Keys:
    prefix: str = "navren"

    def __post_init__(self):
        bad = set("*$?#") & set(self.prefix)
        if not self.prefix or bad or self.prefix.startswith("/") or self.prefix.endswith("/"):
            raise ValueError(f"invalid key prefix {self.prefix!r}")

    def _vehicle(self, vid: str) -> str:
        if not vid or "/" in vid or set("*$?#") & set(vid):
            raise ValueError(f"invalid vehicle id {vid!r}")
        return f"{self.prefix}/vehicle/{vid}"

    def obs(self, vid: str) -> str:
        return f"{self._vehicle(vid)}/obs"

    def cmd(self, vid: str) -> str:
        return f"{self._vehicle(vid)}/cmd"

    def telemetry(self, vid: str) -> str:
        return f"{self._vehicle(vid)}/telemetry"

    def info(self, vid: str) -> str:
        return f"{self._vehicle(vid)}/info"

    def sim_reset(self, vid: str) -> str:
        return f"{self._vehicle(vid)}/sim/reset"

    def sim_pose(self, vid: str) -> str:
        return f"{self._vehicle(vid)}/sim/pose"

    def sim_arena(self, vid: str) -> str:
        return f"{self._vehicle(vid)}/sim/arena"

    def alive_vehicle(self, vid: str = "*") -> str:
        return f"{self.prefix}/alive/vehicle/{vid}"

    def alive_server(self, sid: str = "*") -> str:
        return f"{self.prefix}/alive/server/{sid}"

    def session_status(self, sid: str = "*") -> str:
        return f"{self.prefix}/session/{sid}/status"

    # A fleet across machines (protocol/fleet.py): actors' batches, the learner's progress and weights.
    def fleet_transitions(self, sid: str, actor: str = "*") -> str:
        return f"{self.prefix}/session/{sid}/fleet/transitions/{actor}"

    def fleet_progress(self, sid: str) -> str:
        return f"{self.prefix}/session/{sid}/fleet/progress"

    def fleet_weights(self, sid: str) -> str:
        return f"{self.prefix}/session/{sid}/fleet/weights"

    def alive_actor(self, sid: str, actor: str = "*") -> str:
        return f"{self.prefix}/alive/actor/{sid}/{actor}"

    def vehicle_of(self, key: str) -> str:
        """The vehicle id in a vehicle or liveliness key."""
        parts = str(key).split("/")
        pre = self.prefix.split("/")
        if parts[:len(pre)] == pre:  # skip the prefix: it may itself contain "vehicle"
            parts = parts[len(pre):]
        for marker in ("vehicle",):
            if marker in parts:
                i = parts.index(marker)
                if i + 1 < len(parts):
                    return parts[i + 1]
        raise ValueError(f"no vehicle id in key {key!r}")
