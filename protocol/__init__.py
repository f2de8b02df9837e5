"""The wire contract shared by the server and the vehicle clients (docs/architecture.md, The wire contract).

This package imports nothing of ours: only numpy, pydantic, OpenCV (image codecs) and zenoh.
"""

from protocol.errors import ProtocolError
from protocol.keys import Keys
from protocol.messages import (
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
from protocol.codec import decode, encode

__all__ = [
    "PROTOCOL_VERSION",
    "Action",
    "Command",
    "FlightState",
    "Keys",
    "Observation",
    "Pose",
    "ProtocolError",
    "ResetRequest",
    "SessionStatus",
    "Telemetry",
    "VehicleInfo",
    "decode",
    "encode",
]
