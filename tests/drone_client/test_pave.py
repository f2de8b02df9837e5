import pytest

from drone_client.emulator.camera import RoomCamera
from drone_client.emulator.video import PaVEEncoder
from drone_client.pave import FRAME_IDR, FRAME_P, PaVEError, PaVEReader, parse_header
from drone_client.video import H264Decoder, to_rgb


def frames_of(data: bytes, chunk: int = 1000):
    r = PaVEReader()
    out = []
    for i in range(0, len(data), chunk):  # as a TCP stream would deliver it
        r.feed(data[i:i + chunk])
        out += list(r.frames())
    return r, out


def decode_all(frames):
    dec, pictures = H264Decoder(), []
    for h, payload in frames:
        pictures += [to_rgb(p, h) for p in dec.decode(h, payload)]
    return dec, pictures


def test_pave_fixture_headers(fixture_bytes):
    r, frames = frames_of(fixture_bytes("pave.bin"))
    assert len(frames) == 20 and r.skipped_bytes == 0
    h, payload = frames[0]
    assert (h.version, h.codec, h.header_size, h.payload_size) == (2, 4, 64, 2632)
    assert (h.encoded_width, h.encoded_height, h.display_width, h.display_height) == (640, 368, 640, 360)
    assert h.frame_number == 17368 and h.frame_type == FRAME_P and h.stream_id == 5 and h.total_slices == 1
    assert len(payload) == 2632
    assert any(h.frame_type == FRAME_IDR for h, _ in frames)


def test_pave_fixture_decodes_after_the_first_idr(fixture_bytes):
    _, frames = frames_of(fixture_bytes("pave.bin"))
    first_idr = next(i for i, (h, _) in enumerate(frames) if h.is_key)
    dec, pictures = decode_all(frames)
    assert dec.dropped == first_idr and dec.errors == 0  # P frames before it are skipped, not decoded
    assert len(pictures) == len(frames) - first_idr
    assert all(p.shape == (360, 640, 3) for p in pictures)
    assert pictures[-1].std() > 5  # a real picture, not a flat field


def test_pave_68_byte_headers(fixture_bytes):
    _, frames = frames_of(fixture_bytes("pave-68.bin"), chunk=333)
    assert len(frames) == 5 and all(h.header_size == 68 for h, _ in frames)
    h, payload = frames[0]
    assert h.frame_type == FRAME_IDR and (h.sps_size, h.pps_size) == (14, 10)
    assert payload.startswith(b"\x00\x00\x00\x01\x67")  # the SPS, so the 4 extra header bytes were skipped
    _, pictures = decode_all(frames)
    assert len(pictures) == 5 and all(p.shape == (360, 640, 3) for p in pictures)


def test_reader_resyncs_on_garbage(fixture_bytes):
    data = fixture_bytes("pave-68.bin")
    _, clean = frames_of(data)
    cut = clean[0][0].header_size + clean[0][0].payload_size
    # Garbage first, a fake signature with a bad header, and garbage between frames.
    noisy = b"junk" * 50 + b"PaVE" + bytes(70) + data[:cut] + b"\x00PaV" + b"x" * 99 + data[cut:]
    r, frames = frames_of(noisy, chunk=97)
    assert [h.frame_number for h, _ in frames] == [h.frame_number for h, _ in clean]
    assert r.skipped_bytes > 300 and r.bad_headers >= 1


def test_header_errors_are_specific():
    with pytest.raises(PaVEError, match="needs 64 bytes"):
        parse_header(b"PaVE")
    with pytest.raises(PaVEError, match="bad PaVE signature"):
        parse_header(b"PAVE" + bytes(60))
    bad = bytearray(b"PaVE" + bytes(60))
    bad[6] = 10
    with pytest.raises(PaVEError, match="header_size 10 outside 64..255"):
        parse_header(bytes(bad))


def test_corrupt_payload_is_counted_and_decoding_recovers(fixture_bytes):
    _, frames = frames_of(fixture_bytes("pave-68.bin"))
    h0, p0 = frames[0]
    broken = [(h0, b"\x00\x00\x00\x01\x65" + bytes(200))] + frames  # an IDR of zeros first
    dec, pictures = decode_all(broken)
    assert dec.errors == 1  # counted, and the decoder starts again at the real IDR
    assert len(pictures) == 5 and all(p.shape == (360, 640, 3) for p in pictures)


def test_emulator_encoder_round_trip():
    cam, enc = RoomCamera(), PaVEEncoder(fps=10)
    stream = b"".join(p for i in range(25) for p in enc.encode(cam.render(2.0, 3.0, 1.0, 8.0 * i), i * 100))
    _, frames = frames_of(stream)
    assert len(frames) == 25
    keys = [i for i, (h, _) in enumerate(frames) if h.frame_type == FRAME_IDR]
    assert keys == [0, 10, 20]  # an IDR every second at 10 fps, no B-frames (one packet per picture)
    assert frames[0][0].sps_size > 0 and frames[0][0].pps_size > 0
    _, pictures = decode_all(frames)
    assert len(pictures) == 25
    expect = cam.render(2.0, 3.0, 1.0, 8.0 * 24)
    assert abs(pictures[-1].astype(int) - expect).mean() < 8  # what was rendered is what decodes
    assert abs(pictures[-1].astype(int) - pictures[0]).mean() > 10  # and it changes with the pose
