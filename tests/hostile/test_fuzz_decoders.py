"""Property-based fuzzing of every decoder: whatever the bytes, only the decoder's own error comes out.

Each decoder gets random bytes and structured near-misses (real messages with fields, parts or
bytes changed), since random bytes alone rarely get past the first check.
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drone_client.emulator.at_parser import parse_packet
from drone_client.navdata import NavdataError, build, parse
from drone_client.pave import PaVEError, PaVEReader, parse_header
from protocol import Command, Observation, ProtocolError, decode, encode
from server.panel.teleop import BadCommand
from server.panel.teleop import parse as parse_teleop
from sim_client.arena import ARENA_DIR, ArenaError, load_arena

FIXTURES = Path(__file__).resolve().parents[1] / "drone_client" / "fixtures"

# Hundreds of examples a decoder (tests/hostile/conftest.py): ~30 s on 2 cores, half of it the PaVE stream.
pytestmark = pytest.mark.slow

json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
                           lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=10), c, max_size=5),
                           max_leaves=20)


def _obs(depth: bool = True) -> tuple[bytes, dict]:
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
    d = rng.uniform(0.2, 9.0, (24, 32)).astype(np.float32) if depth else None
    obs = Observation(vehicle="sim0", seq=3, cmd_seq=2, t_capture_ns=1, width=32, height=24, frame=frame, depth=d)
    payload, att = encode(obs)
    return payload, json.loads(att)


PAYLOAD, HEADER = _obs()


def decodes_or_refuses(payload: bytes, attachment: bytes | None, **kw) -> None:
    try:
        msg = decode(payload, attachment, **kw)
    except ProtocolError as e:
        assert e.reason in ProtocolError.REASONS and str(e)
        return
    if isinstance(msg, Observation):  # what it accepts is whole
        assert msg.frame.shape == (msg.height, msg.width, 3)


@given(st.binary(max_size=2048), st.none() | st.binary(max_size=2048))
def test_codec_random_bytes(payload, attachment):
    decodes_or_refuses(payload, attachment)


@given(st.sampled_from(["v", "type", "body", "parts"]), json_values)
def test_codec_header_fields_replaced(field, value):
    decodes_or_refuses(PAYLOAD, json.dumps({**HEADER, field: value}).encode())


@given(st.sampled_from(sorted(HEADER["body"])), json_values)
def test_codec_body_fields_replaced(field, value):
    header = {**HEADER, "body": {**HEADER["body"], field: value}}
    decodes_or_refuses(PAYLOAD, json.dumps(header).encode())


@given(st.integers(0, 1), st.sampled_from(["name", "encoding", "length"]), json_values)
def test_codec_part_fields_replaced(i, field, value):
    parts = [dict(p) for p in HEADER["parts"]]
    parts[i][field] = value
    decodes_or_refuses(PAYLOAD, json.dumps({**HEADER, "parts": parts}).encode())


@given(st.lists(st.tuples(st.integers(0, len(PAYLOAD) - 1), st.integers(0, 255)), min_size=1, max_size=20),
       st.integers(0, len(PAYLOAD)))
def test_codec_image_bytes_corrupted(flips, cut):
    data = bytearray(PAYLOAD)
    for i, b in flips:
        data[i] = b
    decodes_or_refuses(bytes(data), json.dumps(HEADER).encode())
    decodes_or_refuses(bytes(data[:cut]), json.dumps(HEADER).encode())


@given(st.integers(1, 9000), st.integers(1, 9000))
def test_codec_image_sizes_lied_about(w, h):
    header = {**HEADER, "body": {**HEADER["body"], "width": w, "height": h}}
    decodes_or_refuses(PAYLOAD, json.dumps(header).encode(), camera=(32, 24))


@given(st.binary(max_size=600))
def test_command_bytes(body):
    p, a = encode(Command(vehicle="sim0", seq=1, action="forward"))
    decodes_or_refuses(body, a, expect=Command)
    decodes_or_refuses(p, a[: len(body) % (len(a) + 1)], expect=Command)


@given(st.binary(max_size=1024))
def test_navdata_random_bytes(data):
    try:
        parse(data)
    except NavdataError:
        pass


@given(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1),
       st.lists(st.tuples(st.integers(0, 0xFFFF), st.binary(max_size=200)), max_size=6))
def test_navdata_valid_checksums_any_options(state, seq, options):
    try:
        nav = parse(build(state, seq, options))  # the checksum holds: the options are what is tested
    except NavdataError:
        return
    assert nav.sequence == seq


@given(st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=30), st.integers(1, 5000))
def test_pave_stream_corrupted_and_chunked(flips, chunk):
    data = bytearray((FIXTURES / "pave.bin").read_bytes()[:60_000])
    for i, b in flips:
        if i < len(data):
            data[i] = b
    reader = PaVEReader()
    for i in range(0, len(data), chunk):
        reader.feed(bytes(data[i:i + chunk]))
        for h, payload in reader.frames():
            assert len(payload) == h.payload_size


@given(st.binary(max_size=128))
def test_pave_header_random_bytes(data):
    try:
        parse_header(b"PaVE" + data)
    except PaVEError:
        pass


at_words = st.sampled_from(["AT*REF=", "AT*PCMD=", "AT*PCMD_MAG=", "AT*CONFIG=", "AT*COMWDG=", "AT*FTRIM=",
                            "AT*CTRL=", "AT*CONFIG_IDS=", ",", "\r", "\n", '"', "-", "1", "0", "290718208",
                            "-1082130432", "99999999999999999999", "general:navdata_demo", "TRUE", "=", "*"])


@given(st.binary(max_size=1500) | st.lists(at_words, max_size=60).map(lambda w: "".join(w).encode()))
def test_at_parser_never_raises(data):
    cmds, errors = parse_packet(data)
    assert all(isinstance(e, str) for e in errors)


ARENA = json.loads((ARENA_DIR / "hallway.json").read_text())


@given(st.sampled_from(sorted(ARENA)), json_values)
def test_arena_fields_replaced(tmp_path_factory, field, value):
    path = tmp_path_factory.mktemp("arena") / "a.json"
    path.write_text(json.dumps({**ARENA, field: value}))
    try:
        load_arena(path)
    except ArenaError as e:
        assert str(path) in str(e)


@given(st.integers(0, 3), st.sampled_from(["from", "to", "height", "thickness", "glass", "texture", "color", "x"]),
       json_values)
def test_arena_wall_fields_replaced(tmp_path_factory, i, field, value):
    arena = json.loads(json.dumps(ARENA))
    arena["walls"][i][field] = value
    path = tmp_path_factory.mktemp("arena") / "w.json"
    path.write_text(json.dumps(arena))
    try:
        load_arena(path)
    except ArenaError:
        pass


@pytest.mark.parametrize("text", ["[" * 100_000, "{" * 5000, "\xff\xfe", ""])
def test_arena_pathological_files(tmp_path, text):
    path = tmp_path / "bad.json"
    path.write_text(text, encoding="latin-1")
    with pytest.raises(ArenaError, match="bad.json"):
        load_arena(path)


@given(st.text(max_size=300) | json_values.map(json.dumps))
def test_teleop_messages(text):
    try:
        cmd = parse_teleop(text)
    except BadCommand as e:
        assert str(e)
        return
    assert cmd.cmd


def test_fuzz_inputs_are_real():
    """The structured cases start from messages the decoders accept, or they test nothing."""
    assert decode(PAYLOAD, json.dumps(HEADER).encode()).depth.shape == (24, 32)
    assert load_arena(ARENA_DIR / "hallway.json").walls
    assert cv2.imdecode(np.frombuffer(PAYLOAD[:HEADER["parts"][0]["length"]], np.uint8), cv2.IMREAD_COLOR) is not None
    reader = PaVEReader()
    reader.feed((FIXTURES / "pave.bin").read_bytes()[:60_000])
    assert list(reader.frames())
