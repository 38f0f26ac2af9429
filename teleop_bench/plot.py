"""--plot: delay histograms per hop, and the seed's figure, vehicle vs avatar position over time."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from teleop_bench.analysis import ROW_WIDTH, STAMP, Figures, probe_rows
from teleop_bench.run import RawRun

if TYPE_CHECKING:
    from matplotlib.axes import Axes

INSTALL_HINT = "--plot needs matplotlib: pip install 'aerial-avatar[plot]' (or pip install matplotlib)"


def check_available() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise SystemExit(f"teleop-bench: {INSTALL_HINT}") from None


def draw(path: Path, raw: RawRun, result: Figures, receiver: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (histograms, positions) = plt.subplots(2, 1, figsize=(10, 9), layout="constrained")
    _histograms(histograms, result)
    _positions(positions, raw, receiver)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _histograms(axes: Axes, result: Figures) -> None:
    shown = ("cmd/setpoint", "vehicle/pose", "arm/joints", "end to end", "floor")
    series = {name: result.series_ns[name] * 1e-6 for name in shown if len(result.series_ns.get(name, ()))}
    top_ms = 1.3 * max((float(np.percentile(values, 99)) for values in series.values()), default=1.0)
    bins = np.linspace(0.0, max(0.5, top_ms), 80).tolist()
    for name, values_ms in series.items():
        axes.hist(
            values_ms,
            bins=bins,
            histtype="step",
            linewidth=1.4,
            label=f"{name}: p50 {np.median(values_ms):.2f} ms, p99 {np.percentile(values_ms, 99):.2f} ms",
        )
    axes.set_xlabel("one-way delay, ms (up to 1.3 x the slowest p99)")
    axes.set_ylabel("messages")
    axes.set_title("Delay per hop, end to end, and the transport floor")
    axes.legend(fontsize=8)


def _positions(axes: Axes, raw: RawRun, receiver: str) -> None:
    rows = probe_rows(raw.probe, "vehicle/pose")
    unsorted = np.array(raw.probe["rows"]["vehicle/pose"], dtype=np.int64).reshape(-1, ROW_WIDTH)
    order = np.argsort(unsorted[:, STAMP], kind="stable")  # probe_rows sorts the same way
    positions_m = np.asarray(raw.probe["positions_m"], dtype=np.float64).reshape(-1, 3)[order]
    found, received_ns = raw.receipts["vehicle/pose"].lookup(rows[:, STAMP])
    if len(rows) == 0:
        return
    t0_ns = rows[0, STAMP]
    for axis, name in enumerate("xyz"):
        line = axes.plot(
            (rows[:, STAMP] - t0_ns) * 1e-9,
            positions_m[:, axis],
            linewidth=2.5,
            alpha=0.5,
            label=f"vehicle {name} (sim, at publish)",
        )[0]
        axes.plot(
            (received_ns[found] - t0_ns) * 1e-9,
            positions_m[found, axis],
            linestyle="--",
            color=line.get_color(),
            linewidth=1.0,
            label=f"avatar {name} ({receiver}, at receipt)",
        )
    lag_ms = float(np.median(received_ns[found] - rows[found, STAMP])) * 1e-6 if found.any() else float("nan")
    axes.set_title(
        f"Vehicle vs avatar position (the seed's comparison: ~500 ms lag; here p50 {lag_ms:.2f} ms)"
    )
    axes.set_xlabel("time, s")
    axes.set_ylabel("position, world ENU, m")
    axes.legend(fontsize=8, ncol=3)
