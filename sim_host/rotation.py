"""Rotation helpers on numpy arrays; quaternions are [x, y, z, w] throughout."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]


def matrix_from_quaternion(q_xyzw: Vec) -> Vec:
    """The 3x3 rotation matrix of a unit quaternion [x, y, z, w]."""
    x, y, z, w = q_xyzw
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def yaw_matrix(yaw_rad: float) -> Vec:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(q_xyzw: Vec) -> float:
    """Heading about world z of the body x axis, rad."""
    x, y, z, w = q_xyzw
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def vee(skew: Vec) -> Vec:
    """The vector of a skew-symmetric matrix (inverse of the hat map)."""
    return np.array([skew[2, 1], skew[0, 2], skew[1, 0]])


def cross(a: Vec, b: Vec) -> Vec:
    """a x b for 3-vectors; numpy's general np.cross costs ~40 us a call, this ~1 us."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def norm(v: Vec) -> float:
    return float(np.sqrt(v @ v))
