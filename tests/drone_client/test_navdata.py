import struct

import pytest

from drone_client.navdata import CtrlState, Demo, NavdataError, State, build, demo_body, parse


def test_fixture_values(fixture_bytes):
    data = fixture_bytes("navdata.bin")
    assert len(data) == 2120
    nav = parse(data)
    assert nav.state == 0x4F8000D0 and nav.sequence == 300711 and nav.vision == 1
    assert nav.checksum == 46179
    d = nav.demo
    assert d.ctrl_state == 0x20000 and d.major == CtrlState.LANDED
    assert d.battery_pct == 50
    assert (d.theta_mdeg, d.phi_mdeg, d.psi_mdeg, d.altitude_mm) == (2974.0, 550.0, 1933.0, 0)
    sizes = {0: 148, 1: 8, 2: 52, 3: 46, 4: 16, 5: 12, 6: 88, 7: 16, 8: 24, 9: 76, 10: 56, 11: 16, 12: 44, 13: 92,
             14: 108, 15: 364, 16: 328, 17: 8, 18: 40, 19: 65, 20: 12, 21: 18, 22: 75, 23: 56, 24: 72, 25: 32,
             26: 8, 27: 216}
    assert {t: len(b) + 4 for t, b in nav.options.items()} == sizes
    on = {State.COMMAND_ACK, State.CAMERA, State.ALTITUDE, State.PIC_VERSION, State.ATCODEC_THREAD,
          State.NAVDATA_THREAD, State.VIDEO_THREAD, State.ACQ_THREAD, State.COM_WATCHDOG}
    assert {s for s in State if nav.bit(s)} == on
    assert not nav.bit(State.FLY) and not nav.bit(State.NAVDATA_BOOTSTRAP) and not nav.bit(State.EMERGENCY)


def test_bootstrap_packet_from_the_field():
    # 24-byte bootstrap packet: header, state, seq, vision, then only the checksum.
    data = bytes.fromhex("88776655100c804f0100000000000000ffff0800a6020000")
    nav = parse(data)
    assert nav.bit(State.NAVDATA_BOOTSTRAP) and nav.demo is None and nav.checksum == 678 and nav.sequence == 1


def test_unknown_options_are_skipped_by_size():
    demo = Demo(4 << 16, 77, 0.0, 0.0, -90000.0, 1000, 250.0, 0.0, 0.0, 0)
    data = build(1 << State.FLY, 9, [(28, b"\x01\x02\x03"), (0, demo_body(demo)), (29, b"")])
    nav = parse(data)
    assert nav.demo == demo and set(nav.options) == {0, 28, 29}


@pytest.mark.parametrize("mutate,why", [
    (lambda d: d[:20], "shorter than a header"),
    (lambda d: b"\x00" * 4 + d[4:], "bad magic"),
    (lambda d: d[:-1] + bytes([d[-1] ^ 1]), "checksum mismatch"),
    (lambda d: d[:-8], "without a checksum option"),
    (lambda d: d[:16] + struct.pack("<HH", 0, 2) + d[20:], r"has size 2 \(< 4\)"),
    (lambda d: d[:16] + struct.pack("<HH", 0, 4000) + d[20:], "runs past the packet"),
    (lambda d: d + bytes(5000), "exceeds the 4096-byte maximum"),
])
def test_malformed_packets_are_rejected_with_the_reason(fixture_bytes, mutate, why):
    with pytest.raises(NavdataError, match=why):
        parse(mutate(fixture_bytes("navdata.bin")))


def test_wrong_demo_size_is_rejected():
    with pytest.raises(NavdataError, match="demo option has size 12"):
        parse(build(0, 1, [(0, bytes(8))]))
