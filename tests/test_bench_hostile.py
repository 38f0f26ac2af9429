"""teleop-bench hostile, run as a user runs it: a real sim-host flying, a separate process spraying
60-65 KiB garbage and costly msgpack at 1,000/s on cmd/*, the figures printed and written as JSON.

The bounds are generous (a shared 2-vCPU machine, whose load swings the real-time factor between
0.35 and 1.0 from one 5 s phase to the next): the sprayed phase is compared with the quiet one
just before it, and only a sim that pays for what it rejects fails. Decoding each payload (~6 ms of
the sim's loop for the msgpack kind) left it at 0.03 of real time, 2.6 poses a second and ~35 CPU
seconds per simulated second; refusing each on its length costs microseconds.
"""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import msgpack

from teleop_bench import spray

PHASE_S = 5.0
RATE_HZ = 1000.0
BENCH = Path(sys.executable).parent / "teleop-bench"


def test_the_sprayed_payloads_are_costly_msgpack_and_garbage_of_60_to_65_kib() -> None:
    made = spray.payloads(random.Random(3))
    low, high = spray.SIZE_RANGE_BYTES
    assert all(low - 64 <= len(payload) <= high for _, payload in made)
    assert {kind for kind, _ in made} == set(spray.KINDS)
    costly = next(payload for kind, payload in made if kind == "msgpack")
    unpacked = msgpack.unpackb(costly)
    assert sum(len(group) for group in unpacked["padding"]) > 0.9 * len(costly)  # a list a byte


def test_hostile_payloads_at_1000_a_second_leave_the_vehicle_flying_on_time(tmp_path: Path) -> None:
    figures_path = tmp_path / "hostile.json"
    command = [str(BENCH), "hostile", "--duration", str(PHASE_S), "--rate-hz", str(RATE_HZ),
               "--out", str(tmp_path / "out"), "--json", str(figures_path)]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=240.0, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    print(done.stdout)
    for figure in (
        "real-time factor",
        "loop overruns",
        "vehicle/pose rate",
        "delay p99",
        "deviation",
        "CPU s",
    ):
        assert figure in done.stdout, done.stdout
    report = json.loads(figures_path.read_text())
    quiet, sprayed, sent = report["quiet"], report["sprayed"], report["spray"]["sent"]

    # What reached the sim was counted as rejected, and none was acted on. Sent blocking, all of it
    # should arrive: it did in every run since the sprayer lingers before closing its session; before
    # that, at load 8-14, two runs of ten lost 7 and 19 % (what still waited to be sent when the
    # session closed, presumably). Bounded rather than matched, so a loaded machine cannot fail it.
    assert sent >= 0.8 * RATE_HZ * PHASE_S, report["spray"]
    assert 0.75 * sent <= report["rejected_by_sim"] <= sent, report
    assert all(count == 0 for count in report["accepted_during_spray"].values()), report
    assert "bytes, at most 1024" in report["last_rejection"]
    assert sprayed["modes"] == ["flying"], sprayed
    assert report["setup"]["sim_exit_code"] == 0

    # The loop kept its pace compared with the quiet phase, and the vehicle stayed put.
    assert sprayed["real_time_factor"] >= 0.3 * quiet["real_time_factor"], (quiet, sprayed)
    assert sprayed["pose_rate_hz"] >= 0.3 * quiet["pose_rate_hz"], (quiet, sprayed)
    assert sprayed["max_deviation_m"] < 0.05, sprayed
    # What a simulated second costs the sim in CPU, whatever else runs: decoding the payloads made it
    # ~35 s; refusing them on their length leaves it where it is quiet (~0.6 s here).
    assert sprayed["sim_cpu_per_sim_s"] <= 2.0 * quiet["sim_cpu_per_sim_s"] + 0.3, (quiet, sprayed)
