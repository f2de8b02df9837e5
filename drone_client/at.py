"""AT command encoder (the drone's UDP 5556 control channel).

Commands are ASCII, `\r` terminated, numbered from 1 by the sender; float arguments
travel as the int32 bit pattern of their IEEE-754 single. A packet holds whole commands
and at most 1024 bytes.
"""

import struct
from dataclasses import dataclass, field

MAX_PACKET = 1024

# REF: bits 18, 20, 22, 24, 28 are 2-bit trim/axis fields whose neutral value is 1;
# sending 0 there means "trim -1", so every REF carries this base.
REF_BASE = 0x11540000  # 290717696
REF_TAKEOFF = 1 << 9  # START: 1 = fly, 0 = land
REF_EMERGENCY = 1 << 8  # SELECT: toggles emergency

# PCMD flag bits
PCMD_PROGRESSIVE = 1 << 0  # 0: the drone holds its position (hover)
PCMD_COMBINED_YAW = 1 << 1
PCMD_MAGNETO = 1 << 2

# CTRL modes
CTRL_CFG_GET = 4
CTRL_ACK = 5

CALIB_MAGNETOMETER = 0

# Config keys outside the common category apply only to the session/profile/application
# announced by a CONFIG_IDS immediately before them (multiconfig).
_COMMON_KEYS = {
    "general:navdata_demo", "general:com_watchdog", "general:video_enable",
    "control:altitude_max", "control:altitude_min", "control:outdoor", "control:flight_without_shell",
    "control:flight_anim", "leds:leds_anim",
}


def float_bits(x: float) -> int:
    """The int32 with the same bits as the float32 x (0.8 -> 1061997773)."""
    return struct.unpack("<i", struct.pack("<f", x))[0]


def bits_float(i: int) -> float:
    return struct.unpack("<f", struct.pack("<i", i))[0]


def needs_ids(key: str) -> bool:
    """Whether a config key belongs to an application, user or session category."""
    return key not in _COMMON_KEYS


def _quote(s: str) -> str:
    if any(c in s for c in '"\r\n'):
        raise ValueError(f"config strings cannot hold quotes or line breaks: {s!r}")
    return f'"{s}"'


def _clip(x: float) -> float:
    if x != x:
        raise ValueError("a PCMD argument is NaN")
    return max(-1.0, min(1.0, float(x)))


@dataclass
class Ids:
    """Multiconfig identifiers: 8 lowercase hex digits each."""

    session: str = "00000000"
    profile: str = "00000000"
    application: str = "00000000"


@dataclass
class ATEncoder:
    """Numbers and formats commands. Not thread-safe: one sender owns it."""

    seq: int = 0
    ids: Ids = field(default_factory=Ids)

    def _next(self) -> int:
        self.seq += 1
        return self.seq

    def ref(self, takeoff: bool = False, emergency: bool = False) -> str:
        value = REF_BASE | (REF_TAKEOFF if takeoff else 0) | (REF_EMERGENCY if emergency else 0)
        return f"AT*REF={self._next()},{value}\r"

    def pcmd(self, roll: float = 0.0, pitch: float = 0.0, gaz: float = 0.0, yaw: float = 0.0,
             hover: bool = False) -> str:
        """roll/pitch/gaz/yaw in -1..1; negative pitch is nose down (forward), positive
        yaw turns clockwise (right). `hover` (or all zeros) asks the drone to hold position."""
        args = [_clip(roll), _clip(pitch), _clip(gaz), _clip(yaw)]
        flag = 0 if hover or not any(args) else PCMD_PROGRESSIVE
        return f"AT*PCMD={self._next()},{flag}," + ",".join(str(float_bits(a)) for a in args) + "\r"

    def pcmd_mag(self, roll: float = 0.0, pitch: float = 0.0, gaz: float = 0.0, yaw: float = 0.0,
                 hover: bool = False, psi: float = 0.0, psi_accuracy: float = 0.0) -> str:
        """PCMD with the magnetometer heading fields, as the SDK sends on a 2.0 drone."""
        args = [_clip(roll), _clip(pitch), _clip(gaz), _clip(yaw), _clip(psi), _clip(psi_accuracy)]
        flag = 0 if hover or not any(args[:4]) else PCMD_PROGRESSIVE
        return f"AT*PCMD_MAG={self._next()},{flag}," + ",".join(str(float_bits(a)) for a in args) + "\r"

    def ftrim(self) -> str:
        return f"AT*FTRIM={self._next()}\r"

    def calib(self, device: int = CALIB_MAGNETOMETER) -> str:
        return f"AT*CALIB={self._next()},{device}\r"

    def comwdg(self) -> str:
        return f"AT*COMWDG={self._next()}\r"

    def ctrl(self, mode: int) -> str:
        return f"AT*CTRL={self._next()},{mode},0\r"

    def config_ids(self) -> str:
        i = self.ids
        return f"AT*CONFIG_IDS={self._next()},{_quote(i.session)},{_quote(i.profile)},{_quote(i.application)}\r"

    def config(self, key: str, value) -> str:
        """One config, preceded by CONFIG_IDS where the key's category needs it (both in
        one string, so that nothing can come between them)."""
        if isinstance(value, bool):
            value = "TRUE" if value else "FALSE"
        if ":" not in key:
            raise ValueError(f"config key {key!r} is not 'section:name'")
        head = self.config_ids() if needs_ids(key) else ""
        return head + f"AT*CONFIG={self._next()},{_quote(key)},{_quote(str(value))}\r"


def pack(commands: list[str]) -> list[bytes]:
    """Whole commands into as few packets of ≤ 1024 bytes as they fit, in order.

    A CONFIG_IDS+CONFIG pair arrives as one string and stays in one packet."""
    packets, cur = [], b""
    for c in commands:
        data = c.encode("ascii")
        if len(data) > MAX_PACKET:
            raise ValueError(f"an AT command of {len(data)} bytes does not fit a packet")
        if len(cur) + len(data) > MAX_PACKET:
            packets.append(cur)
            cur = b""
        cur += data
    if cur:
        packets.append(cur)
    return packets
