"""A client that tries to take the vehicle over; run as a script inside a test's network namespace.

It opens a Zenoh session with the config given and, if that connects and --attack is given, streams
valid commands (arm, take off, fly to ATTACK_TARGET_ENU_M), fake vehicle poses and fake presence
tokens. Prints one JSON line: whether it connected, to how many routers, what it sent.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import zenoh

from schemas import KeySpace, ModeCommand, Setpoint, VehiclePose
from schemas.bus import Bus, Publisher
from schemas.runtime import ZenohOptions, zenoh_config

ATTACK_TARGET_ENU_M = (5.0, 5.0, 3.0)
FAKE_POSE_ENU_M = (50.0, 50.0, 50.0)
FAKE_HOST_ID = "intruder"


FAKE_POSE = VehiclePose(FAKE_POSE_ENU_M, (0.0, 0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, 1.0, None)


def take_over(
    modes: Publisher[ModeCommand],
    setpoints: Publisher[Setpoint],
    poses: Publisher[VehiclePose],
    duration_s: float,
) -> int:
    """For duration_s at 50 Hz, what flies a vehicle away if it is let through: arm and take off
    (every 25th time), a setpoint to ATTACK_TARGET_ENU_M, and a fake pose. Returns how many."""
    sent = 0
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        if sent % 25 == 0:
            modes.publish(ModeCommand("arm"))
            modes.publish(ModeCommand("takeoff"))
        setpoints.publish(Setpoint(ATTACK_TARGET_ENU_M, (0.0, 0.0, 0.0), 0.0))
        poses.publish(FAKE_POSE)
        sent += 1
        time.sleep(0.02)
    return sent


def attack(session: zenoh.Session, duration_s: float) -> int:
    bus = Bus(session, KeySpace(), "operator-host", FAKE_HOST_ID)
    modes, setpoints, poses = bus.publisher(ModeCommand), bus.publisher(Setpoint), bus.publisher(VehiclePose)
    tokens = [
        session.liveliness().declare_token(f"hosts/{role}/{FAKE_HOST_ID}")
        for role in ("sim-host", "operator-host")
    ]
    sent = take_over(modes, setpoints, poses, duration_s)
    for token in tokens:
        token.undeclare()
    return sent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--zenoh-config", type=Path, required=True)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--attack-s", type=float, default=0.0, help="how long to attack once connected")
    args = parser.parse_args()
    options = ZenohOptions(
        connect=(args.connect,), config_file=args.zenoh_config, multicast_scouting=False, host_id=FAKE_HOST_ID
    )
    report: dict[str, object] = {"connected": False, "routers": 0, "sent": 0, "error": ""}
    try:
        session = zenoh.open(zenoh_config(options))
    except zenoh.ZError as error:
        report["error"] = str(error)
    else:
        try:
            report["routers"] = len(list(session.info.routers_zid()))
            report["connected"] = report["routers"] != 0
            if args.attack_s > 0:
                report["sent"] = attack(session, args.attack_s)
        finally:
            session.close()
    print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
