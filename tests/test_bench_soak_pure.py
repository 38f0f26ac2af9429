"""teleop-bench soak's parts: trends and verdicts, process usage, spilled chunks, per-window delays."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until

from teleop_bench.analysis import Receipts, Window
from teleop_bench.procfs import ProcessUsage, command_line, read_usage
from teleop_bench.run import merge_floor, merge_probe
from teleop_bench.soak import (
    DELAY_KEYS,
    SAMPLED,
    ModeChange,
    Sample,
    count_in_window,
    cpu_percent,
    fill_delays,
    mode_changes,
    run_notes,
    sample_table,
    summary_line,
    trends_of,
    verdict_lines,
)
from teleop_bench.spill import Spill, clear, read_chunks
from teleop_bench.trend import FLAT, GROWS, SHRINKS, TOO_FEW, least_squares, trend


def test_a_straight_line_is_fitted_exactly_and_its_growth_is_slope_times_span() -> None:
    times_s = [0.0, 10.0, 20.0, 30.0, 40.0]
    line = least_squares(times_s, [100.0 + 0.05 * t for t in times_s])
    assert line.slope_per_s == pytest.approx(0.05) and line.intercept == pytest.approx(100.0)
    assert line.residual_std == pytest.approx(0.0, abs=1e-9)
    grown = trend(times_s, [100.0 + 0.5 * t for t in times_s], floor=2.0)
    assert grown.growth == pytest.approx(20.0) and grown.slope_per_min == pytest.approx(30.0)
    assert grown.verdict == GROWS and grown.first == 100.0 and grown.last == 120.0


def test_noise_without_a_trend_is_flat_and_a_trend_above_the_noise_grows() -> None:
    times_s = [10.0 * i for i in range(60)]
    noise = [(-1.0) ** i * 1.5 for i in range(60)]  # ±1.5 MiB, no trend
    assert trend(times_s, [150.0 + n for n in noise], floor=2.0).verdict == FLAT
    # 1 MiB/min over 590 s is about 10 MiB: far beyond 3 times 1.5 MiB of noise.
    leaking = trend(times_s, [150.0 + t / 60.0 + n for t, n in zip(times_s, noise, strict=True)], 2.0)
    assert leaking.verdict == GROWS and leaking.slope_per_min == pytest.approx(1.0, abs=0.05)
    assert leaking.tolerance == pytest.approx(3 * leaking.residual_std)
    shrinking = trend(times_s, [150.0 - t / 60.0 for t in times_s], floor=2.0)
    assert shrinking.verdict == SHRINKS


def test_growth_below_the_floor_is_flat_even_without_noise() -> None:
    times_s = [0.0, 10.0, 20.0, 30.0]
    result = trend(times_s, [50.0, 50.5, 51.0, 51.5], floor=2.0)  # 1.5 MiB, perfectly straight
    assert result.residual_std == pytest.approx(0.0, abs=1e-9) and result.tolerance == 2.0
    assert result.verdict == FLAT


def test_trends_skip_the_settling_samples_and_nan_windows_and_need_three_points() -> None:
    times_s = [0.0, 10.0, 20.0, 30.0, 40.0]
    values = [10.0, 90.0, 91.0, math.nan, 92.0]  # start-up jump, then a window with no data
    result = trend(times_s, values, floor=2.0, after_s=10.0)
    assert result.samples == 3 and result.first == 90.0 and result.last == 92.0
    assert result.verdict == FLAT
    assert trend(times_s, values, floor=2.0, after_s=30.0).verdict == TOO_FEW


def test_this_process_reads_as_resident_and_a_gone_one_as_none() -> None:
    usage = read_usage(os.getpid())
    assert usage is not None and usage.rss_mib > 10.0 and usage.cpu_s > 0.0 and usage.threads >= 1
    assert 0.0 < usage.rss_anon_mib < usage.rss_mib  # the heap, less the mapped files (numpy's, ...)
    assert read_usage(2**22 + 1) is None  # above the kernel's largest pid


def test_the_heap_alone_grows_with_what_the_process_allocates() -> None:
    before = read_usage(os.getpid())
    block = bytearray(64 * 1024 * 1024)  # zero-filled: every page is touched, so resident
    after = read_usage(os.getpid())
    assert before is not None and after is not None and len(block) > 0
    assert after.rss_anon_mib - before.rss_anon_mib > 50.0, (before, after)


def test_an_exited_child_not_yet_reaped_reads_as_gone() -> None:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        assert wait_until(lambda: read_usage(child.pid) is None, 10.0)  # a zombie until waited for
        assert command_line(child.pid) == ""
    finally:
        child.wait()


def test_a_running_total_counts_what_it_grew_by_in_the_window() -> None:
    rows = [[100, 0], [200, 2], [300, 2], [400, 5], [500, 6]]
    assert count_in_window(rows, Window(250, 450)) == 3  # 2 before it, 5 at its end
    assert count_in_window(rows, Window(0, 150)) == 0
    assert count_in_window(rows, Window(600, 700)) == 0  # no status in the window


def test_spilled_chunks_merge_back_in_order_as_if_they_had_been_kept() -> None:
    chunks = [
        {
            "rows": {"vehicle/pose": [[0, 1, 2, -1, -1, -1, -1]]},
            "positions_m": [[0, 0, 1]],
            "rejected_rows": [],
        },
        {
            "rows": {"vehicle/pose": [[1, 5, 6, -1, -1, -1, -1]]},
            "positions_m": [[0, 0, 2]],
            "rejected_rows": [[5, 1]],
        },
    ]
    final = {
        "rows": {"vehicle/pose": [[2, 9, 9, -1, -1, -1, -1]]},
        "positions_m": [],
        "rejected_rows": [],
        "gaps": {},
    }
    merged = merge_probe(final, chunks)
    assert [row[0] for row in merged["rows"]["vehicle/pose"]] == [0, 1, 2]
    assert merged["positions_m"] == [[0, 0, 1], [0, 0, 2]] and merged["rejected_rows"] == [[5, 1]]
    assert merged["gaps"] == {}
    floor = merge_floor(
        {"one_way_ms": [3.0], "sent_unix_ns": [30], "lost": 1}, [{"one_way_ms": [1.0], "sent_unix_ns": [10]}]
    )
    assert floor == {"one_way_ms": [1.0, 3.0], "sent_unix_ns": [10, 30], "lost": 1}


def test_a_spill_writes_numbered_chunks_that_read_back_in_order(tmp_path: Path) -> None:
    spill = Spill(tmp_path / "chunks", every_s=0.0)
    assert spill.due()
    for index in range(3):
        spill.write({"index": index})
    assert [chunk["index"] for chunk in read_chunks(tmp_path / "chunks")] == [0, 1, 2]
    clear(tmp_path / "chunks")
    assert read_chunks(tmp_path / "chunks") == [] and read_chunks(tmp_path / "absent") == []
    assert not Spill(None, every_s=0.0).due()


def test_each_window_gets_the_delays_of_the_messages_stamped_in_it() -> None:
    # Poses stamped at 1, 2 (first window) and 11, 12 ms (second); each reflects a setpoint sent 1 ms
    # before and received 0.5 ms after that; the avatar gets each 0.3 ms after its stamp.
    ms = 1_000_000
    stamps_ns = [1 * ms, 2 * ms, 11 * ms, 12 * ms]
    rows = [[i, s, s, i, s - ms, s - ms // 2, s - ms // 2] for i, s in enumerate(stamps_ns)]
    probe = {"rows": {"vehicle/pose": rows, "arm/joints": [], "vehicle/status": []}}
    empty = Receipts(np.zeros(0, np.int64), np.zeros(0, np.int64))
    receipts = {
        "vehicle/pose": Receipts(np.array(stamps_ns), np.array(stamps_ns) + 300_000),
        "arm/joints": empty,
        "vehicle/status": empty,
    }
    floor = {"one_way_ms": [0.1, 0.2], "sent_unix_ns": [5 * ms, 15 * ms]}
    samples = [Sample(t_s, t_s * 10 * ms, {}, 0.0) for t_s in (0, 1, 2)]  # windows [0, 10) and [10, 20) ms
    fill_delays(samples, probe, receipts, floor)
    assert samples[0].delays == {}
    for sample in samples[1:]:
        assert sample.delays["vehicle/pose"]["count"] == 2 and sample.delays["vehicle/pose"]["lost"] == 0
        assert sample.delays["vehicle/pose"]["p50_ms"] == pytest.approx(0.3)
        assert sample.delays["cmd/setpoint"]["p50_ms"] == pytest.approx(0.5)
        assert sample.delays["end to end"]["p50_ms"] == pytest.approx(1.3)
        assert sample.delays["floor"]["count"] == 1
    assert samples[1].delays["floor"]["p50_ms"] == pytest.approx(0.1)
    assert samples[2].delays["floor"]["p50_ms"] == pytest.approx(0.2)


def test_the_sample_table_has_a_row_per_sample_and_the_verdicts_a_line_per_process() -> None:
    samples: list[Sample] = []
    for index in range(8):  # every process steady at 100 + i MiB, using 10 % of a core
        usage = {name: ProcessUsage(100.0 + i, 50.0, 1.0 * index, 4) for i, name in enumerate(SAMPLED)}
        previous = samples[-1] if samples else None
        samples.append(
            Sample(10.0 * index, index, usage, 1.5 * index, cpu_percent(previous, usage, 10.0 * index))
        )
    assert samples[3].cpu_percent["sim-host"] == pytest.approx(10.0)
    table = sample_table(samples).splitlines()
    assert len(table) == 2 + len(samples) and table[2].startswith("| 0 | 100.0 | 101.0 | 102.0 | 103.0 |")
    lines = verdict_lines(trends_of(samples, settle_s=20.0), 20.0, 70.0)
    for i, name in enumerate(SAMPLED):
        assert f"  {name}: {100 + i:.1f} → {100 + i:.1f} MiB" in "\n".join(lines)
        assert any(line.startswith(f"  {name}: 10.0 → 10.0 %") and line.endswith(": flat") for line in lines)
    assert "  vehicle/pose p99: too few samples (0 fitted)" in lines  # no delays filled in
    assert any(
        line.startswith("avatar recording: 10.5 MiB at the end, growing +9.0 MiB/min") for line in lines
    )


def test_the_summary_names_what_grows_and_calls_the_rest_flat() -> None:
    def samples_with(avatar_mib_per_sample: float) -> list[Sample]:
        out: list[Sample] = []
        for index in range(10):
            usage = {name: ProcessUsage(100.0, 50.0, 0.0, 4) for name in SAMPLED}
            usage["avatar-host"] = ProcessUsage(100.0 + avatar_mib_per_sample * index, 50.0, 0.0, 4)
            delays = {
                key: {"p50_ms": 0.5, "p99_ms": 2.0, "max_ms": 3.0, "count": 9, "lost": 0}
                for key in DELAY_KEYS
            }
            out.append(Sample(10.0 * index, index, usage, 0.0, delays=delays if index else {}))
        return out

    assert summary_line(trends_of(samples_with(0.0), 10.0)) == "verdict: memory (MiB) flat; delays (ms) flat"
    leaking = summary_line(trends_of(samples_with(2.5), 10.0))  # 2.5 MiB every 10 s
    assert (
        leaking == "verdict: memory (MiB) avatar-host GROWS +15.00/min, second half GROWS; delays (ms) flat"
    )


def test_a_step_of_memory_grows_over_the_run_but_not_in_its_second_half() -> None:
    """A buffer that filled once during a stall (a high-water mark) is not a leak: it stops."""
    samples = []
    for index in range(20):
        usage = {name: ProcessUsage(100.0 + (8.0 if index >= 5 else 0.0), 50.0, 0.0, 4) for name in SAMPLED}
        samples.append(Sample(10.0 * index, index, usage, 0.0))
    trends = trends_of(samples, settle_s=0.0)
    assert trends.memory_mib["sim-host"].verdict == GROWS
    assert trends.memory_late_mib["sim-host"].verdict == FLAT
    assert trends.memory_late_mib["sim-host"].samples == 10  # from 95 s on: 100 s ... 190 s


def test_a_sample_reads_back_from_its_json_with_nulls_as_nan() -> None:
    usage = {"sim-host": ProcessUsage(100.0, 50.0, 3.0, 12)}
    delays = {"vehicle/pose": {"p50_ms": 0.3, "p99_ms": 2.0, "max_ms": 3.0, "count": 5, "lost": 0}}
    sample = Sample(10.0, 123, usage, 4.5, {"sim-host": 40.0}, delays, rejected=2)
    data = json.loads(json.dumps(sample.as_json()))
    assert Sample.from_json(data) == sample
    data["delays"]["vehicle/pose"]["p50_ms"] = None  # as --json writes a figure with no samples
    data["processes"]["sim-host"]["cpu_percent"] = None
    again = Sample.from_json(data)
    assert math.isnan(float(again.delays["vehicle/pose"]["p50_ms"])) and again.cpu_percent == {}


def test_the_notes_tell_the_vehicles_mode_changes_and_rejected_commands() -> None:
    probe = {"mode_changes": [[1_000_000_000, "armed", "none"], [3_500_000_000, "flying", "hold"]]}
    changes = mode_changes(probe, start_unix_ns=500_000_000)
    assert changes == [ModeChange(0.5, "armed", "none"), ModeChange(3.0, "flying", "hold")]
    samples = [Sample(10.0 * i, i, {}, 0.0, rejected=500 if i >= 2 else 0) for i in range(4)]
    notes = run_notes(samples, changes)
    assert notes[:2] == ["vehicle at t 0.5 s: mode armed", "vehicle at t 3.0 s: mode flying, failsafe hold"]
    assert notes[2].startswith("warning: the sim rejected 1000 commands, in 2 windows from t 20 s")
    assert run_notes(samples[:2], []) == []
