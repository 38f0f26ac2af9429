"""Frame conversions for teleoperation: WebXR's y-up tracking frame → world ENU z-up, and headings.

Tracking frame (WebXR local-floor): x right, y up, z towards the pilot (forward is -z).
World: ENU, x east, y north, z up. The pilot faces `pilot_heading_rad` in the world (0 = east,
counter-clockwise positive), so pushing the controller forward moves the vehicle that way.
Quaternions are [x, y, z, w]. Pure.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


def wrap_angle(angle_rad: float) -> float:
    """The same angle in [-π, π)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def yaw_of(q_xyzw: tuple[float, ...]) -> float:
    """The heading (rad, about world z, 0 = east) of an orientation in the world frame."""
    x, y, z, w = q_xyzw
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def tracking_to_enu(pilot_heading_rad: float = 0.0) -> Array:
    """The rotation matrix taking tracking-frame vectors to world ENU."""
    c, s = math.cos(pilot_heading_rad), math.sin(pilot_heading_rad)
    forward = np.array([c, s, 0.0])
    left = np.array([-s, c, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    # Columns: where the tracking x (right), y (up) and z (back) axes point in the world.
    return np.column_stack([-left, up, -forward])


def quaternion_matrix(q_xyzw: tuple[float, ...]) -> Array:
    x, y, z, w = q_xyzw
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def heading_and_elevation(q_xyzw: tuple[float, ...], to_enu: Array) -> tuple[float, float]:
    """Where the controller points in the world: heading (about z, 0 = east) and elevation, rad.

    The controller points along its own -z (as WebXR's target ray does)."""
    pointing = to_enu @ (quaternion_matrix(q_xyzw) @ np.array([0.0, 0.0, -1.0]))
    heading = math.atan2(float(pointing[1]), float(pointing[0]))
    elevation = math.asin(max(-1.0, min(1.0, float(pointing[2]))))
    return heading, elevation


def yaw_quaternion_tracking(angle_rad: float) -> tuple[float, float, float, float]:
    """A rotation about the tracking frame's up (y) axis, [x, y, z, w]: test and source helper."""
    return (0.0, math.sin(angle_rad / 2.0), 0.0, math.cos(angle_rad / 2.0))
