"""The vehicle side of the contract: a command on a vehicle's key must name that vehicle."""

from types import SimpleNamespace

import pytest

from protocol import Action, Command, ProtocolError, encode
from protocol.vehicle import decode_command


def sample(payload: bytes, att: bytes | None):
    wrap = lambda b: SimpleNamespace(to_bytes=lambda: b)  # noqa: E731  (zenoh's ZBytes shape)
    return SimpleNamespace(payload=wrap(payload), attachment=None if att is None else wrap(att))


def test_decode_command_for_this_vehicle():
    payload, att = encode(Command(vehicle="sim0", seq=3, action=Action.left))
    cmd = decode_command(sample(payload, att), "sim0", 1 << 20)
    assert (cmd.seq, cmd.action) == (3, Action.left)


def test_a_command_for_another_vehicle_is_refused():
    payload, att = encode(Command(vehicle="sim1", seq=1, action=Action.forward))
    with pytest.raises(ProtocolError, match="command for vehicle 'sim1' on 'sim0'"):
        decode_command(sample(payload, att), "sim0", 1 << 20)


def test_a_command_without_its_header_is_refused():
    payload, _ = encode(Command(vehicle="sim0", seq=1, action=Action.forward))
    with pytest.raises(ProtocolError):
        decode_command(sample(payload, None), "sim0", 1 << 20)
