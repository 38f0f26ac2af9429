"""avatar-bench: the avatar's own cost at the default 200 Hz pose + 200 Hz joints.

Starts sim-host and avatar-host (saving a recording) on loopback and, once the avatar has drawn the
sim's model and world and settled, measures for `--duration`: the avatar's CPU share (the whole
process, and its main thread apart from Rerun's and Zenoh's threads) and its processing delay
(message taken in → its scene sent to Rerun's sinks), as the avatar's own per-second p50 / p99 / max
in its recording. Start-up (imports, the model's meshes) is left out; the avatar's whole-run figures
are printed after.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import psutil

from avatar_host.overlays import PROCESSING_PLOT
from avatar_host.recording import read_scalars
from harness.hosts import HostProcess, loopback_flags, start_host, wait_for_hosts
from schemas.ports import free_tcp_port
from schemas.runtime import add_number_arguments
from sim_host.daemon import SimConfig

SETTLE_S = 2.0  # after the world is drawn, before measuring
WORLD_DRAWN = "world '"  # the avatar's event once it has drawn the sim's world


@dataclass(frozen=True)
class Cost:
    """CPU seconds of the avatar over the measured interval: all its threads, and its main thread."""

    wall_s: float
    process_s: float
    main_s: float
    start_ns: int
    end_ns: int


def _cpu_s(process: psutil.Process) -> tuple[float, float]:
    times = process.cpu_times()
    main = next(t for t in process.threads() if t.id == process.pid)
    return times.user + times.system, main.user_time + main.system_time


def measure(avatar: HostProcess, duration_s: float) -> Cost:
    process = psutil.Process(avatar.process.pid)
    start_ns, start_wall = time.time_ns(), time.monotonic()
    process_start, main_start = _cpu_s(process)
    time.sleep(duration_s)  # the measured interval itself
    process_end, main_end = _cpu_s(process)
    wall_s = time.monotonic() - start_wall
    return Cost(wall_s, process_end - process_start, main_end - main_start, start_ns, time.time_ns())


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="avatar-bench", description=__doc__)
    parser.add_argument(
        "--duration", type=float, default=20.0, help="seconds measured (default: %(default)s)"
    )
    add_number_arguments(parser, ("--state-rate-hz", SimConfig().state_rate_hz, "sim state rate, Hz"))
    parser.add_argument(
        "--log-window-ms", type=float, default=None, help="avatar-host's --log-window-ms (default: its own)"
    )
    return parser


def _report(cost: Cost, recording: Path, stats: dict[str, object]) -> None:
    print(
        f"avatar CPU share: {cost.process_s / cost.wall_s * 100:.1f} % of one core "
        f"(its main thread {cost.main_s / cost.wall_s * 100:.1f} %; the rest Rerun's and Zenoh's threads)"
    )
    stamps_ns, per_second_ms = read_scalars(recording, f"/{PROCESSING_PLOT}")
    inside = per_second_ms[(stamps_ns >= cost.start_ns) & (stamps_ns <= cost.end_ns)]
    if len(inside):
        p50, p99, worst = np.median(inside[:, 0]), np.median(inside[:, 1]), inside[:, 1].max()
        print(
            f"avatar processing (taken in → its scene sent to Rerun's sinks), per second over "
            f"{len(inside)} s: p50 {p50:.3f} ms, p99 {p99:.3f} ms (worst second's p99 {worst:.3f} ms, "
            f"max {inside[:, 2].max():.2f} ms)"
        )
    processing = stats["processing"]
    assert isinstance(processing, dict)
    print(
        f"the avatar's whole run, start-up included: CPU {float(str(stats['cpu_share'])) * 100:.1f} %, "
        f"processing p50 {processing['p50_ms']:.3f} ms, p99 {processing['p99_ms']:.3f} ms over "
        f"{processing['count']} messages"
    )
    keys = stats["keys"]
    assert isinstance(keys, dict)
    for key, figures in keys.items():
        if figures.get("count"):
            print(
                f"  {key}: {figures['accepted']} messages, sim → avatar p50 {figures['p50_ms']:.3f} ms, "
                f"p99 {figures['p99_ms']:.3f} ms, gaps {figures['gaps']}"
            )


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    window = [] if args.log_window_ms is None else ["--log-window-ms", str(args.log_window_ms)]
    with tempfile.TemporaryDirectory(prefix="avatar-bench-") as folder:
        out = Path(folder)
        port = free_tcp_port()
        sim_flags = [*loopback_flags(port, listen=True), "--state-rate-hz", str(args.state_rate_hz)]
        sim = start_host("sim-host", sim_flags, out)
        recording = out / "bench.rrd"
        avatar_flags = [*loopback_flags(port, listen=False), "--save", str(recording)]
        avatar = start_host(
            "avatar-host", [*avatar_flags, "--stats-json", str(out / "stats.json"), *window], out
        )
        try:
            online = wait_for_hosts(port, ["sim-host", "avatar-host"], 30.0)
            if not (online and avatar.wait_for_log(WORLD_DRAWN, 30.0)):
                print("the hosts did not come up; logs:", sim.log_text()[-2000:], avatar.log_text()[-2000:])
                return 1
            time.sleep(SETTLE_S)
            print(
                f"measuring {args.duration:.0f} s at {args.state_rate_hz:.0f} Hz pose + joints ...",
                flush=True,
            )
            cost = measure(avatar, args.duration)
        finally:
            avatar.stop()
            sim.stop()
        _report(cost, recording, json.loads((out / "stats.json").read_text()))
    return 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
