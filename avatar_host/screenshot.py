"""avatar-screenshot: open a recording in a headless Rerun viewer, check every view renders without
error, and save screenshots of the whole viewer, the 3D scene and the onboard camera.

Needs a Vulkan driver; without a GPU, Debian's mesa-vulkan-drivers (software rendering) works.
"""

from __future__ import annotations

import argparse
import shutil
import socket
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun.experimental as rx

from avatar_host.robot import read_base

SHOTS = {
    "World": "world.png",
    "Onboard camera": "onboard_camera.png",
    "Following the vehicle": "following.png",
}
SETTLE_S = 3.0


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def screenshots(
    recording: Path, out_dir: Path, at_fraction: float, timeout_s: float = 60.0
) -> dict[str, list[str]]:
    """Save the screenshots; return each view's error reports (empty lists when all is well)."""
    stamps_ns, _, _ = read_base(recording)
    if len(stamps_ns) == 0:
        raise ValueError(f"{recording} holds no vehicle pose to look at")
    moment_ns = int(stamps_ns[min(len(stamps_ns) - 1, int(at_fraction * len(stamps_ns)))])
    executable = shutil.which("rerun", path=str(Path(sys.executable).parent)) or "rerun"
    viewer = rx.ViewerClient.spawn(headless=True, port=_free_port(), executable_path=executable)
    try:
        viewer.open(str(recording))
        deadline = time.monotonic() + timeout_s
        while viewer.get_state().loading and time.monotonic() < deadline:
            time.sleep(0.2)
        viewer.set_time("stamp", timestamp=np.datetime64(moment_ns, "ns"), play_state="paused")
        time.sleep(
            SETTLE_S
        )  # the viewer has no "painted" event to wait for; take_screenshot waits for a paint
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "viewer.png").write_bytes(viewer.take_screenshot())
        reports: dict[str, list[str]] = {}
        for view in viewer.get_state().views:
            reports[view.name] = [str(report) for report in view.reports]
            if view.name in SHOTS:
                (out_dir / SHOTS[view.name]).write_bytes(viewer.take_screenshot(view.view_id))
        return reports
    finally:
        viewer.quit()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="avatar-screenshot", description=__doc__)
    parser.add_argument("recording", type=Path, help="a recording written by avatar-host --save")
    parser.add_argument("--out", type=Path, default=Path("screenshots"), help="folder for the PNGs")
    parser.add_argument(
        "--at",
        type=float,
        default=0.5,
        metavar="FRACTION",
        help="moment to show, as a fraction of the flight (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    reports = screenshots(args.recording, args.out, args.at)
    failing = {name: errors for name, errors in reports.items() if errors}
    for name, errors in reports.items():
        print(f"{name}: {'; '.join(errors) if errors else 'ok'}")
    print(f"screenshots in {args.out}/: viewer.png, " + ", ".join(SHOTS.values()))
    return 1 if failing else 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
