"""Per-key one-way delay statistics from message stamps (pure)."""

from __future__ import annotations

import numpy as np

WINDOW_SAMPLES = 65_536


class DelayStats:
    """Delays of one key: a total count, and percentiles over the newest WINDOW_SAMPLES."""

    def __init__(self, window: int = WINDOW_SAMPLES) -> None:
        # Written through now (np.full, not np.zeros' untouched pages), so the window's 512 KiB is
        # resident from the start instead of creeping up over its first minutes of messages.
        self._window_ns = np.full(window, 0, dtype=np.int64)
        self.count = 0

    def add(self, delay_ns: int) -> None:
        self._window_ns[self.count % len(self._window_ns)] = delay_ns
        self.count += 1

    def summary_ms(self) -> dict[str, float]:
        if self.count == 0:
            return {"count": 0}
        delays_ms = self._window_ns[: min(self.count, len(self._window_ns))] * 1e-6
        p50, p90, p99 = np.percentile(delays_ms, [50, 90, 99])
        return {
            "count": self.count,
            "p50_ms": float(p50),
            "p90_ms": float(p90),
            "p99_ms": float(p99),
            "max_ms": float(delays_ms.max()),
        }


def format_summary(key: str, summary: dict[str, float]) -> str:
    if not summary.get("count"):
        return f"{key}: no messages"
    return (
        f"{key}: {int(summary['count'])} msgs, delay p50 {summary['p50_ms']:.2f} ms, "
        f"p90 {summary['p90_ms']:.2f} ms, p99 {summary['p99_ms']:.2f} ms, "
        f"max {summary['max_ms']:.2f} ms"
    )
