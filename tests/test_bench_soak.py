"""teleop-bench soak, for real but short: every process sampled, plausible figures, a verdict per host.

A 40 s run is too short to call memory flat or growing with confidence on a shared machine, so this
checks the shape and plausibility of the figures; the 10-minute soak is a benchmark, not a test.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path
from typing import Any

import pytest

from harness.hosts import BIN_DIR

DURATION_S, SAMPLE_S, SETTLE_S = 40, 5, 10
HOSTS = ("sim-host", "avatar-host", "operator-host")
WEB_PARTS = ("avatar-web", "web-server")  # avatar-host --serve-web's children: sampled, and judged
PROCESSES = (*HOSTS, *WEB_PARTS, "probe", "floor-ping", "floor-pong")
DELAYS = ("vehicle/pose", "arm/joints", "cmd/setpoint", "cmd/arm", "end to end", "floor")
VERDICT = re.compile(r": (flat|GROWS|shrinks)(;|$)")


@pytest.fixture(scope="module")
def soak_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("bench-soak")


@pytest.fixture(scope="module")
def soak_run(soak_out: Path) -> tuple[dict[str, Any], str]:
    out = soak_out
    command = [
        str(BIN_DIR / "teleop-bench"),
        "soak",
        *("--duration", str(DURATION_S), "--sample-s", str(SAMPLE_S), "--settle-s", str(SETTLE_S)),
        *("--json", str(out / "soak.json"), "--out", str(out)),
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=150, check=False)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    report: dict[str, Any] = json.loads((out / "soak.json").read_text())
    return report, result.stdout


def test_every_sample_has_every_process_with_plausible_memory_and_cpu(
    soak_run: tuple[dict[str, Any], str],
) -> None:
    samples = soak_run[0]["samples"]
    assert [round(sample["t_s"]) for sample in samples] == list(range(0, DURATION_S + 1, SAMPLE_S))
    for sample in samples[1:]:  # at 0 s the operator has only just been started
        assert set(sample["processes"]) == set(PROCESSES), sample["t_s"]
        for name, process in sample["processes"].items():
            assert 10.0 < process["rss_mib"] < 2000.0, (name, sample["t_s"], process)
            assert 0.0 < process["rss_anon_mib"] <= process["rss_mib"], (name, process)
            assert 0.0 <= process["cpu_percent"] <= 200.0, (name, process)  # two cores at most
        assert sample["processes"]["sim-host"]["cpu_percent"] > 5.0  # it runs physics at 1 kHz
    sizes_mib = [sample["recording_mib"] for sample in samples]
    assert sizes_mib == sorted(sizes_mib) and sizes_mib[-1] > sizes_mib[1] > 0.0


def test_every_window_has_positive_ordered_delays_of_every_hop(soak_run: tuple[dict[str, Any], str]) -> None:
    samples = soak_run[0]["samples"]
    assert samples[0]["delays"] == {}
    for sample in samples[2:]:  # the first window holds the operator's start-up
        for key in DELAYS:
            delays = sample["delays"][key]
            assert delays["count"] > 0, (key, sample["t_s"])
            assert 0.0 < delays["p50_ms"] <= delays["p99_ms"] <= delays["max_ms"] < 5000.0, (key, delays)
        assert sample["delays"]["vehicle/pose"]["count"] > 100 * SAMPLE_S  # 200 Hz, with room for load


def test_the_trends_and_printed_verdicts_cover_every_host_and_delay(
    soak_run: tuple[dict[str, Any], str],
) -> None:
    report, stdout = soak_run
    trends = report["trends"]
    assert set(trends["memory_mib"]) == set(PROCESSES) and set(trends["cpu_percent"]) == set(PROCESSES)
    fitted = len(range(SETTLE_S, DURATION_S + 1, SAMPLE_S))
    for name in (*HOSTS, *WEB_PARTS):
        memory = trends["memory_mib"][name]
        assert memory["samples"] == fitted and memory["verdict"] in ("flat", "GROWS", "shrinks")
        assert memory["tolerance"] >= 2.0
    for key in DELAYS:
        assert trends["delays_ms"][key]["p50"]["verdict"] in ("flat", "GROWS", "shrinks"), key
    assert report["setup"]["mode"] == "soak" and report["setup"]["sample_s"] == SAMPLE_S
    lines = stdout.splitlines()
    for name in PROCESSES:
        assert any(line.startswith(f"  {name}: ") and " MiB, slope " in line and VERDICT.search(line)
                   for line in lines), name  # fmt: skip
    for key in DELAYS:
        assert any(line.startswith(f"  {key} p99: ") and VERDICT.search(line) for line in lines), key
    header = next(line for line in lines if line.startswith("| t s |"))
    assert "sim-host MiB" in header and "end to end p50 / p99 ms" in header
    assert sum(line.startswith("| ") and line[2].isdigit() for line in lines) == len(report["samples"])
    assert any(line.startswith("avatar recording: ") for line in lines)
    assert any(line.startswith("verdict: memory (MiB) ") and "; delays (ms) " in line for line in lines)


def test_the_vehicles_mode_changes_are_reported(soak_run: tuple[dict[str, Any], str]) -> None:
    report, stdout = soak_run
    modes = [event["mode"] for event in report["events"]]
    assert "flying" in modes, report["events"]
    assert any(
        line.startswith("vehicle at t ") and line.endswith("mode flying") for line in stdout.splitlines()
    )


def test_a_saved_soak_reports_again_without_running(
    soak_run: tuple[dict[str, Any], str], soak_out: Path
) -> None:
    stdout = soak_run[1]
    again = subprocess.run(
        [
            str(BIN_DIR / "teleop-bench"),
            "soak",
            "--report",
            str(soak_out / "soak.json"),
            "--settle-s",
            str(SETTLE_S),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert again.stdout == stdout.replace(f"samples and figures written to {soak_out / 'soak.json'}\n", "")
