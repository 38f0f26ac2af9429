"""sim-host --realtime-priority: SCHED_FIFO for the tick thread alone, refused where it would harm."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from harness.hosts import BIN_DIR, loopback_flags, start_host
from schemas.ports import free_tcp_port
from sim_host.realtime import request_realtime


def _policies(pid: int) -> dict[int, int]:
    """Each thread's scheduling policy (without the reset-on-fork flag)."""
    tids = [int(name) for name in os.listdir(f"/proc/{pid}/task")]
    return {tid: os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK for tid in tids}


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root (or CAP_SYS_NICE) here")
def test_only_the_tick_thread_runs_under_sched_fifo(tmp_path: Path) -> None:
    sim = start_host("sim-host", [*loopback_flags(free_tcp_port(), listen=True), "--realtime-priority", "5"],
                     tmp_path)  # fmt: skip
    try:
        assert sim.wait_for_log("running in real time (tick thread SCHED_FIFO 5)", 60.0), sim.log_text()
        policies = _policies(sim.process.pid)
        assert policies.pop(sim.process.pid) == os.SCHED_FIFO
        assert os.sched_getparam(sim.process.pid).sched_priority == 5
        assert len(policies) > 3 and set(policies.values()) == {os.SCHED_OTHER}, policies  # Zenoh's threads
    finally:
        assert sim.stop(timeout_s=20.0) == 0, sim.log_text()


def test_realtime_priority_is_refused_with_fast_and_out_of_range() -> None:
    for flags, reason in ((["--fast"], "never sleeps"), ([], "0 (off) to 99")):
        priority = "100" if not flags else "10"
        command = [str(BIN_DIR / "sim-host"), "--realtime-priority", priority, *flags]
        result = subprocess.run(command, capture_output=True, text=True, timeout=60)
        assert result.returncode == 2, result.stderr
        assert "--realtime-priority" in result.stderr and reason in result.stderr, result.stderr


def test_zero_leaves_the_thread_alone() -> None:
    before = os.sched_getscheduler(0)
    assert request_realtime(0) is None
    assert os.sched_getscheduler(0) == before
