"""Our client against the emulator over loopback sockets: start-up, flight, video, safety."""

import math

import numpy as np
import pytest

from drone_client.navdata import CtrlState, State
from drone_client.primitives import Pilot
from drone_client.safety import Safety, SafetySettings

from helpers import drone_for, start_emulator, wait_until

pytestmark = pytest.mark.slow  # real loopback sockets and the safety timers: seconds a test


@pytest.fixture
def flying_pair():
    emu = start_emulator(takeoff_s=0.5)
    drone = drone_for(emu).start()
    yield emu, drone
    drone.close()
    emu.close()


def test_start_up_follows_the_sdk(flying_pair):
    emu, drone = flying_pair
    nav = drone.state()
    assert nav.demo is not None and not nav.bit(State.COMMAND_ACK)  # every config was acknowledged and cleared
    cfg = emu.drone.config
    assert cfg.flag("general:navdata_demo")
    assert cfg.ids() == (drone.at.enc.ids.session, drone.at.enc.ids.profile, drone.at.enc.ids.application)
    assert cfg.values["video:video_codec"] == "129" and cfg.ignored == []  # the session key was accepted
    assert drone.at.max_gap_s <= 0.1  # resent every 20 ms (a loaded CPU may stretch a gap)


def test_takeoff_forward_left_land_with_frames(flying_pair):
    emu, drone = flying_pair
    pilot = Pilot(drone)
    assert drone.takeoff(timeout_s=5.0)
    x0, y0, _, psi0 = emu.drone.pose()
    frame0 = drone.video.wait_newer(drone.video.index, 3.0)

    fwd = pilot.step(0.25)
    x1, y1, _, psi1 = emu.drone.pose()
    assert fwd.ok, fwd
    moved = math.hypot(x1 - x0, y1 - y0)
    assert 0.15 <= moved <= 0.35, moved  # emulator's truth vs the closed loop's 0.25 m
    assert abs(fwd.error) < 0.1  # the odometry agrees with where it stopped

    left = pilot.turn(45.0)
    _, _, _, psi2 = emu.drone.pose()
    assert left.ok, left
    turned = (psi1 - psi2 + 180) % 360 - 180  # ψ is clockwise: left lowers it
    assert 40.0 <= turned <= 50.0, turned

    frame1 = drone.video.wait_newer(drone.video.index, 3.0)
    assert frame0 is not None and frame1 is not None and frame1.image.shape == (360, 640, 3)
    assert np.abs(frame1.image.astype(int) - frame0.image).mean() > 5, "the picture follows the pose"
    assert drone.video.decoder.errors == 0 and drone.video.decoder.decoded > 10

    assert drone.land(timeout_s=5.0)
    assert emu.drone.major == CtrlState.LANDED and emu.drone.pose()[2] == 0.0
    assert emu.at_errors == 0 and emu.drone.counts["ref_without_base"] == 0


def test_emergency_is_passed_through(flying_pair):
    emu, drone = flying_pair
    assert drone.takeoff(timeout_s=5.0)
    assert drone.emergency()
    assert emu.drone.emergency and drone.state().bit(State.EMERGENCY)
    assert drone.takeoff(timeout_s=5.0)  # takeoff resets the emergency first, as the SDK does
    assert not emu.drone.emergency


def test_drone_watchdog_lands_when_the_client_goes_silent(flying_pair):
    emu, drone = flying_pair
    assert drone.takeoff(timeout_s=5.0)
    drone.at.close()  # the client's link dies; navdata keeps flowing
    wait_until(lambda: emu.drone.major == CtrlState.TRANS_LANDING, 3.5, "the drone's own watchdog landing")
    wait_until(lambda: emu.drone.major == CtrlState.LANDED, 3.0, "touchdown")
    assert emu.drone.counts["watchdog_landings"] >= 1


def test_video_reconnects_after_the_link_drops(flying_pair):
    emu, drone = flying_pair
    v = drone.video
    assert v.wait_newer(v.index, 3.0) is not None
    emu._video.close()  # no new connections on the old listener...
    emu.close()
    wait_until(lambda: v.connects >= 1 and v.wait_newer(v.index, 0.1) is None, 5.0, "the stream to stop")
    emu2 = start_emulator()
    try:
        drone.video.port = emu2.ports.video  # the drone came back (here: on another free port)
        wait_until(lambda: v.connects >= 2, 5.0, "a reconnect")
        assert v.wait_newer(v.index, 3.0) is not None
    finally:
        emu2.close()


def test_low_battery_lands_and_refuses_takeoff():
    emu = start_emulator(takeoff_s=0.3, battery_pct=21.0, drain_pct_per_min=120.0)
    drone = drone_for(emu, video=False).start()
    safety = Safety(drone, SafetySettings()).start()
    try:
        assert drone.takeoff(timeout_s=5.0)
        wait_until(lambda: safety.low_battery, 5.0, "the low-battery state")
        assert safety.landings and safety.landings[0].startswith("battery low")
        wait_until(lambda: emu.drone.major == CtrlState.LANDED, 5.0, "the landing")
        assert safety.abort.is_set()
    finally:
        safety.close()
        drone.close()
        emu.close()


def test_safety_hovers_then_lands_on_command_silence():
    emu = start_emulator(takeoff_s=0.3)
    drone = drone_for(emu, video=False).start()
    safety = Safety(drone, SafetySettings(hover_after_s=0.3, land_after_s=1.0)).start()
    try:
        assert drone.takeoff(timeout_s=5.0)
        safety.command_seen(executing=False)
        drone.at.move(pitch=-0.2)  # a motion left set, then the server goes quiet
        wait_until(lambda: emu.drone.cmd[0] == 0, 2.0, "hover")
        wait_until(lambda: emu.drone.major == CtrlState.TRANS_LANDING, 3.0, "the silence landing")
        assert safety.landings[0].startswith("no server command for")
    finally:
        safety.close()
        drone.close()
        emu.close()


def test_forged_landed_navdata_from_another_address_does_not_hold_off_a_landing():
    import socket
    import threading

    from drone_client.navdata import Demo, build, demo_body

    emu = start_emulator(takeoff_s=0.3)
    drone = drone_for(emu, video=False).start()
    safety = Safety(drone, SafetySettings(hover_after_s=0.3, land_after_s=1.0)).start()
    landed = Demo(ctrl_state=int(CtrlState.LANDED) << 16, battery_pct=80, theta_mdeg=0.0, phi_mdeg=0.0,
                  psi_mdeg=0.0, altitude_mm=0, vx_mms=0.0, vy_mms=0.0, vz_mms=0.0, num_frames=0)
    forged = build(1 << State.NAVDATA_DEMO, 10 ** 9, [(0, demo_body(landed))], vision=1)  # valid checksum
    forger, stop = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), threading.Event()
    target = ("127.0.0.1", drone.navdata._sock.getsockname()[1])

    def spoof():
        while not stop.wait(0.01):
            forger.sendto(forged, target)
    try:
        assert drone.takeoff(timeout_s=5.0)
        safety.command_seen(executing=False)
        threading.Thread(target=spoof, daemon=True).start()
        wait_until(lambda: emu.drone.major == CtrlState.TRANS_LANDING, 4.0, "the silence landing despite the forger")
        assert drone.navdata.foreign > 10 and drone.navdata.latest().sequence < 10 ** 9
    finally:
        stop.set()
        safety.close()
        drone.close()
        emu.close()


def test_stale_navdata_is_unknown_and_the_safety_rules_treat_it_as_flying():
    emu = start_emulator(takeoff_s=0.3)
    drone = drone_for(emu, video=False).start()
    try:
        wait_until(lambda: drone.landed(), 5.0, "fresh landed navdata")
        emu.close()  # the drone's Wi-Fi goes: the last packet said "landed"
        wait_until(lambda: not drone.landed(), 2.0, "the landed state to go stale")
        assert drone.navdata.latest().demo.major == CtrlState.LANDED  # old news, no longer trusted
        assert not drone.link_ok()
    finally:
        drone.close()
        emu.close()
