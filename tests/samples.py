"""One valid example of every message type, shared by the codec and bus tests."""

from __future__ import annotations

import dataclasses

from schemas import messages
from schemas.conformance_kit import SAMPLES as KIT_SAMPLES

REF = messages.CommandRef(
    seq=41,
    stamp_ns=1_765_000_000_000_000_000,
    source="operator-host-a",
    received_ns=1_765_000_000_000_100_000,
)
LEVEL = (0.0, 0.0, 0.0, 1.0)
# The conformance kit's status is this file's, but for its counts and seq (REF's run).
KIT_STATUS = KIT_SAMPLES[messages.VehicleStatus.KEY]
assert isinstance(KIT_STATUS, messages.VehicleStatus)

SAMPLES: dict[type, messages.Message] = {
    messages.Setpoint: messages.Setpoint((1.0, -2.0, 1.5), (0.1, 0.0, -0.2), 0.75),
    messages.ArmCommand: messages.ArmCommand((0.5, -0.3, 1.2), True),
    messages.ModeCommand: messages.ModeCommand("takeoff"),
    messages.VehiclePose: messages.VehiclePose(
        (1.0, 2.0, 3.0),
        (0.0, 0.0, 0.38268343236508984, 0.9238795325112867),
        (0.5, 0.0, -0.1),
        (0.01, -0.02, 0.3),
        12.5,
        REF,
    ),
    messages.ArmJoints: messages.ArmJoints(
        (0.5, -0.3, 1.2), (0.0, 0.1, -0.1), 0.08, (0.035, 0.035), False, 12.5, None
    ),
    messages.VehicleStatus: dataclasses.replace(
        KIT_STATUS,
        last_setpoint_seq=41,
        accepted={"cmd/setpoint": 40},
        rejected={"cmd/setpoint": 2},
        last_rejection="cmd/setpoint: field 'yaw_rad': must be finite",
    ),
    messages.WorldObjects: messages.WorldObjects(
        (messages.ObjectPose("payload", (2.0, 0.0, 0.77), LEVEL, False),), 12.5
    ),
    messages.RobotModel: messages.RobotModel("aerial_manipulator", "<robot name='aerial_manipulator'/>"),
    messages.WorldDescription: messages.WorldDescription(
        "yard",
        (
            messages.WorldBody(
                "table", "box", (0.8, 0.6, 0.75), (2.0, 0.0, 0.375), 0.0, 0.0, (120.0, 80.0, 40.0), False
            ),
            messages.WorldBody(
                "payload", "box", (0.04, 0.04, 0.04), (2.0, 0.0, 0.77), 0.0, 0.16, (220.0, 40.0, 40.0), True
            ),
        ),
        (messages.WorldZone("drop_zone", (0.0, 2.0, 0.0), (0.8, 0.8, 0.01), (40.0, 200.0, 80.0)),),
    ),
}
