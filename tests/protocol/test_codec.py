"""The binary codec: round trips of every message type and every rejection reason.

Header (UTF-8 JSON) travels in the attachment, binary parts (frame, depth) in the payload.
"""

import json

import cv2
import numpy as np
import pytest

from protocol.codec import DEFAULT_MAX_BYTES, DEPTH_ENCODING, DEPTH_MAX_M, decode, encode
from protocol.errors import ProtocolError
from protocol.messages import (
    LEARNED_ACTIONS,
    ArenaPlan,
    MESSAGE_TYPES,
    PROTOCOL_VERSION,
    Action,
    Command,
    FlightState,
    Observation,
    Pose,
    ResetRequest,
    SessionStatus,
    Telemetry,
    VehicleInfo,
)

H, W = 48, 64
U64 = 2**64 - 1


# --------------------------------------------------------------------------- helpers

def smooth_frame(h: int = H, w: int = W) -> np.ndarray:
    """A smooth RGB gradient: JPEG reproduces it closely."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    r = 255.0 * x / max(w - 1, 1)
    g = 255.0 * y / max(h - 1, 1)
    b = 127.5 + 100.0 * np.sin(x / w * np.pi) * np.cos(y / h * np.pi)
    return np.clip(np.stack([r, g, b], axis=-1), 0, 255).astype(np.uint8)


def noise_frame(h: int = H, w: int = W, seed: int = 0) -> np.ndarray:
    """Random bytes: only a lossless encoding reproduces them."""
    return np.random.default_rng(seed).integers(0, 256, size=(h, w, 3), dtype=np.uint8)


def make_obs(h: int = H, w: int = W, *, frame=None, depth=None, **kw) -> Observation:
    fields = dict(vehicle="sim-1", seq=7, cmd_seq=6, t_capture_ns=1_000, width=w, height=h)
    fields.update(kw)
    return Observation(frame=smooth_frame(h, w) if frame is None else frame, depth=depth, **fields)


def telemetry() -> Telemetry:
    return Telemetry(vehicle="d1", t_ns=123, battery_pct=55.5, altitude_m=1.25, state=FlightState.flying)


def header_of(attachment: bytes) -> dict:
    return json.loads(attachment.decode("utf-8"))


def rebuild(header: dict) -> bytes:
    # json.dumps writes NaN / Infinity literals (allow_nan defaults to True).
    return json.dumps(header).encode("utf-8")


def reject(payload, attachment, reason: str, *needles: str, **kw) -> ProtocolError:
    """Asserts decode raises ProtocolError(reason) and that its message names every needle."""
    with pytest.raises(ProtocolError) as ei:
        decode(payload, attachment, **kw)
    e = ei.value
    assert e.reason == reason, f"expected reason {reason!r}, got {e.reason!r}: {e}"
    assert isinstance(e, ValueError)
    text = str(e)
    assert text.startswith(f"{reason}: ")
    assert e.detail in text
    for n in needles:
        assert n in text, f"{n!r} not in {text!r}"
    return e


def mutate(msg, fn, **encode_kw) -> tuple[bytes, bytes]:
    """Encodes msg, applies fn(header) (which may return a new header), returns (payload, attachment)."""
    payload, att = encode(msg, **encode_kw)
    h = header_of(att)
    out = fn(h)
    return payload, rebuild(h if out is None else out)


def with_part(obs: Observation, name: str, encoding: str, data: bytes, **extra) -> tuple[bytes, bytes]:
    """An Observation whose frame (and optionally depth) part is replaced by raw bytes."""
    payload, att = encode(obs, frame_encoding="rgb8")
    h = header_of(att)
    parts = {p["name"]: p for p in h["parts"]}
    offsets, off = {}, 0
    for p in h["parts"]:
        offsets[p["name"]] = (off, off + p["length"])
        off += p["length"]
    chunks = {n: payload[a:b] for n, (a, b) in offsets.items()}
    chunks[name] = data
    parts[name] = {"name": name, "encoding": encoding, "length": len(data), **extra}
    order = [p["name"] for p in h["parts"]] + ([name] if name not in offsets else [])
    h["parts"] = [parts[n] for n in order]
    return b"".join(chunks[n] for n in order), rebuild(h)


def png(arr: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", arr)
    assert ok
    return buf.tobytes()


def jpeg(rgb: np.ndarray, quality: int = 90) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return buf.tobytes()


# --------------------------------------------------------------------------- round trips

NON_OBS_SAMPLES = [
    *(Command(vehicle="d1", seq=i + 1, action=a, obs_seq=i, obs_t_send_ns=10 * i, t_send_ns=20 * i)
      for i, a in enumerate(Action)),
    Command(vehicle="d1", seq=U64, action=Action.forward, obs_seq=U64, obs_t_send_ns=U64, t_send_ns=U64),
    telemetry(),
    *(Telemetry(vehicle="d.2_x-y", t_ns=U64, battery_pct=b, altitude_m=alt, state=s)
      for s, b, alt in zip(FlightState, (0.0, 100.0, 12.5, 99.9, 1.0, 50.0, 0.5),
                           (-10.0, 100.0, 0.0, 3.3, -1.5, 7.0, 0.01))),
    VehicleInfo(vehicle="sim-1", kind="sim", camera_width=640, camera_height=480, hfov_deg=90.0,
                vfov_deg=73.7, primitives=list(Action), frame_encoding="rgb8", arena="hallway", starts=12),
    VehicleInfo(vehicle="ar1", kind="ardrone", camera_width=320, camera_height=240, hfov_deg=92.0,
                vfov_deg=70.0, primitives=list(LEARNED_ACTIONS)),
    ArenaPlan(name="office-100003", walls=[{"a": [0, 0], "b": [4.5, 0]}], objects=[{"kind": "box", "at": [1, 2]}],
              starts=[{"x": 1.0, "y": 1.0, "yaw": 90.0}]),
    SessionStatus(session="s1", vehicle="d1", phase="online", step=1234, episode=5, p_greedy=0.875,
                  loss=0.0321, reward=-0.5, action=Action.left, q_values=[0.1, -2.5, 3.75],
                  d_l=1.5, d_c=2.25, d_r=0.75, crashed=True, virtual_crashes=3, collisions=2,
                  distance_m=42.5, rejects=1, depth_estimator="monodepth"),
    SessionStatus(session="s2", vehicle="d1", phase="idle", step=0),
    ResetRequest(start=3),
    ResetRequest(start=0, seed=2**32 - 1),
    ResetRequest(pose=Pose(x=1.5, y=-2.25, z=1.0, yaw_deg=-90.0)),
    ResetRequest(),
    Pose(x=0.125, y=-3.5, z=1.2, yaw_deg=359.5),
    Pose(x=-1e4, y=1e4, z=-1e3, yaw_deg=-360.0),
]


@pytest.mark.parametrize("msg", NON_OBS_SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_non_observation(msg):
    payload, att = encode(msg)
    assert payload == b""
    assert isinstance(att, bytes)
    h = header_of(att)
    assert h["v"] == PROTOCOL_VERSION
    assert h["type"] == type(msg).__name__
    assert h["parts"] == []
    out = decode(payload, att)
    assert type(out) is type(msg)
    assert out == msg
    assert out.model_dump() == msg.model_dump()
    # and with expect= the right class
    assert decode(payload, att, expect=type(msg)) == msg


def test_round_trip_command_keeps_enum():
    for a in Action:
        out = decode(*encode(Command(vehicle="d1", seq=1, action=a)), expect=Command)
        assert out.action is a


def test_round_trip_session_status_q_values_exact():
    q = [0.1, -2.5, 3.75, 1e-9, 123456.789]
    msg = SessionStatus(session="s1", vehicle="d1", phase="online", step=9, q_values=q)
    out = decode(*encode(msg), expect=SessionStatus)
    assert out.q_values == q
    assert out.phase == "online"


def test_round_trip_reset_request_start_and_pose():
    out = decode(*encode(ResetRequest(start=4)), expect=ResetRequest)
    assert out.start == 4 and out.pose is None and out.seed is None
    out = decode(*encode(ResetRequest(pose=Pose(x=1, y=2, z=0.5, yaw_deg=45))), expect=ResetRequest)
    assert out.start is None
    assert out.pose == Pose(x=1.0, y=2.0, z=0.5, yaw_deg=45.0)


def _obs_fields_equal(a: Observation, b: Observation):
    assert a.model_dump() == b.model_dump()
    for f in ("vehicle", "seq", "cmd_seq", "t_capture_ns", "t_send_ns", "exec_ns", "width", "height",
              "collided", "pose"):
        assert getattr(a, f) == getattr(b, f), f


def test_observation_rgb8_bit_exact():
    frame = noise_frame()
    obs = make_obs(frame=frame, seq=U64, cmd_seq=U64 - 1, t_capture_ns=U64, t_send_ns=5, exec_ns=77,
                   collided=True, pose=Pose(x=1, y=2, z=1, yaw_deg=10))
    payload, att = encode(obs, frame_encoding="rgb8")
    assert len(payload) == H * W * 3
    out = decode(payload, att, expect=Observation)
    _obs_fields_equal(obs, out)
    assert out.frame.dtype == np.uint8 and out.frame.shape == (H, W, 3)
    np.testing.assert_array_equal(out.frame, frame)
    assert out.depth is None
    assert out.frame.flags.writeable  # a copy, not a view into the payload


def test_observation_jpeg_close_on_smooth_image():
    frame = smooth_frame()
    obs = make_obs(frame=frame, collided=False)
    payload, att = encode(obs, frame_encoding="jpeg", jpeg_quality=90)
    assert payload[:2] == b"\xff\xd8"  # JPEG SOI marker
    assert header_of(att)["parts"][0]["encoding"] == "jpeg"
    out = decode(payload, att, expect=Observation)
    _obs_fields_equal(obs, out)
    assert out.frame.dtype == np.uint8 and out.frame.shape == (H, W, 3)
    err = np.abs(out.frame.astype(np.int16) - frame.astype(np.int16))
    assert err.mean() < 3.0, err.mean()
    # channel order preserved (RGB in, RGB out): red grows with x, green with y
    assert out.frame[:, -1, 0].mean() > 200 and out.frame[:, 0, 0].mean() < 50
    assert out.frame[-1, :, 1].mean() > 200 and out.frame[0, :, 1].mean() < 50


def test_jpeg_quality_changes_size():
    obs = make_obs(frame=noise_frame())
    lo, _ = encode(obs, jpeg_quality=20)
    hi, _ = encode(obs, jpeg_quality=95)
    assert len(lo) < len(hi)


def test_default_frame_encoding_is_jpeg():
    payload, att = encode(make_obs())
    assert header_of(att)["parts"][0]["encoding"] == "jpeg"


@pytest.mark.parametrize("enc", ["jpeg", "rgb8"])
def test_observation_with_depth(enc):
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.1, 30.0, size=(H, W)).astype(np.float32)
    depth[0, :5] = 0.0
    depth[1, 0] = 65.535
    depth[1, 1] = 70.0
    depth[1, 2] = 1000.0
    depth[2, 0] = 0.0004  # rounds to 0 mm
    depth[2, 1] = 0.0006  # rounds to 1 mm
    depth[2, 2] = -3.0  # negative clips to 0
    obs = make_obs(depth=depth)
    payload, att = encode(obs, frame_encoding=enc)
    out = decode(payload, att, expect=Observation)
    _obs_fields_equal(obs, out)
    assert out.depth is not None
    assert out.depth.dtype == np.float32 and out.depth.shape == (H, W)
    expected = np.clip(depth, 0.0, DEPTH_MAX_M)
    assert np.max(np.abs(out.depth - expected)) <= 0.0005 + 1e-5  # within 1 mm (half a mm by rounding, plus float32)
    assert np.all(out.depth[0, :5] == 0.0)  # 0 stays 0 (no return)
    assert out.depth[1, 0] == pytest.approx(65.535, abs=1e-4)
    assert out.depth[1, 1] == pytest.approx(DEPTH_MAX_M, abs=1e-4)  # beyond 65.535 m clips
    assert out.depth[1, 2] == pytest.approx(DEPTH_MAX_M, abs=1e-4)
    assert out.depth[2, 0] == 0.0
    assert out.depth[2, 1] == pytest.approx(0.001, abs=1e-6)
    assert out.depth[2, 2] == 0.0
    if enc == "rgb8":
        np.testing.assert_array_equal(out.frame, obs.frame)


def test_depth_nan_and_inf_are_encoded_safely():
    depth = np.full((H, W), 2.0, dtype=np.float32)
    depth[0, 0] = np.nan
    depth[0, 1] = np.inf
    out = decode(*encode(make_obs(depth=depth)), expect=Observation)
    assert out.depth[0, 0] == 0.0
    assert out.depth[0, 1] == pytest.approx(DEPTH_MAX_M, abs=1e-4)
    assert np.all(np.isfinite(out.depth))
    assert out.depth[5, 5] == pytest.approx(2.0, abs=1e-6)


def test_depth_part_is_eval_only_and_parts_layout():
    depth = np.ones((H, W), dtype=np.float32)
    payload, att = encode(make_obs(depth=depth), frame_encoding="rgb8")
    h = header_of(att)
    assert [p["name"] for p in h["parts"]] == ["frame", "depth"]
    frame_meta, depth_meta = h["parts"]
    assert depth_meta["eval_only"] is True
    assert depth_meta["encoding"] == DEPTH_ENCODING == "png-u16-mm"
    assert not frame_meta.get("eval_only", False)
    assert frame_meta == {"name": "frame", "encoding": "rgb8", "length": H * W * 3}
    assert frame_meta["length"] + depth_meta["length"] == len(payload)
    assert payload[frame_meta["length"]:][:8] == b"\x89PNG\r\n\x1a\n"
    # the body carries no image arrays
    assert "frame" not in h["body"] and "depth" not in h["body"]
    assert h["body"]["width"] == W and h["body"]["height"] == H


def test_every_message_type_has_a_round_trip():
    covered = {type(m).__name__ for m in NON_OBS_SAMPLES} | {"Observation"}
    assert covered == set(MESSAGE_TYPES)


def test_header_is_compact_utf8_json():
    msg = SessionStatus(session="s1", vehicle="d1", phase="fly", step=1, depth_estimator="tiefe-ü")
    payload, att = encode(msg)
    att.decode("utf-8")
    assert decode(payload, att).depth_estimator == "tiefe-ü"


def test_decode_accepts_memoryview_and_bytearray():
    payload, att = encode(make_obs(frame=noise_frame()), frame_encoding="rgb8")
    out = decode(bytearray(payload), bytearray(att))
    np.testing.assert_array_equal(out.frame, noise_frame())


# --------------------------------------------------------------------------- encode refuses

def test_encode_refuses_observation_without_frame():
    obs = Observation(vehicle="d1", seq=0, cmd_seq=0, t_capture_ns=0, width=W, height=H)
    with pytest.raises(ValueError, match="frame"):
        encode(obs)


@pytest.mark.parametrize("frame", [
    np.zeros((W, H, 3), np.uint8),  # transposed
    np.zeros((H, W), np.uint8),  # grey
    np.zeros((H, W, 4), np.uint8),  # RGBA
    np.zeros((H, W, 3), np.float32),  # wrong dtype
    np.zeros((H + 1, W, 3), np.uint8),
], ids=["transposed", "grey", "rgba", "float", "taller"])
@pytest.mark.parametrize("enc", ["jpeg", "rgb8"])
def test_encode_refuses_wrongly_shaped_frame(frame, enc):
    obs = make_obs(frame=frame)
    with pytest.raises(ValueError, match=f"{H}x{W}x3"):
        encode(obs, frame_encoding=enc)


def test_encode_refuses_unknown_frame_encoding():
    with pytest.raises(ValueError, match="png"):
        encode(make_obs(), frame_encoding="png")


def test_encode_refuses_wrongly_shaped_depth():
    with pytest.raises(ValueError, match="depth"):
        encode(make_obs(depth=np.zeros((W, H), np.float32)))


# --------------------------------------------------------------------------- header rejections

@pytest.mark.parametrize("att", [None, b""])
def test_reject_no_attachment(att):
    payload, _ = encode(telemetry())
    reject(payload, att, "header", "no header")


def test_reject_non_utf8_header():
    _, att = encode(telemetry())
    reject(b"", b"\xff\xfe" + att, "header", "UTF-8", "byte 0")


def test_reject_non_json_header():
    reject(b"", b'{"v": 1, "type": ', "header", "not JSON")
    reject(b"", b"hello", "header", "not JSON")


@pytest.mark.parametrize("text", [b"[1, 2]", b"1", b'"Telemetry"', b"null"])
def test_reject_header_not_object(text):
    reject(b"", text, "header", "not a JSON object")


@pytest.mark.parametrize("v", [2, 0, "1", None])
def test_reject_unknown_header_version(v):
    def f(h):
        h["v"] = v
    reject(*mutate(telemetry(), f), "version", "version", repr(v))


def test_reject_missing_header_version():
    reject(*mutate(telemetry(), lambda h: h.pop("v") and None), "version", "None")


@pytest.mark.parametrize("msg", [telemetry(), make_obs()], ids=["Telemetry", "Observation"])
def test_reject_body_version_2(msg):
    def f(h):
        h["body"]["v"] = 2
    e = reject(*mutate(msg, f), "version", type(msg).__name__, "2")
    assert "version" in str(e)


@pytest.mark.parametrize("name", ["Bogus", "observation", "BaseModel", "ProtocolError"])
def test_reject_unknown_type(name):
    def f(h):
        h["type"] = name
    reject(*mutate(telemetry(), f), "type", repr(name))


@pytest.mark.parametrize("name", [5, None, ["Telemetry"]])
def test_reject_non_string_type(name):
    def f(h):
        h["type"] = name
    reject(*mutate(telemetry(), f), "type", "unknown message type")


def test_reject_missing_type():
    reject(*mutate(telemetry(), lambda h: h.pop("type") and None), "type", "None")


def test_reject_expect_mismatch():
    payload, att = encode(telemetry())
    reject(payload, att, "type", "Command", "Telemetry", expect=Command)
    payload, att = encode(make_obs())
    reject(payload, att, "type", "expected Telemetry", "Observation", expect=Telemetry)


@pytest.mark.parametrize("body", [None, [], "x", 3])
def test_reject_body_not_object(body):
    def f(h):
        h["body"] = body
    reject(*mutate(telemetry(), f), "header", "body")


# --------------------------------------------------------------------------- parts rejections

@pytest.mark.parametrize("parts", [{"name": "frame"}, "frame", 3, None])
def test_reject_parts_not_a_list(parts):
    def f(h):
        h["parts"] = parts
    reject(*mutate(make_obs(), f), "parts", "'parts' is not a list")


def test_reject_part_not_object():
    def f(h):
        h["parts"] = ["frame"]
    reject(*mutate(make_obs(), f), "parts", "part 0", "not an object")


@pytest.mark.parametrize("name", ["thumbnail", None, "Frame"])
def test_reject_unknown_part_name(name):
    def f(h):
        h["parts"][0]["name"] = name
    reject(*mutate(make_obs(), f, frame_encoding="rgb8"), "parts", "part 0", repr(name))


def test_reject_duplicate_part():
    obs = make_obs(frame=noise_frame())
    payload, att = encode(obs, frame_encoding="rgb8")
    h = header_of(att)
    h["parts"] = [h["parts"][0], dict(h["parts"][0])]
    reject(payload + payload, rebuild(h), "parts", "'frame'", "twice")


def test_reject_duplicate_depth_part():
    obs = make_obs(depth=np.ones((H, W), np.float32))
    payload, att = encode(obs, frame_encoding="rgb8")
    h = header_of(att)
    depth_meta = h["parts"][1]
    h["parts"].append(dict(depth_meta))
    reject(payload + payload[-depth_meta["length"]:], rebuild(h), "parts", "'depth'", "twice")


@pytest.mark.parametrize("length", [-1, "12", 1.5, None, True, [3]])
def test_reject_bad_length(length):
    def f(h):
        h["parts"][0]["length"] = length
    reject(*mutate(make_obs(), f, frame_encoding="rgb8"), "parts", "'frame'", "invalid length", repr(length))


def test_reject_missing_length():
    def f(h):
        del h["parts"][0]["length"]
    reject(*mutate(make_obs(), f, frame_encoding="rgb8"), "parts", "invalid length None")


def test_reject_lengths_past_payload():
    payload, att = encode(make_obs(), frame_encoding="rgb8")
    n = len(payload)
    reject(payload[:-10], att, "parts", "past the payload", f"{n} > {n - 10}")


def test_reject_second_part_past_payload():
    payload, att = encode(make_obs(depth=np.ones((H, W), np.float32)), frame_encoding="rgb8")
    n = len(payload)
    reject(payload[:-1], att, "parts", "past the payload", f"{n} > {n - 1}")


def test_reject_lengths_short_of_payload():
    payload, att = encode(make_obs(), frame_encoding="rgb8")
    n = len(payload)
    reject(payload + b"\0" * 5, att, "parts", f"add up to {n} bytes", f"payload has {n + 5}")


def test_reject_payload_without_parts_on_plain_message():
    payload, att = encode(telemetry())
    reject(b"junk", att, "parts", "add up to 0 bytes", "payload has 4")


def test_reject_parts_on_message_that_carries_none():
    data = noise_frame().tobytes()
    def f(h):
        h["parts"] = [{"name": "frame", "encoding": "rgb8", "length": len(data)}]
    _, att = mutate(telemetry(), f)
    reject(data, att, "parts", "Telemetry carries no binary parts", "frame")


@pytest.mark.parametrize("missing_parts_key", [False, True])
def test_reject_missing_frame_part(missing_parts_key):
    def f(h):
        if missing_parts_key:
            del h["parts"]
        else:
            h["parts"] = []
    _, att = mutate(make_obs(), f)
    reject(b"", att, "parts", "Observation", "'frame'")


def test_reject_depth_only_observation():
    obs = make_obs(depth=np.ones((H, W), np.float32))
    payload, att = encode(obs, frame_encoding="rgb8")
    h = header_of(att)
    flen = h["parts"][0]["length"]
    h["parts"] = h["parts"][1:]
    reject(payload[flen:], rebuild(h), "parts", "no 'frame' part")


# --------------------------------------------------------------------------- image rejections

@pytest.mark.parametrize("data", [b"not a jpeg at all" * 10, b"\xff\xd8\xff\xe0" + b"\0" * 60, b""],
                         ids=["text", "truncated-soi", "empty"])
def test_reject_garbage_jpeg(data):
    payload, att = with_part(make_obs(), "frame", "jpeg", data)
    reject(payload, att, "image", "not a decodable JPEG", f"({len(data)} bytes)")


def test_reject_truncated_real_jpeg():
    data = jpeg(smooth_frame())[:20]
    payload, att = with_part(make_obs(), "frame", "jpeg", data)
    reject(payload, att, "image", "JPEG", "20 bytes")


def test_reject_jpeg_of_wrong_size():
    data = jpeg(smooth_frame(32, 40))  # a valid 40x32 JPEG, header says 64x48
    payload, att = with_part(make_obs(), "frame", "jpeg", data)
    reject(payload, att, "image", "40x32", f"{W}x{H}")


def test_reject_jpeg_when_header_size_edited():
    def f(h):
        h["body"]["width"] = W + 1
    reject(*mutate(make_obs(), f), "image", f"{W}x{H}", f"{W + 1}x{H}")


@pytest.mark.parametrize("delta", [-1, 1, -3 * W, 3 * W])
def test_reject_rgb8_wrong_byte_count(delta):
    data = noise_frame().tobytes()
    data = data[:delta] if delta < 0 else data + b"\1" * delta
    payload, att = with_part(make_obs(), "frame", "rgb8", data)
    reject(payload, att, "image", f"{len(data)} bytes", f"{W}x{H}x3", str(H * W * 3))


def test_reject_rgb8_when_header_size_edited():
    def f(h):
        h["body"]["height"] = H - 1
    reject(*mutate(make_obs(), f, frame_encoding="rgb8"), "image", f"{H * W * 3} bytes", str((H - 1) * W * 3))


@pytest.mark.parametrize("enc", ["png", "rgba8", None, ""])
def test_reject_unknown_frame_encoding(enc):
    def f(h):
        h["parts"][0]["encoding"] = enc
    reject(*mutate(make_obs(), f, frame_encoding="rgb8"), "image", "frame encoding", repr(enc))


def _obs_with_depth_bytes(data: bytes, encoding: str = DEPTH_ENCODING):
    return with_part(make_obs(), "depth", encoding, data, eval_only=True)


def test_depth_helper_builds_a_valid_message():
    # guards the helper the depth rejections use: a correct PNG is accepted
    mm = np.full((H, W), 1500, np.uint16)
    out = decode(*_obs_with_depth_bytes(png(mm)), expect=Observation)
    assert np.allclose(out.depth, 1.5)


def test_reject_depth_png_8bit():
    mm = np.full((H, W), 200, np.uint8)
    reject(*_obs_with_depth_bytes(png(mm)), "image", "uint8", f"({H}, {W})", "uint16")


@pytest.mark.parametrize("shape", [(H + 1, W), (H, W - 1), (W, H), (H, W, 3)], ids=str)
def test_reject_depth_png_wrong_shape(shape):
    mm = np.full(shape, 1000, np.uint16)
    e = reject(*_obs_with_depth_bytes(png(mm)), "image", "depth", f"expected uint16 ({H}, {W})")
    assert str(shape) in str(e)


@pytest.mark.parametrize("data", [b"\x89PNG\r\n\x1a\n" + b"\0" * 30, b"garbage depth", b""],
                         ids=["truncated-png", "text", "empty"])
def test_reject_garbage_depth(data):
    reject(*_obs_with_depth_bytes(data), "image", "depth is not a decodable PNG", f"({len(data)} bytes)")


@pytest.mark.parametrize("enc", ["png-f32", "png", None])
def test_reject_unknown_depth_encoding(enc):
    mm = np.full((H, W), 1000, np.uint16)
    reject(*_obs_with_depth_bytes(png(mm), enc), "image", "depth encoding", repr(enc))


# --------------------------------------------------------------------------- value rejections

@pytest.mark.parametrize("msg,field", [
    (telemetry(), "battery_pct"),
    (telemetry(), "altitude_m"),
    (SessionStatus(session="s", vehicle="d1", phase="online", step=1, loss=0.5), "loss"),
    (SessionStatus(session="s", vehicle="d1", phase="online", step=1, p_greedy=0.5), "p_greedy"),
    (Pose(x=0, y=0, z=0, yaw_deg=0), "yaw_deg"),
    (VehicleInfo(vehicle="d1", kind="sim", camera_width=4, camera_height=3, hfov_deg=90, vfov_deg=60,
                 primitives=[]), "hfov_deg"),
], ids=lambda x: x if isinstance(x, str) else type(x).__name__)
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")], ids=["nan", "inf", "-inf"])
def test_reject_non_finite_float(msg, field, bad):
    def f(h):
        h["body"][field] = bad
    payload, att = mutate(msg, f)
    assert b"NaN" in att or b"Infinity" in att  # the hand-built header really carries the literal
    reject(payload, att, "value", f"{type(msg).__name__}.{field}", "finite")


def test_reject_nan_in_q_values():
    msg = SessionStatus(session="s", vehicle="d1", phase="online", step=1, q_values=[1.0, 2.0, 3.0])
    def f(h):
        h["body"]["q_values"][1] = float("nan")
    reject(*mutate(msg, f), "value", "SessionStatus.q_values.1", "finite")


def test_reject_nan_in_nested_pose():
    msg = make_obs(pose=Pose(x=1, y=2, z=1, yaw_deg=0))
    def f(h):
        h["body"]["pose"]["x"] = float("nan")
    reject(*mutate(msg, f), "value", "Observation.pose.x", "finite")


@pytest.mark.parametrize("msg,field,value,needle", [
    (telemetry(), "battery_pct", 150, "100"),
    (telemetry(), "battery_pct", -0.1, "0"),
    (telemetry(), "altitude_m", 1000.0, "100"),
    (Command(vehicle="d1", seq=1, action="forward"), "seq", 0, "1"),
    (Command(vehicle="d1", seq=1, action="forward"), "seq", -5, "1"),
    (Command(vehicle="d1", seq=1, action="forward"), "seq", 2**64, str(2**64 - 1)),
    (make_obs(), "seq", -1, "0"),
    (make_obs(), "cmd_seq", -1, "0"),
    (make_obs(), "width", 0, "1"),
    (make_obs(), "height", 8193, "8192"),
    (SessionStatus(session="s", vehicle="d1", phase="online", step=1), "reward", 2.0, "1"),
    (SessionStatus(session="s", vehicle="d1", phase="online", step=1), "q_values", [0.0] * 17, "16"),
    (ResetRequest(start=1), "start", 10_001, "10000"),
    (ResetRequest(start=1), "seed", 2**32, str(2**32 - 1)),
    (VehicleInfo(vehicle="d1", kind="sim", camera_width=4, camera_height=3, hfov_deg=90, vfov_deg=60,
                 primitives=[]), "hfov_deg", 180.0, "180"),
], ids=lambda x: x if isinstance(x, str) else None)
def test_reject_out_of_range(msg, field, value, needle):
    def f(h):
        h["body"][field] = value
    e = reject(*mutate(msg, f), "value", f"{type(msg).__name__}.{field}", needle)
    assert "should" in str(e)


@pytest.mark.parametrize("msg,field,value", [
    (Command(vehicle="d1", seq=1, action="forward"), "action", "barrel_roll"),
    (Telemetry(vehicle="d1", t_ns=0, battery_pct=1, altitude_m=0), "state", "sleeping"),
    (VehicleInfo(vehicle="d1", kind="sim", camera_width=4, camera_height=3, hfov_deg=90, vfov_deg=60,
                 primitives=[]), "kind", "helicopter"),
    (SessionStatus(session="s", vehicle="d1", phase="online", step=1), "phase", "dreaming"),
    (make_obs(), "seq", "seven"),
    (make_obs(), "width", 1.5),
], ids=lambda x: x if isinstance(x, str) else None)
def test_reject_wrong_kind_of_value(msg, field, value):
    def f(h):
        h["body"][field] = value
    reject(*mutate(msg, f), "value", f"{type(msg).__name__}.{field}")


@pytest.mark.parametrize("msg", [telemetry(), make_obs(), Pose(x=0, y=0, z=0, yaw_deg=0), ResetRequest()],
                         ids=lambda m: type(m).__name__)
def test_reject_extra_unknown_field(msg):
    def f(h):
        h["body"]["sneaky_field"] = 1
    reject(*mutate(msg, f), "value", f"{type(msg).__name__}.sneaky_field", "Extra inputs")


def test_reject_frame_smuggled_in_body():
    # frame/depth are binary parts only; a "frame" key in the JSON body must not be accepted silently
    def f(h):
        h["body"]["frame"] = [[[0, 0, 0]]]
    reject(*mutate(make_obs(), f, frame_encoding="rgb8"), "value", "Observation.frame")


def test_reject_missing_required_field():
    def f(h):
        del h["body"]["battery_pct"]
    reject(*mutate(telemetry(), f), "value", "Telemetry.battery_pct", "Field required")


@pytest.mark.parametrize("vid", ["", "a b", "a/b", "*", "d1$", "x" * 65, "dröhne"])
@pytest.mark.parametrize("msg", [telemetry(), make_obs(), Command(vehicle="d1", seq=1, action="hover")],
                         ids=lambda m: type(m).__name__)
def test_reject_invalid_vehicle_id(msg, vid):
    def f(h):
        h["body"]["vehicle"] = vid
    reject(*mutate(msg, f), "value", f"{type(msg).__name__}.vehicle", "pattern")


def test_reject_invalid_session_id():
    msg = SessionStatus(session="s", vehicle="d1", phase="online", step=1)
    def f(h):
        h["body"]["session"] = "s/1"
    reject(*mutate(msg, f), "value", "SessionStatus.session")


def test_value_error_counts_further_errors():
    def f(h):
        h["body"]["battery_pct"] = 150
        h["body"]["altitude_m"] = 1000
        h["body"]["t_ns"] = -1
    reject(*mutate(telemetry(), f), "value", "(+2 more)")


# --------------------------------------------------------------------------- size cap

def test_reject_oversize_and_cap_is_configurable():
    obs = make_obs(frame=noise_frame(), depth=np.ones((H, W), np.float32))
    payload, att = encode(obs, frame_encoding="rgb8")
    size = len(payload) + len(att)
    reject(payload, att, "oversize", str(size), str(size - 1), max_bytes=size - 1)
    reject(payload, att, "oversize", str(size), "1024", max_bytes=1024)
    out = decode(payload, att, max_bytes=size)  # exactly at the cap is fine
    np.testing.assert_array_equal(out.frame, obs.frame)
    assert decode(payload, att, max_bytes=10 * size).seq == obs.seq


def test_oversize_counts_the_header_too():
    msg = SessionStatus(session="s", vehicle="d1", phase="online", step=1, depth_estimator="x" * 5000)
    payload, att = encode(msg)
    assert payload == b""
    reject(payload, att, "oversize", str(len(att)), max_bytes=len(att) - 1)
    assert decode(payload, att, max_bytes=len(att)) == msg


def test_oversize_is_checked_before_parsing():
    # even garbage that is too big is refused for its size, before anything is parsed
    reject(b"\0" * 2000, b"\xff" * 100, "oversize", "2100", max_bytes=2099)


def test_default_cap_is_8_mib():
    assert DEFAULT_MAX_BYTES == 8 * 1024 * 1024
    _, att = encode(telemetry())
    reject(b"\0" * DEFAULT_MAX_BYTES, att, "oversize", str(DEFAULT_MAX_BYTES))
    # just under the cap it is parsed (and then rejected for its parts, not its size)
    reject(b"\0" * (DEFAULT_MAX_BYTES - len(att)), att, "parts")


# --------------------------------------------------------------------------- the error type

def test_protocol_error_reasons():
    assert ProtocolError.REASONS == ("header", "type", "version", "parts", "image", "value", "oversize")
    e = ProtocolError("value", "x is bad")
    assert e.reason == "value" and e.detail == "x is bad" and str(e) == "value: x is bad"
    with pytest.raises(AssertionError):
        ProtocolError("nonsense", "x")


# --------------------------------------------------------------------------- hostile headers and bombs

def test_reject_a_header_nested_too_deep():
    payload, att = encode(make_obs())
    deep = b"[" * 30_000 + b"]" * 30_000  # under the header cap, past Python's recursion limit
    reject(payload, deep, "header", "nested too deep")
    h = header_of(att)
    h["body"]["extra"] = json.loads("[" * 40 + "]" * 40)
    reject(payload, rebuild(h), "value")  # nesting the parser survives ends at validation


def test_reject_an_oversize_header_before_parsing_it():
    payload, _ = encode(make_obs())
    reject(payload, b" " * (64 * 1024 + 1), "oversize", "header is 65537 bytes")


def test_a_jpeg_whose_own_header_disagrees_is_refused_before_decoding():
    big = jpeg(np.zeros((1200, 1600, 3), np.uint8), quality=10)  # tiny file, 1600x1200 pixels inside
    payload, att = with_part(make_obs(), "frame", "jpeg", big)
    reject(payload, att, "image", "frame image header says 1600x1200", f"message says {W}x{H}")


def test_a_depth_png_bomb_is_refused_before_decoding():
    bomb = png(np.zeros((4000, 4000), np.uint16))  # 32 MB once decoded, a few KB on the wire
    payload, att = with_part(make_obs(depth=np.ones((H, W), np.float32)), "depth", DEPTH_ENCODING, bomb)
    reject(payload, att, "image", "depth is uint16 (4000, 4000)", f"expected uint16 ({H}, {W})")


def test_the_camera_size_is_checked_before_any_image_is_decoded():
    payload, att = encode(make_obs())
    assert decode(payload, att, Observation, camera=(W, H)).frame.shape == (H, W, 3)
    reject(payload, att, "image", f"observation is {W}x{H}", "camera is 640x360", camera=(640, 360))


@pytest.mark.parametrize("quality", [30, 95])
def test_jpeg_size_reads_the_frame_header_of_real_encodings(quality):
    from protocol.codec import jpeg_size

    for h, w in ((48, 64), (360, 640), (227, 227)):
        assert jpeg_size(jpeg(noise_frame(h, w), quality)) == (w, h)
