"""Is a figure sampled over a long run flat, or does it grow? A least-squares line and its noise (pure).

Over the samples after the settling time, fit value = a + b·t. The growth is b times the span the
samples cover; the noise is the residual standard deviation s about the line. The figure is
"flat" when |growth| ≤ tolerance = max(floor, 3·s): what the line adds over the run is within the
sample-to-sample noise, or below `floor`, a change too small to matter (2 MiB of memory, 0.2 ms of
delay, 2 % of a core). Beyond it the figure "GROWS" (or "shrinks", which is no leak).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

NOISE_MULTIPLE = 3.0
MIN_SAMPLES = 3  # a line through two points has no residual to tell noise by
FLAT, GROWS, SHRINKS, TOO_FEW = "flat", "GROWS", "shrinks", "too few samples"


@dataclass(frozen=True, slots=True)
class Line:
    intercept: float
    slope_per_s: float
    residual_std: float
    slope_se_per_s: float  # the slope's standard error


def least_squares(times_s: Sequence[float], values: Sequence[float]) -> Line:
    """The least-squares line through at least MIN_SAMPLES points at two or more distinct times."""
    t = np.asarray(times_s, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    t_mean, y_mean = t.mean(), y.mean()
    spread = float(((t - t_mean) ** 2).sum())
    slope = float(((t - t_mean) * (y - y_mean)).sum()) / spread
    intercept = float(y_mean) - slope * float(t_mean)
    residuals = y - (intercept + slope * t)
    residual_std = math.sqrt(float((residuals**2).sum()) / (len(t) - 2))
    return Line(intercept, slope, residual_std, residual_std / math.sqrt(spread))


@dataclass(frozen=True, slots=True)
class Trend:
    samples: int
    first: float  # the first and last samples fitted, as measured
    last: float
    slope_per_min: float
    slope_se_per_min: float
    growth: float  # slope · span: what the line adds from the first sample fitted to the last
    residual_std: float
    tolerance: float
    verdict: str

    def as_json(self) -> dict[str, float | int | str]:
        return {
            "samples": self.samples,
            "first": self.first,
            "last": self.last,
            "slope_per_min": self.slope_per_min,
            "slope_se_per_min": self.slope_se_per_min,
            "growth": self.growth,
            "residual_std": self.residual_std,
            "tolerance": self.tolerance,
            "verdict": self.verdict,
        }


def verdict_of(growth: float, tolerance: float) -> str:
    if growth > tolerance:
        return GROWS
    return SHRINKS if growth < -tolerance else FLAT


def trend(times_s: Sequence[float], values: Sequence[float], floor: float, after_s: float = 0.0) -> Trend:
    """The trend of `values` sampled at `times_s`, over the samples at or after `after_s`
    (samples that are NaN, e.g. a window with no messages, are left out)."""
    kept = [(t, v) for t, v in zip(times_s, values, strict=True) if t >= after_s and not math.isnan(v)]
    if len(kept) < MIN_SAMPLES or len({t for t, _ in kept}) < 2:
        nan = math.nan
        first, last = (kept[0][1], kept[-1][1]) if kept else (nan, nan)
        return Trend(len(kept), first, last, nan, nan, nan, nan, floor, TOO_FEW)
    t, v = zip(*kept, strict=True)
    line = least_squares(t, v)
    growth = line.slope_per_s * (t[-1] - t[0])
    tolerance = max(floor, NOISE_MULTIPLE * line.residual_std)
    return Trend(
        samples=len(kept),
        first=v[0],
        last=v[-1],
        slope_per_min=line.slope_per_s * 60.0,
        slope_se_per_min=line.slope_se_per_s * 60.0,
        growth=growth,
        residual_std=line.residual_std,
        tolerance=tolerance,
        verdict=verdict_of(growth, tolerance),
    )
