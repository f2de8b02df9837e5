"""The emulator keeps the drone's rules for clients that do not follow them, over real UDP."""

import time

from drone_client.emulator.flight import CtrlState
from drone_client.navdata import State
from drone_client.navdata_client import NavdataClient

from helpers import RawAT, start_emulator, wait_until


def test_bootstrap_then_demo_and_config_ack_bit():
    emu = start_emulator()
    nav = NavdataClient("127.0.0.1", emu.ports.navdata).start()
    at = RawAT(emu)
    try:
        first = nav.wait(lambda n: True, 5.0)
        assert first is not None and first.bit(State.NAVDATA_BOOTSTRAP) and first.demo is None
        # A client that skips the handshake: the config applies anyway, the ACK bit stays up.
        at.send('AT*CONFIG=1,"general:navdata_demo","TRUE"\r')
        demo = nav.wait(lambda n: n.demo is not None, 5.0)
        assert demo is not None and demo.bit(State.COMMAND_ACK) and demo.bit(State.NAVDATA_DEMO)
        assert not demo.bit(State.NAVDATA_BOOTSTRAP) and demo.demo.major == CtrlState.LANDED
        at.send("AT*CTRL=2,5,0\r")
        assert nav.wait(lambda n: not n.bit(State.COMMAND_ACK), 2.0) is not None
        # Demo packets come at about 15 Hz.
        n0, t0 = nav.received, time.monotonic()
        time.sleep(1.0)  # deliberate: the window the packets are counted over
        rate = (nav.received - n0) / (time.monotonic() - t0)
        assert 8 <= rate <= 20, rate
        assert nav.rejected == 0  # every packet's checksum held
    finally:
        nav.close()
        emu.close()


def test_sequence_numbers_multiconfig_and_ref_bits():
    emu = start_emulator()
    at, d = RawAT(emu), emu.drone
    try:
        at.send('AT*CONFIG=10,"control:altitude_max","2000"\r')
        at.send('AT*CONFIG=5,"control:altitude_max","1000"\r')  # older number: ignored
        assert d.config.values["control:altitude_max"] == "2000" and d.counts["stale_seq"] == 1
        at.send('AT*CONFIG=1,"control:altitude_max","1500"\r')  # 1 restarts the count
        assert d.config.values["control:altitude_max"] == "1500"
        # A session key without CONFIG_IDS is ignored, as the drone does.
        at.send('AT*CONFIG=2,"video:codec_fps","15"\r')
        assert d.config.values["video:codec_fps"] == "30" and "video:codec_fps" in d.config.ignored
        at.send('AT*CONFIG_IDS=3,"00000000","00000000","00000000"\rAT*CONFIG=4,"video:codec_fps","15"\r')
        assert d.config.values["video:codec_fps"] == "15"
        # Ids must match the current ones; switching them needs the announcing CONFIG_IDS.
        at.send('AT*CONFIG_IDS=5,"12345678","00000000","00000000"\rAT*CONFIG=6,"custom:session_id","12345678"\r')
        assert d.config.ids()[0] == "12345678"
        at.send('AT*CONFIG_IDS=7,"00000000","00000000","00000000"\rAT*CONFIG=8,"video:codec_fps","20"\r')
        assert d.config.values["video:codec_fps"] == "15"
        # REF: takeoff bit flies; a REF without the trim base is still taken but counted.
        at.send("AT*REF=9,290718208\r")
        wait_until(lambda: d.major in (CtrlState.TRANS_TAKEOFF, CtrlState.HOVERING), 2.0, "takeoff")
        at.send("AT*REF=10,512\r")
        assert d.counts["ref_without_base"] == 1
        # Garbage is reported and does not stop the emulator.
        at.send("AT*PCMD=11,1,0\rnot at all\r")
        assert emu.at_errors == 2
        at.send("AT*REF=12,290717952\r")  # rising SELECT edge: emergency
        wait_until(lambda: d.emergency, 2.0, "emergency")
        at.send("AT*REF=13,290717696\rAT*REF=14,290717952\r")  # release, then toggle back
        wait_until(lambda: not d.emergency, 2.0, "emergency reset")
    finally:
        emu.close()


def test_com_watchdog_bit_and_landing_on_silence():
    emu = start_emulator(takeoff_s=0.3)
    at, d = RawAT(emu), emu.drone
    try:
        at.send('AT*CONFIG=1,"general:com_watchdog","1"\r')
        for seq in range(2, 40):  # a client flying, then going silent
            at.send(f"AT*REF={seq},290718208\rAT*PCMD={seq + 100},1,0,-1102263091,0,0\r"
                    if seq < 20 else f"AT*REF={seq + 200},290718208\r")
            time.sleep(0.03)  # deliberate: a client's 30 ms command period, past the 0.3 s takeoff by seq 20
            if seq == 20:
                assert d.major in (CtrlState.FLYING, CtrlState.HOVERING)
        t_silent = time.monotonic()
        wait_until(lambda: d.com_wdg, 1.0, "the COM_WATCHDOG bit")
        wait_until(lambda: d.major == CtrlState.TRANS_LANDING, 3.0, "the watchdog landing")
        waited = time.monotonic() - t_silent
        assert 0.9 <= waited <= 2.0, waited  # general:com_watchdog = 1 s
        assert d.counts["watchdog_landings"] >= 1
        at.send("AT*COMWDG=1\r")
        assert not d.com_wdg
    finally:
        emu.close()


def test_any_datagram_wakes_navdata_as_on_the_drone():
    import socket

    emu = start_emulator()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2.0)
    try:
        s.sendto(b"\x01", ("127.0.0.1", emu.ports.navdata))  # node-ar-drone's wake-up: one byte
        data, src = s.recvfrom(8192)
        assert src[1] == emu.ports.navdata and int.from_bytes(data[:4], "little") == 0x55667788  # navdata header
    finally:
        s.close()
        emu.close()
