"""One valid example of every message type, shared by the codec and bus tests."""

from __future__ import annotations

from schemas import (
    ArmCommand,
    ArmJoints,
    CommandRef,
    Message,
    ModeCommand,
    Setpoint,
    VehiclePose,
    VehicleStatus,
)

REF = CommandRef(
    seq=41,
    stamp_ns=1_765_000_000_000_000_000,
    source="operator-host-a",
    received_ns=1_765_000_000_000_100_000,
)

SAMPLES: dict[type, Message] = {
    Setpoint: Setpoint((1.0, -2.0, 1.5), (0.1, 0.0, -0.2), 0.75),
    ArmCommand: ArmCommand((0.5, -0.3, 1.2), True),
    ModeCommand: ModeCommand("takeoff"),
    VehiclePose: VehiclePose(
        (1.0, 2.0, 3.0),
        (0.0, 0.0, 0.38268343236508984, 0.9238795325112867),
        (0.5, 0.0, -0.1),
        (0.01, -0.02, 0.3),
        12.5,
        REF,
    ),
    ArmJoints: ArmJoints((0.5, -0.3, 1.2), (0.0, 0.1, -0.1), 0.08, False, 12.5, None),
    VehicleStatus: VehicleStatus(
        "flying",
        True,
        41,
        {"cmd/setpoint": 40},
        {"cmd/setpoint": 2},
        "cmd/setpoint: field 'yaw_rad': must be finite",
        3,
        1000.0,
        12.5,
    ),
}
