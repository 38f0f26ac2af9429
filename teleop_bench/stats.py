"""Delay statistics in the benchmark's JSON shape, and the printed table (pure)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

Stats = dict[str, float | int]


def delay_stats(delays_ms: Sequence[float], lost: int = 0) -> Stats:
    """{"p50_ms", "p90_ms", "p99_ms", "max_ms", "min_ms", "count", "lost"} of one set of delays."""
    values = np.asarray(delays_ms, dtype=np.float64)
    if len(values) == 0:
        nan = float("nan")
        return {
            "p50_ms": nan,
            "p90_ms": nan,
            "p99_ms": nan,
            "max_ms": nan,
            "min_ms": nan,
            "count": 0,
            "lost": lost,
        }
    p50, p90, p99 = np.percentile(values, [50, 90, 99])
    return {
        "p50_ms": float(p50),
        "p90_ms": float(p90),
        "p99_ms": float(p99),
        "max_ms": float(values.max()),
        "min_ms": float(values.min()),
        "count": len(values),
        "lost": lost,
    }


@dataclass(frozen=True, slots=True)
class Row:
    name: str
    path: str
    stats: Mapping[str, Any]
    rate_hz: float | None = None


def _ms(value: float | int) -> str:
    return "—" if value != value else f"{value:.3f}"  # NaN when there were no samples


def format_table(rows: Sequence[Row], floor_p50_ms: float) -> str:
    """A Markdown table: p50, p90, p99, max (ms), count, lost, rate, and p50 as a ratio to the floor."""
    lines = [
        "| hop | path | p50 ms | p90 ms | p99 ms | max ms | count | lost | rate Hz | p50 / floor |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for row in rows:
        s = row.stats
        ratio = s["p50_ms"] / floor_p50_ms if floor_p50_ms > 0 and s["count"] else float("nan")
        rate = "" if row.rate_hz is None else f"{row.rate_hz:.1f}"
        lines.append(
            f"| {row.name} | {row.path} | {_ms(s['p50_ms'])} | {_ms(s['p90_ms'])} | {_ms(s['p99_ms'])} "
            f"| {_ms(s['max_ms'])} | {s['count']} | {s['lost']} | {rate} "
            f"| {'—' if ratio != ratio else f'{ratio:.1f}x'} |"
        )
    return "\n".join(lines)


def progress_bar(done_s: float, total_s: float, width: int = 30) -> str:
    fraction = min(1.0, max(0.0, done_s / total_s)) if total_s > 0 else 1.0
    filled = round(fraction * width)
    return f"[{'#' * filled}{'.' * (width - filled)}] {done_s:5.1f}/{total_s:.1f} s"
