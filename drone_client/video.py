"""H.264 video from TCP 5555: PaVE framing, PyAV decoding, the newest frame only.

A reader thread connects (reconnecting whenever the link drops), splits the stream with
PaVEReader, skips to the newest key frame when it has fallen behind (as the SDK's latency
drop does), decodes, and keeps only the most recent picture.
"""

import logging
import socket
import threading
import time
from dataclasses import dataclass

import av
import numpy as np

from drone_client.pave import CODEC_H264, PaVEHeader, PaVEReader
from drone_client.worker import Worker

log = logging.getLogger("navren.drone.video")


@dataclass
class Frame:
    image: np.ndarray  # H×W×3 uint8 RGB, cropped to the display size
    header: PaVEHeader
    t_recv_ns: int  # host wall clock when its last byte arrived
    index: int  # counts decoded frames on this client


class H264Decoder:
    """PaVE frames in, pictures out; waits for a key frame after a start or an error."""

    def __init__(self):
        self.errors = 0
        self.dropped = 0  # frames skipped while waiting for a key frame
        self.decoded = 0
        self.reset()

    def reset(self) -> None:
        self._ctx = av.CodecContext.create("h264", "r")
        self._synced = False

    def decode(self, h: PaVEHeader, payload: bytes) -> list[av.VideoFrame]:
        if h.codec != CODEC_H264:
            self.errors += 1
            log.warning("frame %d: codec %d is not H.264, dropped", h.frame_number, h.codec)
            return []
        if not self._synced and not h.is_key:
            self.dropped += 1
            return []
        self._synced = True
        try:
            out = self._ctx.decode(av.Packet(payload))
        except av.error.FFmpegError as e:
            self.errors += 1
            log.warning("frame %d (type %d) failed to decode: %s; waiting for the next key frame",
                        h.frame_number, h.frame_type, e)
            self.reset()
            return []
        self.decoded += len(out)
        return out


def to_rgb(picture: av.VideoFrame, h: PaVEHeader) -> np.ndarray:
    img = picture.to_ndarray(format="rgb24")
    dh, dw = h.display_height or img.shape[0], h.display_width or img.shape[1]
    return img[:dh, :dw] if img.shape[0] > dh or img.shape[1] > dw else img


class VideoClient(Worker):
    """`latest()` / `wait_newer(index)` give the newest decoded frame."""

    def __init__(self, host: str, port: int = 5555, timeout_s: float = 2.0, retry_s: float = 0.5):
        super().__init__("video")
        self.host, self.port, self.timeout_s, self.retry_s = host, port, timeout_s, retry_s
        self.decoder = H264Decoder()
        self.connects = 0
        self.latency_drops = 0  # frames skipped to catch up with the newest key frame
        self._cv = threading.Condition()
        self._pic: tuple[av.VideoFrame, PaVEHeader, int] | None = None
        self._frame: Frame | None = None
        self._index = 0

    @property
    def index(self) -> int:
        with self._cv:
            return self._index

    def latest(self) -> Frame | None:
        with self._cv:
            return self._convert()

    def wait_newer(self, index: int, timeout_s: float) -> Frame | None:
        """The newest frame once one newer than `index` has been decoded, else None."""
        with self._cv:
            if not self._cv.wait_for(lambda: self._index > index, timeout_s):
                return None
            return self._convert()

    def _convert(self) -> Frame | None:
        # RGB conversion happens only for a frame someone asks for.
        if self._pic is not None:
            pic, h, t = self._pic
            self._frame = Frame(to_rgb(pic, h), h, t, self._index)
            self._pic = None
        return self._frame

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                with socket.create_connection((self.host, self.port), timeout=self.timeout_s) as sock:
                    sock.settimeout(self.timeout_s)
                    self.connects += 1
                    log.info("video connected to %s:%d", self.host, self.port)
                    self._stream(sock)
            except OSError as e:
                log.warning("video link to %s:%d: %s; reconnecting", self.host, self.port, e)
            self.decoder.reset()
            self._stop.wait(self.retry_s)

    def _stream(self, sock: socket.socket) -> None:
        reader = PaVEReader()
        while not self._stop.is_set():
            data = sock.recv(1 << 16)
            if not data:
                raise ConnectionError("the drone closed the video stream")
            reader.feed(data)
            batch = list(reader.frames())
            if not batch:
                continue
            t = time.time_ns()
            keys = [i for i, (h, _) in enumerate(batch) if h.is_key]
            if len(batch) > 1 and keys and keys[-1] > 0:
                # Behind by several frames: everything before the newest key frame is stale.
                self.latency_drops += keys[-1]
                batch = batch[keys[-1]:]
            for h, payload in batch:
                for pic in self.decoder.decode(h, payload):
                    with self._cv:
                        self._pic, self._index = (pic, h, t), self._index + 1
                        self._cv.notify_all()
