"""teleop-bench soak: a long local run that samples every process's memory and CPU and the delays.

Every `period_s` the sampler reads each process's VmRSS, RssAnon, CPU time and threads from /proc,
and the size of the avatar's recording. After the run the delays of each window between two
samples are taken from the avatar's recording and the probe's rows (messages binned by their
publish stamp), so each sample row has the memory at its time and the delays of the window
before it. Trends (teleop_bench.trend) say whether memory, CPU and delays stay flat.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from harness import hosts
from schemas import ArmJoints, Setpoint, VehiclePose
from teleop_bench.analysis import (
    CHAINS,
    PART_NAMES,
    STATE_KEYS,
    Clocks,
    Ints,
    Receipts,
    Window,
    command_hop,
    end_to_end,
    probe_rows,
    state_hop,
)
from teleop_bench.procfs import ProcessUsage, children, command_line, read_usage
from teleop_bench.stats import Row, Stats, delay_stats
from teleop_bench.trend import GROWS, TOO_FEW, Trend, trend

HOSTS = ("sim-host", "avatar-host", "operator-host")
# avatar-host --serve-web's children: the web viewer's own avatar, and the Rerun server it feeds
WEB_PARTS = {"avatar-web": "avatar_host.web_avatar", "web-server": "rerun_cli/rerun"}
TABLE_PROCESSES = (*HOSTS, *WEB_PARTS, "probe")  # the probe is the bench's receiver: it must stay flat too
SAMPLED = (*TABLE_PROCESSES, "floor-ping", "floor-pong")
END_TO_END, FLOOR = "end to end", "floor"
DELAY_KEYS = (*(command for command, _ in CHAINS), *STATE_KEYS, END_TO_END, FLOOR)
TABLE_DELAYS = (VehiclePose.KEY, ArmJoints.KEY, Setpoint.KEY, END_TO_END, FLOOR)
MEMORY_FLOOR_MIB = 2.0
DELAY_FLOOR_MS = 0.2
CPU_FLOOR_PERCENT = 2.0
TAIL_S = 2.0  # the hosts fly this long after the last sample, so it finds every one still running
MIB = 1024.0 * 1024.0


@dataclass
class Sample:
    """One sample: memory at t_s, and the CPU share and delays of the window since the previous one."""

    t_s: float
    unix_ns: int
    usage: dict[str, ProcessUsage]
    recording_mib: float
    cpu_percent: dict[str, float] = field(default_factory=dict)
    delays: dict[str, Stats] = field(default_factory=dict)
    rejected: int = 0

    def as_json(self) -> dict[str, Any]:
        return {
            "t_s": self.t_s,
            "unix_ns": self.unix_ns,
            "processes": {
                name: usage.as_json() | {"cpu_percent": self.cpu_percent.get(name, math.nan)}
                for name, usage in self.usage.items()
            },
            "recording_mib": self.recording_mib,
            "delays": self.delays,
            "rejected": self.rejected,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Sample:
        """A sample as --json wrote it (figures with no data were written as null)."""
        processes: dict[str, dict[str, Any]] = data["processes"]
        cpu = {name: p["cpu_percent"] for name, p in processes.items() if p.get("cpu_percent") is not None}
        delays = {key: _nan_for_null(stats) for key, stats in data["delays"].items()}
        return cls(
            t_s=data["t_s"],
            unix_ns=data["unix_ns"],
            usage={
                name: ProcessUsage(p["rss_mib"], p["rss_anon_mib"], p["cpu_s"], p["threads"])
                for name, p in processes.items()
            },
            recording_mib=data["recording_mib"],
            cpu_percent=cpu,
            delays=delays,
            rejected=data["rejected"],
        )


def cpu_percent(previous: Sample | None, usage: dict[str, ProcessUsage], t_s: float) -> dict[str, float]:
    """Each process's CPU share (% of one core) since the previous sample."""
    if previous is None or t_s <= previous.t_s:
        return {}
    return {
        name: 100.0 * (now.cpu_s - previous.usage[name].cpu_s) / (t_s - previous.t_s)
        for name, now in usage.items()
        if name in previous.usage
    }


def web_parts(avatar_pid: int) -> dict[str, int]:
    """The avatar's web viewer processes (a child and its child), by name."""
    parts = {}
    for child in children(avatar_pid):
        for pid in (child, *children(child)):
            line = command_line(pid)
            parts.update({name: pid for name, marker in WEB_PARTS.items() if marker in line})
    return parts


def sampled_pids(processes: hosts.Processes) -> dict[str, int]:
    pids = {p.name: p.process.pid for p in processes.started if p.name in SAMPLED}
    if "avatar-host" in pids:
        pids.update(web_parts(pids["avatar-host"]))
    return pids


class Sampler:
    """The run's watch: a sample at 0, period_s, 2·period_s, ... up to last_s (times from its first call)."""

    def __init__(
        self, period_s: float, last_s: float, recording: Path, on_sample: Callable[[Sample], None]
    ) -> None:
        self.period_s = period_s
        self.last_s = last_s
        self.recording = recording
        self.on_sample = on_sample
        self.samples: list[Sample] = []
        self._start_s: float | None = None

    def due_s(self) -> float:
        return len(self.samples) * self.period_s

    def __call__(self, processes: hosts.Processes) -> None:
        now_s = time.monotonic()
        if self._start_s is None:
            self._start_s = now_s
        t_s = now_s - self._start_s
        if self.due_s() > self.last_s + 1e-6 or t_s < self.due_s():
            return
        unix_ns = time.time_ns()
        usage = {}
        for name, pid in sampled_pids(processes).items():
            if (found := read_usage(pid)) is not None:
                usage[name] = found
        size_mib = self.recording.stat().st_size / MIB if self.recording.exists() else 0.0
        previous = self.samples[-1] if self.samples else None
        sample = Sample(t_s, unix_ns, usage, size_mib, cpu_percent(previous, usage, t_s))
        self.samples.append(sample)
        self.on_sample(sample)


def summary_ms(delays_ms: NDArray[np.float64], lost: int) -> Stats:
    stats = delay_stats(delays_ms.tolist(), lost)
    return {name: stats[name] for name in ("p50_ms", "p99_ms", "max_ms", "count", "lost")}


def summary_ns(delays_ns: Ints, lost: int) -> Stats:
    return summary_ms(delays_ns.astype(np.float64) * 1e-6, lost)


def floor_in(floor: dict[str, Any], window: Window) -> Stats:
    sent_ns = np.asarray(floor.get("sent_unix_ns", []), dtype=np.int64)
    one_way_ms = np.asarray(floor.get("one_way_ms", []), dtype=np.float64)
    if len(sent_ns) != len(one_way_ms):  # a ping without send times: no per-window floor
        return summary_ms(np.zeros(0), 0)
    return summary_ms(one_way_ms[window.holds(sent_ns)], 0)


def window_delays(
    probe: dict[str, Any], receipts: dict[str, Receipts], floor: dict[str, Any], window: Window
) -> dict[str, Stats]:
    """p50, p99, max, count and lost of every hop, end to end and the floor, over one window
    (messages by publish stamp; commands and end to end by the command's stamp)."""
    clocks = Clocks()
    out: dict[str, Stats] = {}
    for command_key, state_key in CHAINS:
        hop = command_hop(probe_rows(probe, state_key), clocks, window)
        out[command_key] = summary_ns(hop.transport_ns, 0)
    for state_key in STATE_KEYS:
        delays, lost, _ = state_hop(probe_rows(probe, state_key), receipts[state_key], clocks, window)
        out[state_key] = summary_ns(delays, lost)
    parts, lost = end_to_end(probe, receipts, clocks, window)
    out[END_TO_END] = summary_ns(parts["total"], lost)
    out[FLOOR] = floor_in(floor, window)
    return out


def count_in_window(rows: Sequence[Sequence[int]], window: Window) -> int:
    """From [stamp_ns, running total] rows: how much the total grew over the window."""
    before = [total for stamp_ns, total in rows if stamp_ns < window.start_ns]
    inside = [total for stamp_ns, total in rows if window.start_ns <= stamp_ns <= window.end_ns]
    return max(inside) - max(before, default=0) if inside else 0


def fill_delays(
    samples: list[Sample], probe: dict[str, Any], receipts: dict[str, Receipts], floor: dict[str, Any]
) -> None:
    """Give each sample after the first the delays and rejections of the window since the one before."""
    for previous, sample in itertools.pairwise(samples):
        window = Window(previous.unix_ns, sample.unix_ns - 1)
        sample.delays = window_delays(probe, receipts, floor, window)
        sample.rejected = count_in_window(probe.get("rejected_rows", []), window)


@dataclass(frozen=True, slots=True)
class ModeChange:
    t_s: float  # from the first sample
    mode: str
    failsafe: str

    def as_json(self) -> dict[str, float | str]:
        return {"t_s": self.t_s, "mode": self.mode, "failsafe": self.failsafe}


def mode_changes(probe: dict[str, Any], start_unix_ns: int) -> list[ModeChange]:
    """The vehicle's mode and failsafe changes the probe saw, timed from the first sample."""
    return [
        ModeChange((stamp_ns - start_unix_ns) * 1e-9, mode, failsafe)
        for stamp_ns, mode, failsafe in probe.get("mode_changes", [])
    ]


@dataclass
class Trends:
    memory_mib: dict[str, Trend]
    memory_late_mib: dict[str, Trend]  # over the second half only: a leak grows there too
    cpu_percent: dict[str, Trend]
    delays_ms: dict[str, dict[str, Trend]]  # key → {"p50": ..., "p99": ...}
    recording_mib: Trend

    def as_json(self) -> dict[str, Any]:
        return {
            "memory_mib": {name: t.as_json() for name, t in self.memory_mib.items()},
            "memory_late_mib": {name: t.as_json() for name, t in self.memory_late_mib.items()},
            "cpu_percent": {name: t.as_json() for name, t in self.cpu_percent.items()},
            "delays_ms": {
                key: {q: t.as_json() for q, t in by_q.items()} for key, by_q in self.delays_ms.items()
            },
            "recording_mib": self.recording_mib.as_json(),
        }


def _series(samples: Sequence[Sample], value: Callable[[Sample], float]) -> tuple[list[float], list[float]]:
    return [s.t_s for s in samples], [value(s) for s in samples]


def _rss(name: str) -> Callable[[Sample], float]:
    return lambda s: s.usage[name].rss_mib if name in s.usage else math.nan


def _cpu(name: str) -> Callable[[Sample], float]:
    return lambda s: s.cpu_percent.get(name, math.nan)


def _delay(key: str, figure: str) -> Callable[[Sample], float]:
    return lambda s: float(s.delays[key][figure]) if key in s.delays else math.nan


def late_start_s(samples: Sequence[Sample], settle_s: float) -> float:
    """Where the second half of the fitted samples starts."""
    return (max(settle_s, samples[0].t_s) + samples[-1].t_s) / 2 if samples else settle_s


def trends_of(samples: Sequence[Sample], settle_s: float) -> Trends:
    """Every trend over the samples at or after settle_s (memory also over the second half)."""
    names = [name for name in SAMPLED if any(name in s.usage for s in samples)]
    late_s = late_start_s(samples, settle_s)
    return Trends(
        memory_mib={n: trend(*_series(samples, _rss(n)), MEMORY_FLOOR_MIB, settle_s) for n in names},
        memory_late_mib={n: trend(*_series(samples, _rss(n)), MEMORY_FLOOR_MIB, late_s) for n in names},
        cpu_percent={n: trend(*_series(samples, _cpu(n)), CPU_FLOOR_PERCENT, settle_s) for n in names},
        delays_ms={
            key: {
                q: trend(*_series(samples, _delay(key, f"{q}_ms")), DELAY_FLOOR_MS, settle_s)
                for q in ("p50", "p99")
            }
            for key in DELAY_KEYS
        },
        recording_mib=trend(*_series(samples, lambda s: s.recording_mib), 0.0, settle_s),
    )


def _cell(value: float, digits: int) -> str:
    return "—" if math.isnan(value) else f"{value:.{digits}f}"


def _pair(stats: Stats | None) -> str:
    if not stats or not stats["count"]:
        return "—"
    return f"{float(stats['p50_ms']):.2f} / {float(stats['p99_ms']):.2f}"


def sample_table(samples: Sequence[Sample]) -> str:
    """One row per sample: RSS of each process, CPU shares, the recording's size, delays, losses."""
    header = [
        "t s",
        *(f"{name} MiB" for name in TABLE_PROCESSES),
        "CPU % " + " / ".join(name.removesuffix("-host") for name in TABLE_PROCESSES),
        "recording MiB",
        *(f"{key} p50 / p99 ms" for key in TABLE_DELAYS),
        "lost",
        "rejected",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + " ---: |" * len(header)]
    for s in samples:
        lost = sum(int(s.delays[key]["lost"]) for key in STATE_KEYS if key in s.delays)
        cells = [
            f"{s.t_s:.0f}",
            *(_cell(_rss(name)(s), 1) for name in TABLE_PROCESSES),
            " / ".join(_cell(_cpu(name)(s), 0) for name in TABLE_PROCESSES),
            f"{s.recording_mib:.1f}",
            *(_pair(s.delays.get(key)) for key in TABLE_DELAYS),
            str(lost) if s.delays else "—",
            str(s.rejected) if s.delays else "—",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _signed(value: float, digits: int) -> str:
    return "—" if math.isnan(value) else f"{value:+.{digits}f}"


def trend_line(name: str, t: Trend, unit: str, digits: int) -> str:
    if math.isnan(t.growth):
        return f"  {name}: {t.verdict} ({t.samples} fitted)"
    return (
        f"  {name}: {t.first:.{digits}f} → {t.last:.{digits}f} {unit}, slope "
        f"{_signed(t.slope_per_min, digits + 1)} ± {t.slope_se_per_min:.{digits + 1}f} {unit}/min, "
        f"growth {_signed(t.growth, digits)} {unit} within ±{t.tolerance:.{digits}f} "
        f"(noise std {t.residual_std:.{digits}f}): {t.verdict}"
    )


def late_part(t: Trend) -> str:
    if math.isnan(t.growth):
        return f"second half: {t.verdict}"
    return f"second half: {_signed(t.slope_per_min, 2)} MiB/min, {t.verdict}"


def verdict_lines(trends: Trends, settle_s: float, last_s: float) -> list[str]:
    span = f"{settle_s:.0f} s → {last_s:.0f} s"
    late_s = (settle_s + last_s) / 2
    lines = [
        f"memory, VmRSS ({span}, and its second half from {late_s:.0f} s; flat: growth within "
        f"max({MEMORY_FLOOR_MIB:.0f} MiB, 3 std)):",
        *(
            f"{trend_line(name, t, 'MiB', 1)}; {late_part(trends.memory_late_mib[name])}"
            for name, t in trends.memory_mib.items()
        ),
        f"CPU, % of one core per window ({span}; flat: within max({CPU_FLOOR_PERCENT:.0f} %, 3 std)):",
        *(trend_line(name, t, "%", 1) for name, t in trends.cpu_percent.items()),
        f"delays per window ({span}; flat: within max({DELAY_FLOOR_MS} ms, 3 std)):",
    ]
    for key, by_quantile in trends.delays_ms.items():
        lines.extend(trend_line(f"{key} {q}", t, "ms", 2) for q, t in by_quantile.items())
    rec = trends.recording_mib
    lines.append(
        f"avatar recording: {rec.last:.1f} MiB at the end, growing "
        f"{_signed(rec.slope_per_min, 1)} MiB/min (it keeps every state message)"
    )
    return lines


def _judged(trends: dict[str, Trend], late: dict[str, Trend] | None = None) -> str:
    """'flat' when nothing grows (shrinking is no leak), else what grows (and whether it still grew in
    the second half), and what had too few samples."""
    off = []
    for name, t in trends.items():
        if t.verdict == GROWS:
            still = f", second half {late[name].verdict}" if late is not None else ""
            off.append(f"{name} GROWS {t.slope_per_min:+.2f}/min{still}")
        elif t.verdict == TOO_FEW:
            off.append(f"{name}: {TOO_FEW}")
    return "; ".join(off) if off else "flat"


def summary_line(trends: Trends) -> str:
    """One line: memory of the hosts and the probe, and the delays' p50 and p99."""
    memory = {name: t for name, t in trends.memory_mib.items() if name in TABLE_PROCESSES}
    delays = {
        f"{key} {q}": t for key, by_q in trends.delays_ms.items() if key != FLOOR for q, t in by_q.items()
    }
    return f"verdict: memory (MiB) {_judged(memory, trends.memory_late_mib)}; delays (ms) {_judged(delays)}"


def run_notes(samples: Sequence[Sample], changes: Sequence[ModeChange]) -> list[str]:
    """What else happened: the vehicle's mode changes, and commands the sim rejected."""
    lines = [
        f"vehicle at t {c.t_s:.1f} s: mode {c.mode}"
        + (f", failsafe {c.failsafe}" if c.failsafe != "none" else "")
        for c in changes
    ]
    rejected = [s for s in samples if s.rejected]
    if rejected:
        lines.append(
            f"warning: the sim rejected {sum(s.rejected for s in rejected)} commands, in {len(rejected)} "
            f"windows from t {rejected[0].t_s:.0f} s (see logs/sim-host.log): those windows do not "
            "measure a flying vehicle's command hops"
        )
    return lines


def progress_text(sample: Sample) -> str:
    rss = ", ".join(f"{name} {usage.rss_mib:.0f}" for name, usage in sample.usage.items() if name in HOSTS)
    return f"t {sample.t_s:.0f} s: RSS MiB {rss}"


def _nan_for_null(stats: dict[str, Any]) -> dict[str, Any]:
    return {name: math.nan if value is None else value for name, value in stats.items()}


def whole_run_rows(report: dict[str, Any]) -> list[Row]:
    """The whole run's table rows (as `local` prints them) from the report's JSON figures."""
    rows = [
        Row(key, hop["path"], _nan_for_null(hop), hop.get("rate_hz")) for key, hop in report["hops"].items()
    ]
    end_to_end = report["end_to_end"]
    rows.append(Row(END_TO_END, end_to_end["path"], _nan_for_null(end_to_end)))
    rows.extend(Row("", PART_NAMES[name], _nan_for_null(part)) for name, part in end_to_end["parts"].items())
    floor = report["floor"]
    rows.append(Row(FLOOR, f"bare Zenoh {floor['method']}", _nan_for_null(floor), floor["rate_hz"]))
    return rows
