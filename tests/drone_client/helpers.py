import socket
import time

from drone_client.drone import Drone, Ports
from drone_client.emulator.flight import EmulatedDrone
from drone_client.emulator.server import Emulator, EmulatorPorts

from navren_testing import wait_until  # noqa: F401 (re-exported: one copy for every test package)


def start_emulator(**drone_kwargs) -> Emulator:
    """A real emulator on loopback, on ports the OS picks free."""
    return Emulator("127.0.0.1", EmulatorPorts(0, 0, 0), EmulatedDrone(**drone_kwargs)).start()


def drone_for(emu: Emulator, video: bool = True) -> Drone:
    p = emu.ports
    return Drone("127.0.0.1", Ports(navdata=p.navdata, video=p.video, at=p.at), video=video)



class RawAT:
    """Sends hand-written AT packets, as a client that does not use our encoder."""

    def __init__(self, emu: Emulator):
        self.addr = ("127.0.0.1", emu.ports.at)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, text: str) -> None:
        self.sock.sendto(text.encode(), self.addr)
        time.sleep(0.03)  # let the emulator's reader take it
