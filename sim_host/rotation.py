"""Rotation helpers on numpy arrays; quaternions are [x, y, z, w] throughout.

Compiled kernels (sim_host.compiled): callable from Python and from the other kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim_host.compiled import kernel

Vec = NDArray[np.float64]


@kernel
def matrix_from_quaternion(q_xyzw: Vec) -> Vec:
    """The 3x3 rotation matrix of a unit quaternion [x, y, z, w]."""
    x, y, z, w = q_xyzw[0], q_xyzw[1], q_xyzw[2], q_xyzw[3]
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@kernel
def quaternion_product(a: Vec, b: Vec) -> Vec:
    """a ⊗ b, both [x, y, z, w]: the rotation b, then a."""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


@kernel
def yaw_of(q_xyzw: Vec) -> float:
    """Heading about world z of the body x axis, rad."""
    x, y, z, w = q_xyzw[0], q_xyzw[1], q_xyzw[2], q_xyzw[3]
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@kernel
def vee(skew: Vec) -> Vec:
    """The vector of a skew-symmetric matrix (inverse of the hat map)."""
    return np.array([skew[2, 1], skew[0, 2], skew[1, 0]])


@kernel
def cross(a: Vec, b: Vec) -> Vec:
    """a x b for 3-vectors (numpy's general np.cross costs ~40 us a call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@kernel
def norm(v: Vec) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
