"""A representative vehicle/pose (with a reflected command), to size the floor's pings like the state."""

from __future__ import annotations

import time

from schemas import SCHEMA_VERSION, CommandRef, Header, VehiclePose


def representative_pose() -> tuple[VehiclePose, Header]:
    now_ns = time.time_ns()
    source = "sim-host-vehicle-machine"
    ref = CommandRef(123_456, now_ns, "operator-host-ground-machine", now_ns + 100_000)
    pose = VehiclePose(
        (0.123456789, -0.98765432, 1.00012345),
        (0.001234, -0.002345, 0.14943813, 0.98876),
        (0.0123, -0.0456, 0.0012),
        (0.0011, -0.0022, 0.0033),
        12.345,
        ref,
    )
    return pose, Header(234_567, now_ns, source, SCHEMA_VERSION, now_ns - 3_600_000_000_000)  # an hour's run
