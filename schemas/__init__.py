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
    ObjectPose,
    RobotModel,
    Setpoint,
    VehiclePose,
    VehicleStatus,
    WorldBody,
    WorldDescription,
    WorldObjects,
    WorldZone,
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
    "ObjectPose",
    "RobotModel",
    "Setpoint",
    "VehiclePose",
    "VehicleStatus",
    "WorldBody",
    "WorldDescription",
    "WorldObjects",
    "WorldZone",
    "decode",
    "encode",
]
