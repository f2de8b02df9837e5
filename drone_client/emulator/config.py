"""The emulated drone's configuration, with the drone's multiconfig rule.

Keys of the common category always apply. Application, user and session keys apply only
when the command right before them was a CONFIG_IDS naming the drone's current ids,
which is why clients that skip CONFIG_IDS see their `video:*` settings ignored.
`custom:*_id` keys switch the current ids (after a CONFIG_IDS that announces them).
"""

import logging

from drone_client.at import needs_ids

log = logging.getLogger("navren.emulator")

DEFAULTS = {
    "general:navdata_demo": "FALSE",
    "general:navdata_options": str(1 << 0 | 1 << 16),  # DEMO | VISION_DETECT
    "general:com_watchdog": "2",
    "general:video_enable": "TRUE",
    "control:altitude_max": "3000",
    "control:altitude_min": "50",
    "control:outdoor": "FALSE",
    "control:euler_angle_max": "0.20943951",  # 12°, in radians
    "control:control_vz_max": "700",  # mm/s
    "control:control_yaw": "1.7453293",  # 100°/s, in radians
    "video:codec_fps": "30",
    "video:video_codec": str(0x81),  # H264_360P
    "video:bitrate": "1000",
    "video:max_bitrate": "1000",
    "video:bitrate_ctrl_mode": "0",
    "video:video_channel": "0",
    "custom:session_id": "00000000",
    "custom:profile_id": "00000000",
    "custom:application_id": "00000000",
}
_ID_KEY = {"custom:session_id": 0, "custom:profile_id": 1, "custom:application_id": 2}


class Config:
    def __init__(self):
        self.values = dict(DEFAULTS)
        self.ignored: list[str] = []  # keys refused by the multiconfig rule, for tests and logs

    def ids(self) -> tuple[str, str, str]:
        v = self.values
        return v["custom:session_id"], v["custom:profile_id"], v["custom:application_id"]

    def apply(self, key: str, value: str, ids_before: tuple[str, str, str] | None) -> bool:
        """Applies one CONFIG; `ids_before` are the ids of an immediately preceding CONFIG_IDS."""
        if key in _ID_KEY:
            if ids_before is None or ids_before[_ID_KEY[key]] != value:
                return self._ignore(key, "an id switch needs a CONFIG_IDS announcing the new id")
        elif needs_ids(key):
            if ids_before is None:
                return self._ignore(key, "no CONFIG_IDS right before it")
            if ids_before != self.ids():
                return self._ignore(key, f"CONFIG_IDS {ids_before} do not match the current ids {self.ids()}")
        if key not in self.values:
            return self._ignore(key, "unknown key")
        self.values[key] = value
        return True

    def _ignore(self, key: str, why: str) -> bool:
        self.ignored.append(key)
        log.info("config %s ignored: %s", key, why)
        return False

    def flag(self, key: str) -> bool:
        return self.values[key].upper() == "TRUE"

    def number(self, key: str) -> float:
        try:
            return float(self.values[key])
        except ValueError:
            return float(DEFAULTS[key])
