"""Navdata parser (UDP 5554): header, options, checksum, state bits, the demo option.

A packet is u32 magic, u32 drone state, u32 sequence, u32 vision flag, then options
{u16 tag, u16 size (with its 4-byte head), data}, the last being the checksum option
(tag 0xFFFF, size 8): u32 sum of every byte before it. All little-endian.
"""

import struct
from dataclasses import dataclass, field
from enum import IntEnum

MAGIC = 0x55667788
MAGIC_ALT = 0x55667789  # also seen from drones in the field
MAX_SIZE = 4096
TAG_DEMO = 0
TAG_CKS = 0xFFFF
DEMO_SIZE = 148
_HEADER = struct.Struct("<IIII")
_OPTION = struct.Struct("<HH")
_DEMO = struct.Struct("<IIfffifffI")  # the first 44 bytes of navdata_demo_t


class State(IntEnum):
    """Bits of the drone state word."""

    FLY = 0
    VIDEO = 1
    VISION = 2
    CONTROL = 3
    ALTITUDE = 4
    USER_FEEDBACK = 5
    COMMAND_ACK = 6
    CAMERA = 7
    TRAVELLING = 8
    USB = 9
    NAVDATA_DEMO = 10
    NAVDATA_BOOTSTRAP = 11
    MOTORS = 12
    COM_LOST = 13
    SOFTWARE_FAULT = 14
    VBAT_LOW = 15
    USER_EMERGENCY_LANDING = 16
    TIMER_ELAPSED = 17
    MAGNETO_NEEDS_CALIB = 18
    ANGLES_OUT_OF_RANGE = 19
    WIND = 20
    ULTRASOUND = 21
    CUTOUT = 22
    PIC_VERSION = 23
    ATCODEC_THREAD = 24
    NAVDATA_THREAD = 25
    VIDEO_THREAD = 26
    ACQ_THREAD = 27
    CTRL_WATCHDOG = 28
    ADC_WATCHDOG = 29
    COM_WATCHDOG = 30
    EMERGENCY = 31


class CtrlState(IntEnum):
    """Major control state: the high 16 bits of the demo option's ctrl_state."""

    DEFAULT = 0
    INIT = 1
    LANDED = 2
    FLYING = 3
    HOVERING = 4
    TEST = 5
    TRANS_TAKEOFF = 6
    TRANS_GOTOFIX = 7
    TRANS_LANDING = 8
    TRANS_LOOPING = 9


class NavdataError(ValueError):
    """A packet that cannot be trusted; the message names the problem."""


@dataclass(frozen=True)
class Demo:
    ctrl_state: int  # major << 16 | minor
    battery_pct: int
    theta_mdeg: float  # pitch
    phi_mdeg: float  # roll
    psi_mdeg: float  # heading, clockwise positive, ±180000
    altitude_mm: int
    vx_mms: float  # body frame, forward positive
    vy_mms: float
    vz_mms: float
    num_frames: int

    @property
    def major(self) -> int:
        return self.ctrl_state >> 16


@dataclass(frozen=True)
class Navdata:
    state: int
    sequence: int
    vision: int
    options: dict[int, bytes] = field(repr=False)
    checksum: int
    demo: Demo | None = None

    def bit(self, b: State) -> bool:
        return bool(self.state >> b & 1)

    def flags(self) -> list[str]:
        return [s.name for s in State if self.bit(s)]


def checksum(data: bytes) -> int:
    return sum(data) & 0xFFFFFFFF


def parse(data: bytes) -> Navdata:
    """Parses and verifies one packet; raises NavdataError naming what is wrong."""
    n = len(data)
    if n < _HEADER.size + 8:
        raise NavdataError(f"packet of {n} bytes is shorter than a header and a checksum ({_HEADER.size + 8})")
    if n > MAX_SIZE:
        raise NavdataError(f"packet of {n} bytes exceeds the {MAX_SIZE}-byte maximum")
    magic, state, seq, vision = _HEADER.unpack_from(data)
    if magic not in (MAGIC, MAGIC_ALT):
        raise NavdataError(f"bad magic 0x{magic:08x} (expected 0x{MAGIC:08x})")
    options: dict[int, bytes] = {}
    off = _HEADER.size
    while True:
        if off + _OPTION.size > n:
            raise NavdataError(f"packet ends at byte {n} without a checksum option")
        tag, size = _OPTION.unpack_from(data, off)
        if size < _OPTION.size:
            raise NavdataError(f"option tag {tag} at byte {off} has size {size} (< 4)")
        if off + size > n:
            raise NavdataError(f"option tag {tag} at byte {off} of size {size} runs past the packet ({n} bytes)")
        if tag == TAG_CKS:
            if size != 8:
                raise NavdataError(f"checksum option has size {size} (expected 8)")
            (value,) = struct.unpack_from("<I", data, off + 4)
            expect = checksum(data[:off])
            if value != expect:
                raise NavdataError(f"checksum mismatch: packet says {value}, bytes sum to {expect}")
            break
        # Unknown tags (newer firmware sends 28, 29) are kept by size, not interpreted.
        options[tag] = bytes(data[off + 4:off + size])
        off += size
    demo = _demo(options[TAG_DEMO]) if TAG_DEMO in options else None
    return Navdata(state=state, sequence=seq, vision=vision, options=options, checksum=value, demo=demo)


def _demo(body: bytes) -> Demo:
    if len(body) + 4 != DEMO_SIZE:
        raise NavdataError(f"demo option has size {len(body) + 4} (expected {DEMO_SIZE})")
    v = _DEMO.unpack_from(body)
    if any(x != x for x in v[2:9]):
        raise NavdataError("demo option holds NaN")
    return Demo(*v)


def build(state: int, sequence: int, options: list[tuple[int, bytes]] = (), vision: int = 0) -> bytes:
    """A packet with the given options and a correct checksum (the drone's side)."""
    out = bytearray(_HEADER.pack(MAGIC, state & 0xFFFFFFFF, sequence & 0xFFFFFFFF, vision))
    for tag, body in options:
        out += _OPTION.pack(tag, len(body) + 4) + body
    cks = checksum(out)
    out += _OPTION.pack(TAG_CKS, 8) + struct.pack("<I", cks)
    return bytes(out)


def demo_body(d: Demo) -> bytes:
    """The 144-byte demo option body (detection/camera matrices left zero)."""
    head = _DEMO.pack(d.ctrl_state, d.battery_pct, d.theta_mdeg, d.phi_mdeg, d.psi_mdeg, d.altitude_mm,
                      d.vx_mms, d.vy_mms, d.vz_mms, d.num_frames)
    return head + bytes(DEMO_SIZE - 4 - len(head))
