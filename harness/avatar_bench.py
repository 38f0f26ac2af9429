"""avatar-bench: the avatar's own cost at the default 200 Hz pose + 200 Hz joints.

Starts sim-host and avatar-host (saving a recording) on loopback, lets them run, stops them and
prints the avatar's processing delay (message taken in → logged to Rerun) and its CPU share.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from harness.hosts import loopback_flags, start_host, wait_for_hosts
from schemas.ports import free_tcp_port
from schemas.runtime import add_number_arguments
from sim_host.daemon import SimConfig


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="avatar-bench", description=__doc__)
    parser.add_argument("--duration", type=float, default=20.0, help="seconds to run (default: %(default)s)")
    add_number_arguments(parser, ("--state-rate-hz", SimConfig().state_rate_hz, "sim state rate, Hz"))
    parser.add_argument(
        "--log-window-ms", type=float, default=None, help="avatar-host's --log-window-ms (default: its own)"
    )
    args = parser.parse_args(argv)
    window = [] if args.log_window_ms is None else ["--log-window-ms", str(args.log_window_ms)]
    with tempfile.TemporaryDirectory(prefix="avatar-bench-") as folder:
        out = Path(folder)
        port = free_tcp_port()
        sim = start_host(
            "sim-host", [*loopback_flags(port, listen=True), "--state-rate-hz", str(args.state_rate_hz)], out
        )
        avatar = start_host(
            "avatar-host",
            [
                *loopback_flags(port, listen=False),
                "--save",
                str(out / "bench.rrd"),
                "--stats-json",
                str(out / "stats.json"),
                *window,
            ],
            out,
        )
        try:
            if not wait_for_hosts(port, ["sim-host", "avatar-host"], 30.0):
                print(
                    "the hosts did not come online; logs:", sim.log_text()[-2000:], avatar.log_text()[-2000:]
                )
                return 1
            print(
                f"running {args.duration:.0f} s at {args.state_rate_hz:.0f} Hz pose + joints ...", flush=True
            )
            time.sleep(args.duration)  # the measured interval itself
        finally:
            avatar.stop()
            sim.stop()
        stats = json.loads((out / "stats.json").read_text())
    processing = stats["processing"]
    print(
        f"avatar processing (taken in → its scene sent to Rerun's sinks): p50 {processing['p50_ms']:.3f} ms, "
        f"p99 {processing['p99_ms']:.3f} ms, max {processing['max_ms']:.2f} ms, "
        f"over {processing['count']} messages"
    )
    print(f"avatar CPU share: {stats['cpu_share'] * 100:.1f} % of one core")
    for key, figures in stats["keys"].items():
        if figures.get("count"):
            print(
                f"  {key}: {figures['accepted']} messages, sim → avatar p50 {figures['p50_ms']:.3f} ms, "
                f"p99 {figures['p99_ms']:.3f} ms, gaps {figures['gaps']}"
            )
    return 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
