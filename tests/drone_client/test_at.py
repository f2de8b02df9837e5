import pytest

from drone_client.at import MAX_PACKET, REF_BASE, ATEncoder, Ids, bits_float, float_bits, needs_ids, pack
from drone_client.emulator.at_parser import parse_command, parse_packet

# The reference's float -> int32 test vectors.
VECTORS = {0.0: 0, 1.0: 1065353216, -1.0: -1082130432, 0.5: 1056964608, -0.5: -1090519040, 0.8: 1061997773,
           -0.8: -1085485875, 0.2: 1045220557, -0.2: -1102263091, 0.25: 1048576000, 0.1: 1036831949}


@pytest.mark.parametrize("f,i", VECTORS.items())
def test_float_bits_vectors(f, i):
    assert float_bits(f) == i
    assert bits_float(i) == pytest.approx(f)


def test_ref_values():
    e = ATEncoder()
    assert REF_BASE == 290717696
    assert e.ref() == "AT*REF=1,290717696\r"
    assert e.ref(takeoff=True) == "AT*REF=2,290718208\r"
    assert e.ref(emergency=True) == "AT*REF=3,290717952\r"


def test_sequence_starts_at_1_and_increments_per_command():
    e = ATEncoder()
    cmds = [e.ftrim(), e.comwdg(), e.ctrl(5), e.calib(0), e.pcmd()]
    assert [parse_command(c[:-1]).seq for c in cmds] == [1, 2, 3, 4, 5]
    assert cmds[2] == "AT*CTRL=3,5,0\r" and cmds[3] == "AT*CALIB=4,0\r"


def test_pcmd_floats_and_hover_flag():
    e = ATEncoder()
    assert e.pcmd(pitch=-0.8) == "AT*PCMD=1,1,0,-1085485875,0,0\r"
    assert e.pcmd() == "AT*PCMD=2,0,0,0,0,0\r"  # all zeros: hover (flag 0)
    assert e.pcmd(yaw=2.0).endswith(",1065353216\r")  # clipped to 1
    assert e.pcmd_mag(roll=0.5, psi=-0.5) == "AT*PCMD_MAG=4,1,1056964608,0,0,0,-1090519040,0\r"
    with pytest.raises(ValueError, match="NaN"):
        e.pcmd(pitch=float("nan"))


def test_multiconfig_puts_config_ids_first():
    e = ATEncoder(ids=Ids("0a1b2c3d", "11111111", "22222222"))
    common = e.config("general:navdata_demo", True)
    assert common == 'AT*CONFIG=1,"general:navdata_demo","TRUE"\r'
    video = e.config("video:video_codec", 129)
    assert video == 'AT*CONFIG_IDS=2,"0a1b2c3d","11111111","22222222"\rAT*CONFIG=3,"video:video_codec","129"\r'
    assert needs_ids("control:euler_angle_max") and needs_ids("custom:session_id")
    assert not needs_ids("control:altitude_max")
    with pytest.raises(ValueError, match="quotes"):
        e.config("general:x", 'a"b')


def test_pack_keeps_whole_commands_under_1024_bytes():
    e = ATEncoder()
    cmds = [e.config("video:bitrate", 1000 + i) for i in range(40)]
    packets = pack(cmds)
    assert len(packets) > 1 and all(len(p) <= MAX_PACKET for p in packets)
    assert b"".join(packets) == "".join(cmds).encode()
    parsed = [c for p in packets for c in parse_packet(p)[0]]
    assert [c.seq for c in parsed] == list(range(1, 81))
    for p in packets:  # no packet splits a CONFIG_IDS from its CONFIG
        names = [c.name for c in parse_packet(p)[0]]
        assert names[0] == "CONFIG_IDS" and names[-1] == "CONFIG"


def test_parser_rejects_malformed_commands_and_keeps_the_rest():
    good = ATEncoder().ref(takeoff=True).encode()
    cmds, errors = parse_packet(b"AT*NOPE=1\rAT*PCMD=2,1,0\r" + good + b"AT*REF=x\rAT*CONFIG=5,1,2\rAT*REF=6,")
    assert [c.name for c in cmds] == ["REF"]
    text = " | ".join(errors)
    for why in ("AT*NOPE: unknown command", "AT*PCMD: 2 arguments after the sequence number, expected 5",
                "not an AT command: 'AT*REF=x'", "AT*CONFIG: argument 1 must be a quoted string",
                "unterminated command"):
        assert why in text
    assert parse_packet(b"\xff\xfe")[1][0].startswith("packet is not ASCII")
    assert parse_packet(b"A" * 1025)[1][0] == "packet of 1025 bytes exceeds 1024"
    assert "NaN" in parse_packet(b"AT*PCMD=1,1,2143289344,0,0,0\r")[1][0]
