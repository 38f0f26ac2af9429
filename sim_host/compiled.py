"""Compiled kernels for the per-tick math: numba, typed for mypy, cached next to the sources.

The control law, the allocation and the rotor model run at the physics rate (1 kHz); as numpy
expressions on 3-vectors each operation costs about a microsecond of interpreter overhead, so their
numeric cores are compiled once (on first use, then read from numba's on-disk cache). The
functions stay pure and are written as the maths reads; mypy sees the undecorated signatures.
Small 3-vector helpers are here too, for use inside kernels (numba's matrix product needs SciPy).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar, cast

import numba
import numpy as np

if TYPE_CHECKING:
    from sim_host.rotation import Vec

F = TypeVar("F", bound=Callable[..., object])


def kernel(function: F) -> F:
    """Compile `function` with numba in nopython mode; IEEE maths (no fastmath), so every figure is
    reproducible run to run."""
    return cast(F, numba.njit(cache=True, nogil=True)(function))


@kernel
def matvec3(m: Vec, v: Vec) -> Vec:
    out = np.empty(3)
    for i in range(3):
        out[i] = m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2]
    return out


@kernel
def tmatvec3(m: Vec, v: Vec) -> Vec:
    """m.T @ v"""
    out = np.empty(3)
    for i in range(3):
        out[i] = m[0, i] * v[0] + m[1, i] * v[1] + m[2, i] * v[2]
    return out


@kernel
def tmatmul3(a: Vec, b: Vec) -> Vec:
    """a.T @ b"""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]
    return out


@kernel
def clip(v: Vec, low: Vec | float, high: Vec | float) -> Vec:
    return np.minimum(np.maximum(v, low), high)


def warm() -> float:
    """Compile (or load from the cache) every kernel the sim ticks with, by flying a core for a
    few ticks; returns the seconds it took. `make setup` and `make test` run it, so the first
    sim-host start does not spend ~15 s compiling."""
    import time

    from sim_host import scenarios

    started = time.perf_counter()
    core, hover = scenarios.airborne(settle_s=0.05)
    scenarios.run(core, 0.05, scenarios.hover_target(hover))
    core.close()
    return time.perf_counter() - started


if __name__ == "__main__":
    print(f"sim_host kernels compiled or loaded in {warm():.1f} s")
