"""Binary codec: a UTF-8 JSON header in the Zenoh attachment, binary parts in the payload.

Header: {"v": 1, "type": "Observation", "body": {...},
         "parts": [{"name": "frame", "encoding": "jpeg", "length": 1234},
                   {"name": "depth", "encoding": "png-u16-mm", "length": 567, "eval_only": true}]}
The payload is the parts' bytes concatenated in header order. No pickle anywhere.
"""

import json
from typing import TypeVar

import cv2
import numpy as np
from pydantic import BaseModel, ValidationError

from protocol.errors import ProtocolError
from protocol.fleet import FLEET_TYPES, BlobMessage
from protocol.messages import MESSAGE_TYPES, PROTOCOL_VERSION, Observation

DEFAULT_MAX_BYTES = 8 * 1024 * 1024
TYPES = {**MESSAGE_TYPES, **FLEET_TYPES}
# The JPEG quality vehicles send frames at: what acting, the replay store and evaluation all see.
WIRE_JPEG_QUALITY = 90
MAX_HEADER_BYTES = 64 * 1024  # a real header is under 1 KB; a big one is an attack on the JSON parser
FRAME_ENCODINGS = ("jpeg", "rgb8")
DEPTH_ENCODING = "png-u16-mm"  # uint16 millimetres in a 16-bit PNG; 0 means no return
DEPTH_MAX_M = 65.535

M = TypeVar("M", bound=BaseModel)


def encode(msg: BaseModel, *, frame_encoding: str = "jpeg", jpeg_quality: int = WIRE_JPEG_QUALITY
           ) -> tuple[bytes, bytes]:
    """Returns (payload, attachment)."""
    parts: list[tuple[dict, bytes]] = []
    if isinstance(msg, Observation):
        if msg.frame is None:
            raise ValueError("an Observation needs a frame")
        parts.append(_encode_frame(msg, frame_encoding, jpeg_quality))
        if msg.depth is not None:
            parts.append(_encode_depth(msg))
    elif isinstance(msg, BlobMessage):
        if missing := [n for n in msg.BLOBS if n not in msg.blobs]:
            raise ValueError(f"a {type(msg).__name__} needs its {missing} part")
        parts += [({"name": n, "encoding": "raw", "length": len(msg.blobs[n])}, bytes(msg.blobs[n])) for n in msg.BLOBS]
    header = {
        "v": PROTOCOL_VERSION,
        "type": type(msg).__name__,
        "body": msg.model_dump(mode="json"),
        "parts": [meta for meta, _ in parts],
    }
    return b"".join(data for _, data in parts), json.dumps(header, separators=(",", ":")).encode()


def decode(payload: bytes, attachment: bytes | None, expect: type[M] | None = None,
           max_bytes: int = DEFAULT_MAX_BYTES, *, camera: tuple[int, int] | None = None) -> M:
    """Decodes one message or raises ProtocolError naming why it cannot be trusted.

    `camera` (width, height): the camera size an Observation must have, checked before any image
    is decoded. Each image's own header must match the message's before it is decoded, so a
    small file cannot unpack into a huge one.
    """
    size = len(payload) + len(attachment or b"")
    if size > max_bytes:
        raise ProtocolError("oversize", f"message is {size} bytes, the cap is {max_bytes}")
    header = _header(attachment)
    if header.get("v") != PROTOCOL_VERSION:
        raise ProtocolError("version", f"unknown protocol version {header.get('v')!r} (this side speaks {PROTOCOL_VERSION})")
    name = header.get("type")
    cls = TYPES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ProtocolError("type", f"unknown message type {name!r}")
    if expect is not None and cls is not expect:
        raise ProtocolError("type", f"expected {expect.__name__}, got {name}")
    body = header.get("body")
    if not isinstance(body, dict):
        raise ProtocolError("header", "header has no 'body' object")
    if "v" in cls.model_fields and body.get("v", PROTOCOL_VERSION) != PROTOCOL_VERSION:
        raise ProtocolError("version", f"unknown {name} version {body.get('v')!r}")
    parts = _split_parts(header.get("parts", []), payload, cls.BLOBS if issubclass(cls, BlobMessage) else
                         ("frame", "depth"))
    try:
        msg = cls.model_validate(body)
    except ValidationError as e:
        raise ProtocolError("value", _describe(name, e)) from None
    if isinstance(msg, Observation):
        if camera is not None and (msg.width, msg.height) != tuple(camera):
            raise ProtocolError("image", f"observation is {msg.width}x{msg.height}, this vehicle's camera is "
                                         f"{camera[0]}x{camera[1]}")
        _attach_images(msg, parts)
    elif issubclass(cls, BlobMessage):
        if missing := [n for n in cls.BLOBS if n not in parts]:
            raise ProtocolError("parts", f"{name} has no {missing} part")
        if bad := [n for n, (enc, _) in parts.items() if enc != "raw"]:
            raise ProtocolError("parts", f"{name} part(s) {bad} are not raw bytes")
        msg.blobs = {n: bytes(data) for n, (_, data) in parts.items()}
    elif parts:
        raise ProtocolError("parts", f"{name} carries no binary parts, got {sorted(parts)}")
    return msg


def _header(attachment: bytes | None) -> dict:
    if not attachment:
        raise ProtocolError("header", "no header in the attachment")
    if len(attachment) > MAX_HEADER_BYTES:
        raise ProtocolError("oversize", f"header is {len(attachment)} bytes, the cap is {MAX_HEADER_BYTES}")
    try:
        header = json.loads(bytes(attachment).decode("utf-8"))
    except RecursionError:
        raise ProtocolError("header", "header JSON is nested too deep") from None
    except UnicodeDecodeError as e:
        raise ProtocolError("header", f"header is not UTF-8: {e.reason} at byte {e.start}") from None
    except json.JSONDecodeError as e:
        raise ProtocolError("header", f"header is not JSON: {e.msg} at char {e.pos}") from None
    if not isinstance(header, dict):
        raise ProtocolError("header", "header is not a JSON object")
    return header


def _split_parts(metas, payload: bytes, names=("frame", "depth")) -> dict[str, tuple[str, memoryview]]:
    if not isinstance(metas, list):
        raise ProtocolError("parts", "'parts' is not a list")
    out: dict[str, tuple[str, memoryview]] = {}
    view, offset = memoryview(payload), 0
    for i, meta in enumerate(metas):
        if not isinstance(meta, dict):
            raise ProtocolError("parts", f"part {i} is not an object")
        name, enc, length = meta.get("name"), meta.get("encoding"), meta.get("length")
        if name not in names:
            raise ProtocolError("parts", f"part {i} has unknown name {name!r}")
        if name in out:
            raise ProtocolError("parts", f"part {name!r} appears twice")
        if type(length) is not int or length < 0:
            raise ProtocolError("parts", f"part {name!r} has invalid length {length!r}")
        if offset + length > len(payload):
            raise ProtocolError("parts", f"part lengths add up past the payload ({offset + length} > {len(payload)} bytes)")
        out[name] = (enc, view[offset:offset + length])
        offset += length
    if offset != len(payload):
        raise ProtocolError("parts", f"part lengths add up to {offset} bytes but the payload has {len(payload)}")
    return out


def _describe(name: str, e: ValidationError) -> str:
    first = e.errors()[0]
    loc = ".".join(str(x) for x in first["loc"]) or "(root)"
    more = f" (+{e.error_count() - 1} more)" if e.error_count() > 1 else ""
    return f"{name}.{loc}: {first['msg']}{more}"


def on_the_wire(frame: np.ndarray, encoding: str = "jpeg", quality: int = WIRE_JPEG_QUALITY) -> np.ndarray:
    """The frame a server decodes after a vehicle sent `frame`: for frames that never cross a bus (the
    baselines' data, rendered in process), so that they are the frames flights see."""
    h, w = frame.shape[:2]
    obs = Observation(vehicle="local", seq=0, cmd_seq=0, t_capture_ns=0, width=w, height=h, frame=frame)
    meta, data = _encode_frame(obs, encoding, quality)
    _attach_images(obs, {"frame": (meta["encoding"], memoryview(data))})
    return obs.frame


def _encode_frame(obs: Observation, encoding: str, quality: int) -> tuple[dict, bytes]:
    frame = obs.frame
    if frame.dtype != np.uint8 or frame.shape != (obs.height, obs.width, 3):
        raise ValueError(f"frame must be uint8 {obs.height}x{obs.width}x3, got {frame.dtype} {frame.shape}")
    if encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            raise ValueError("JPEG encoding failed")
        data = buf.tobytes()
    elif encoding == "rgb8":
        data = np.ascontiguousarray(frame).tobytes()
    else:
        raise ValueError(f"unknown frame encoding {encoding!r}, use one of {FRAME_ENCODINGS}")
    return {"name": "frame", "encoding": encoding, "length": len(data)}, data


def _encode_depth(obs: Observation) -> tuple[dict, bytes]:
    depth = np.asarray(obs.depth, dtype=np.float32)
    if depth.shape != (obs.height, obs.width):
        raise ValueError(f"depth must be {obs.height}x{obs.width}, got {depth.shape}")
    mm = depth * np.float32(1000.0)
    mm[~(mm >= 0.0)] = 0.0  # NaN and negative: no return
    mm = np.minimum(mm, np.float32(65535.0), out=mm)
    mm = np.rint(mm, out=mm).astype(np.uint16)
    ok, buf = cv2.imencode(".png", mm, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("PNG encoding failed")
    data = buf.tobytes()
    return {"name": "depth", "encoding": DEPTH_ENCODING, "length": len(data), "eval_only": True}, data


def _attach_images(obs: Observation, parts: dict[str, tuple[str, memoryview]]) -> None:
    if "frame" not in parts:
        raise ProtocolError("parts", "Observation has no 'frame' part")
    h, w = obs.height, obs.width
    enc, data = parts["frame"]
    if enc == "jpeg":
        _check_size("frame", jpeg_size(data), w, h)
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if len(data) else None
        if img is None:
            raise ProtocolError("image", f"frame is not a decodable JPEG ({len(data)} bytes)")
        frame = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif enc == "rgb8":
        if len(data) != h * w * 3:
            raise ProtocolError("image", f"rgb8 frame has {len(data)} bytes, {w}x{h}x3 needs {h * w * 3}")
        frame = np.frombuffer(data, np.uint8).reshape(h, w, 3).copy()
    else:
        raise ProtocolError("image", f"unknown frame encoding {enc!r}")
    if frame.shape != (h, w, 3):
        raise ProtocolError("image", f"frame is {frame.shape[1]}x{frame.shape[0]}, header says {w}x{h}")
    obs.frame = frame
    obs.wire_frame, obs.wire_encoding = bytes(data), enc
    if "depth" in parts:
        enc, data = parts["depth"]
        if enc != DEPTH_ENCODING:
            raise ProtocolError("image", f"unknown depth encoding {enc!r}")
        pw, ph, bits, channels = png_header(data)
        if (bits, channels, ph, pw) != (16, 1, h, w):  # checked before decoding, worded as the decoded check
            shape = (ph, pw) if channels == 1 else (ph, pw, channels)
            raise ProtocolError("image", f"depth is {'uint16' if bits == 16 else 'uint8'} {shape}, "
                                         f"expected uint16 ({h}, {w})")
        mm = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if len(data) else None
        if mm is None:
            raise ProtocolError("image", f"depth is not a decodable PNG ({len(data)} bytes)")
        if mm.dtype != np.uint16 or mm.shape != (h, w):
            raise ProtocolError("image", f"depth is {mm.dtype} {mm.shape}, expected uint16 ({h}, {w})")
        obs.depth = mm.astype(np.float32) / 1000.0


def _check_size(part: str, found: tuple[int, int], w: int, h: int) -> None:
    if found != (w, h):
        raise ProtocolError("image", f"{part} image header says {found[0]}x{found[1]}, the message says {w}x{h}")


_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}  # frame headers


def jpeg_size(data) -> tuple[int, int]:
    """(width, height) from a JPEG's frame header, read without decoding; ProtocolError if there is none."""
    b = bytes(data)
    if b[:2] != b"\xff\xd8":
        raise ProtocolError("image", f"frame is not a decodable JPEG ({len(data)} bytes): no start-of-image marker")
    i = 2
    while i + 4 <= len(b):
        if b[i] != 0xFF:
            break
        marker = b[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        if marker == 0xDA:
            break  # start of scan before any frame header
        if marker in _SOF and i + 9 <= len(b):
            return int.from_bytes(b[i + 7:i + 9], "big"), int.from_bytes(b[i + 5:i + 7], "big")
        i += 2 + int.from_bytes(b[i + 2:i + 4], "big")
    raise ProtocolError("image", f"frame is not a decodable JPEG ({len(data)} bytes): no frame header")


_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # by colour type: grey, RGB, palette, grey+alpha, RGBA


def png_header(data) -> tuple[int, int, int, int]:
    """(width, height, bit depth, channels) from a PNG's IHDR chunk, read without decoding."""
    b = bytes(data[:26])
    if len(b) < 26 or b[:8] != b"\x89PNG\r\n\x1a\n" or b[12:16] != b"IHDR" or b[25] not in _PNG_CHANNELS:
        raise ProtocolError("image", f"depth is not a decodable PNG ({len(data)} bytes): no valid IHDR header")
    return int.from_bytes(b[16:20], "big"), int.from_bytes(b[20:24], "big"), b[24], _PNG_CHANNELS[b[25]]
