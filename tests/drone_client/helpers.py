import socket

from drone_client.drone import Drone, Ports
from drone_client.emulator.flight import EmulatedDrone
from drone_client.emulator.server import Emulator, EmulatorPorts

from navren_testing import wait_until  # re-exported: one copy for every test package


def start_emulator(**drone_kwargs) -> Emulator:
    """A real emulator on loopback, on ports the OS picks free."""
    return Emulator("127.0.0.1", EmulatorPorts(0, 0, 0), EmulatedDrone(**drone_kwargs)).start()


def drone_for(emu: Emulator, video: bool = True) -> Drone:
    p = emu.ports
    return Drone("127.0.0.1", Ports(navdata=p.navdata, video=p.video, at=p.at), video=video)



class RawAT:
    """Sends hand-written AT packets, as a client that does not use our encoder; each send returns
    once the emulator has taken every command of its packet."""

    def __init__(self, emu: Emulator):
        self.emu = emu
        self.addr = ("127.0.0.1", emu.ports.at)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def taken(self) -> int:
        """Commands the emulator has handled (accepted or stale) or rejected so far."""
        d = self.emu.drone
        with d.lock:  # handle() holds it until the command has taken effect
            return d.counts["accepted"] + d.counts["stale_seq"] + self.emu.at_errors

    def send(self, text: str) -> None:
        n = self.taken() + text.count("\r")  # one command, or one rejection, per \r
        self.sock.sendto(text.encode(), self.addr)
        wait_until(lambda: self.taken() >= n, 2.0, f"the emulator to take {text!r}", poll_s=0.002)
