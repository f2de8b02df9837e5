"""PaVE: the header the drone puts before each H.264 frame on TCP 5555.

The header is at least 64 bytes (68 on some 2.x firmware); `header_size` says how many
to skip, `payload_size` how many H.264 bytes follow. `PaVEReader` splits a byte stream
into frames and resynchronises on the next "PaVE" after garbage.
"""

import struct
from dataclasses import dataclass

SIGNATURE = b"PaVE"
MIN_HEADER = 64
MAX_HEADER = 255
MAX_PAYLOAD = 1 << 20  # a 720p IDR is ~100 kB; anything past a megabyte is garbage
CODEC_H264 = 4

FRAME_IDR, FRAME_I, FRAME_P, FRAME_HEADERS = 1, 2, 3, 4

_FMT = struct.Struct("<4sBBHIHHHHIIBBBBIIHBBBB2sI12s")
assert _FMT.size == MIN_HEADER


class PaVEError(ValueError):
    pass


@dataclass(frozen=True)
class PaVEHeader:
    version: int
    codec: int
    header_size: int
    payload_size: int
    encoded_width: int
    encoded_height: int
    display_width: int
    display_height: int
    frame_number: int
    timestamp_ms: int
    frame_type: int
    total_chunks: int = 1
    chunk_index: int = 0
    control: int = 0
    stream_id: int = 1
    total_slices: int = 1
    slice_index: int = 0
    sps_size: int = 0
    pps_size: int = 0

    @property
    def is_key(self) -> bool:
        """A frame the decoder can start from (the SDK's frameIsIFrame)."""
        return self.frame_type in (FRAME_IDR, FRAME_I) and self.slice_index == 0


def parse_header(data: bytes) -> PaVEHeader:
    if len(data) < MIN_HEADER:
        raise PaVEError(f"PaVE header needs {MIN_HEADER} bytes, got {len(data)}")
    (sig, version, codec, header_size, payload_size, ew, eh, dw, dh, frame, ts, chunks, chunk,
     ftype, control, _lw, _uw, stream_id, slices, slice_index, sps, pps, _r2, _adv, _r3) = _FMT.unpack_from(data)
    if sig != SIGNATURE:
        raise PaVEError(f"bad PaVE signature {sig!r}")
    if not MIN_HEADER <= header_size <= MAX_HEADER:
        raise PaVEError(f"PaVE header_size {header_size} outside {MIN_HEADER}..{MAX_HEADER}")
    if payload_size > MAX_PAYLOAD:
        raise PaVEError(f"PaVE payload_size {payload_size} exceeds {MAX_PAYLOAD}")
    return PaVEHeader(version, codec, header_size, payload_size, ew, eh, dw, dh, frame, ts, ftype, chunks, chunk,
                      control, stream_id, slices, slice_index, sps, pps)


def build(h: PaVEHeader, payload: bytes) -> bytes:
    """Header + payload, padding the header to `h.header_size` (the drone's side)."""
    head = _FMT.pack(SIGNATURE, h.version, h.codec, h.header_size, len(payload), h.encoded_width,
                     h.encoded_height, h.display_width, h.display_height, h.frame_number & 0xFFFFFFFF,
                     h.timestamp_ms & 0xFFFFFFFF, h.total_chunks, h.chunk_index, h.frame_type, h.control,
                     0, 0, h.stream_id, h.total_slices, h.slice_index, h.sps_size, h.pps_size, b"\0\0",
                     len(payload), bytes(12))
    return head + bytes(h.header_size - MIN_HEADER) + payload


class PaVEReader:
    """Feed it bytes as they arrive; `frames()` yields complete (header, payload) pairs."""

    def __init__(self):
        self._buf = bytearray()
        self.skipped_bytes = 0  # garbage dropped while resynchronising
        self.bad_headers = 0

    def feed(self, data: bytes) -> None:
        self._buf += data

    def frames(self):
        buf = self._buf
        while True:
            start = buf.find(SIGNATURE)
            if start < 0:
                # Keep the last 3 bytes: they may be the start of a split signature.
                drop = max(0, len(buf) - 3)
                self.skipped_bytes += drop
                del buf[:drop]
                return
            if start:
                self.skipped_bytes += start
                del buf[:start]
            if len(buf) < MIN_HEADER:
                return
            try:
                h = parse_header(buf)
            except PaVEError:
                self.bad_headers += 1
                self.skipped_bytes += 1
                del buf[:1]  # not a real header: look for the next signature
                continue
            end = h.header_size + h.payload_size
            if len(buf) < end:
                return
            payload = bytes(buf[h.header_size:end])
            del buf[:end]
            yield h, payload
