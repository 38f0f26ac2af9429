"""The wire contract of aerial-avatar: key expressions, messages, codec, and the typed Zenoh bus."""

from schemas.codec import MAX_PAYLOAD_BYTES, Envelope, decode, encode
from schemas.fields import MessageError
from schemas.keys import KeySpace
from schemas.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    ArmCommand,
    ArmJoints,
    CommandRef,
    Header,
    Message,
    ModeCommand,
    Setpoint,
    VehiclePose,
    VehicleStatus,
)

__all__ = [
    "MAX_PAYLOAD_BYTES",
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "ArmCommand",
    "ArmJoints",
    "CommandRef",
    "Envelope",
    "Header",
    "KeySpace",
    "Message",
    "MessageError",
    "ModeCommand",
    "Setpoint",
    "VehiclePose",
    "VehicleStatus",
    "decode",
    "encode",
]
