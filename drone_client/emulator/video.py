"""The emulator's video: libx264 through PyAV, tuned as the drone's stream is (no
B-frames, zero-latency, an IDR every second with SPS/PPS), each frame in a PaVE header."""

from fractions import Fraction

import av
import numpy as np

from drone_client.pave import CODEC_H264, FRAME_IDR, FRAME_P, PaVEHeader, build


def nal_units(data: bytes) -> list[bytes]:
    """Annex B NAL units, each with its start code."""
    starts, i = [], data.find(b"\x00\x00\x01")
    while i >= 0:
        starts.append(i - 1 if i > 0 and data[i - 1] == 0 else i)
        i = data.find(b"\x00\x00\x01", i + 3)
    return [data[a:b] for a, b in zip(starts, starts[1:] + [len(data)])]


def _nal_type(nal: bytes) -> int:
    head = nal.find(b"\x00\x00\x01") + 3
    return nal[head] & 0x1F


class PaVEEncoder:
    def __init__(self, width: int = 640, height: int = 360, fps: int = 30, bitrate_kbps: int = 1000,
                 header_size: int = 64):
        self.w, self.h, self.header_size = width, height, header_size
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height, ctx.pix_fmt = width, height, "yuv420p"
        ctx.time_base = Fraction(1, fps)
        ctx.framerate = Fraction(fps, 1)
        ctx.bit_rate = bitrate_kbps * 1000
        ctx.gop_size = fps
        ctx.max_b_frames = 0
        ctx.thread_count = 1  # one frame in, one packet out, without a thread pool's delay
        ctx.options = {"preset": "ultrafast", "tune": "zerolatency",
                       "x264-params": f"keyint={fps}:min-keyint={fps}:scenecut=0:bframes=0:repeat-headers=1"}
        self.ctx = ctx
        self.frame_number = 0

    def encode(self, rgb: np.ndarray, timestamp_ms: int) -> list[bytes]:
        """PaVE-framed H.264 for one picture (usually one frame)."""
        pic = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")
        pic.pts = self.frame_number
        out = []
        for packet in self.ctx.encode(pic):
            data = bytes(packet)
            key = bool(packet.is_keyframe)
            sps = pps = 0
            if key:
                for nal in nal_units(data):
                    t = _nal_type(nal)
                    sps, pps = (len(nal), pps) if t == 7 else (sps, len(nal)) if t == 8 else (sps, pps)
            self.frame_number += 1
            h = PaVEHeader(version=2, codec=CODEC_H264, header_size=self.header_size, payload_size=len(data),
                           encoded_width=self.w, encoded_height=(self.h + 15) // 16 * 16, display_width=self.w,
                           display_height=self.h, frame_number=self.frame_number, timestamp_ms=timestamp_ms,
                           frame_type=FRAME_IDR if key else FRAME_P, sps_size=sps, pps_size=pps)
            out.append(build(h, data))
        return out
