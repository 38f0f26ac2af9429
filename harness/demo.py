"""The demo: sim, avatar and operator as separate processes on loopback fly the seed's pick and place.

Saves the avatar's Rerun recording, prints a summary read back from it, exits 0 when every
waypoint of the mission was reached. With a display (or --viewer) it opens the recording in Rerun.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np

from avatar_host.overlays import delay_entity
from avatar_host.recording import read_scalars, read_transforms
from avatar_host.robot import read_base
from avatar_host.world import FRAMES_ENTITY, object_frame
from harness.hosts import loopback_flags, start_host, wait_for_hosts
from operator_host.mission import Mission, load_mission
from schemas import ArmJoints, VehiclePose, VehicleStatus
from schemas.ports import free_tcp_port

WAYPOINT_TOLERANCE_M = 0.10


def default_mission() -> Path:
    return Path(str(resources.files("operator_host") / "missions" / "pick_and_place.toml"))


def fly(mission_path: Path, out_dir: Path, recording: Path) -> int:
    """Run the three hosts; return the operator's exit code (0 = mission flown)."""
    port = free_tcp_port()
    logs = out_dir / "logs"
    sim = start_host("sim-host", loopback_flags(port, listen=True), logs)
    avatar = start_host("avatar-host", [*loopback_flags(port, listen=False), "--save", str(recording)], logs)
    operator = None
    try:
        if not wait_for_hosts(port, ["sim-host", "avatar-host"], timeout_s=30.0):
            print("sim-host and avatar-host did not come online within 30 s; see", logs)
            return 1
        operator = start_host(
            "operator-host",
            [*loopback_flags(port, listen=False), "--mission", str(mission_path)],
            logs,
        )
        return operator.process.wait(timeout=load_mission(mission_path).duration_s + 60.0)
    finally:
        for host in (operator, avatar, sim):
            if host is not None and host.stop() != 0:
                print(f"{host.name} did not stop cleanly; see {host.log_path}")


def summarise(mission: Mission, recording: Path) -> bool:
    stamps_ns, positions_m, _ = read_base(recording)
    print(
        f"recording {recording}: {len(stamps_ns)} vehicle poses "
        f"over {(stamps_ns[-1] - stamps_ns[0]) * 1e-9 if len(stamps_ns) else 0:.1f} s"
    )
    if len(stamps_ns) == 0:
        return False
    print(
        f"  highest altitude {positions_m[:, 2].max():.2f} m, "
        f"final position {np.round(positions_m[-1], 3).tolist()} m"
    )
    reached = True
    for setpoint in mission.setpoints():
        target = np.array(setpoint.position_enu_m)
        closest_m = float(np.linalg.norm(positions_m - target, axis=1).min())
        ok = closest_m <= WAYPOINT_TOLERANCE_M
        reached &= ok
        print(
            f"  waypoint {target.tolist()} m: closest approach {closest_m * 100:.1f} cm "
            f"{'reached' if ok else 'MISSED'}"
        )
    _, objects_m, _ = read_transforms(recording, f"/{FRAMES_ENTITY}", object_frame("payload"))
    if len(objects_m):
        carried_m = float(objects_m[:, 2].max() - objects_m[0, 2])
        print(
            f"  the 160 g payload: lifted {carried_m:.2f} m, ended at {np.round(objects_m[-1], 2).tolist()} m"
        )
    for key in (VehiclePose.KEY, ArmJoints.KEY, VehicleStatus.KEY):
        _, delays_ms = read_scalars(recording, f"/{delay_entity(key)}")
        if len(delays_ms):
            p50, p99 = np.percentile(delays_ms, [50, 99])
            print(
                f"  {key}: {len(delays_ms)} messages, sim → avatar delay p50 {p50:.2f} ms, p99 {p99:.2f} ms"
            )
    return reached


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--mission", type=Path, default=default_mission(), help="mission file (TOML)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("demo-output"),
        help="folder for the recording and host logs (default: %(default)s)",
    )
    parser.add_argument(
        "--viewer",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="open the recording in the Rerun viewer (default: when a display exists)",
    )
    args = parser.parse_args()
    recording = args.out / "demo.rrd"
    recording.unlink(missing_ok=True)
    mission = load_mission(args.mission)
    print(f"flying mission '{mission.name}' ({mission.duration_s:.0f} s); logs in {args.out / 'logs'}")
    if fly(args.mission, args.out, recording) != 0:
        print("the operator did not complete the mission; see the logs")
        return 1
    reached = summarise(mission, recording)
    open_viewer = args.viewer if args.viewer is not None else bool(os.environ.get("DISPLAY"))
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    if open_viewer and rerun:
        subprocess.Popen([rerun, str(recording)])
    elif not open_viewer:
        print(f"open it with: .venv/bin/rerun {recording}")
    return 0 if reached else 1


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
