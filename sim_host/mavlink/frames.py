"""ENU (the Zenoh world, FLU body) ↔ NED (MAVLink's local frame, FRD body), and local ↔ geodetic.

MAVLink's local origin is the world's origin (on the ground, under the vehicle's start), so
north = y_enu, east = x_enu, down = -z_enu, and the base origin resting on its legs is a few tenths
of a metre below zero down. Yaw: NED's is clockwise from north, ENU's anticlockwise from east.
Latitude and longitude are the flat-earth (equirectangular) map about the home position, which
is the world's origin: exact enough over a yard, as PX4's own local projection is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Triple = tuple[float, float, float]
Quadruple = tuple[float, float, float, float]

EARTH_RADIUS_M = 6_378_137.0  # WGS-84 equatorial radius
HALF_SQRT2 = math.sqrt(0.5)


def ned_of_enu(vector: Triple) -> Triple:
    """A position or velocity, world ENU → local NED (the same map both ways)."""
    east, north, up = vector
    return north, east, -up


def enu_of_ned(vector: Triple) -> Triple:
    north, east, down = vector
    return east, north, -down


def yaw_ned_of_enu(yaw_enu_rad: float) -> float:
    """Heading: ENU (0 east, anticlockwise) → NED (0 north, clockwise), wrapped to (-π, π]."""
    return wrap_angle(math.pi / 2 - yaw_enu_rad)


def yaw_enu_of_ned(yaw_ned_rad: float) -> float:
    return wrap_angle(math.pi / 2 - yaw_ned_rad)


def wrap_angle(angle_rad: float) -> float:
    wrapped = math.remainder(angle_rad, 2 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def frd_of_flu(rates: Triple) -> Triple:
    """Body rates (or any body vector), FLU → FRD."""
    p, q, r = rates
    return p, -q, -r


def _product(a: Quadruple, b: Quadruple) -> Quadruple:
    """a ⊗ b, both [w, x, y, z]."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


NED_FROM_ENU: Quadruple = (0.0, HALF_SQRT2, HALF_SQRT2, 0.0)  # [w, x, y, z]
FLU_FROM_FRD: Quadruple = (0.0, 1.0, 0.0, 0.0)


def quaternion_ned_frd(q_enu_flu_xyzw: Quadruple) -> Quadruple:
    """The attitude body FLU → world ENU ([x, y, z, w], as vehicle/pose carries it) as MAVLink's
    body FRD → local NED, [w, x, y, z] (ATTITUDE_QUATERNION's q1..q4)."""
    x, y, z, w = q_enu_flu_xyzw
    return _product(_product(NED_FROM_ENU, (w, x, y, z)), FLU_FROM_FRD)


def quaternion_enu_flu(q_ned_frd_wxyz: Quadruple) -> Quadruple:
    """quaternion_ned_frd()'s inverse: MAVLink's body FRD → local NED [w, x, y, z] as the world's
    body FLU → ENU [x, y, z, w]. (Both fixed rotations are half turns: each is its own inverse.)"""
    w, x, y, z = _product(_product(NED_FROM_ENU, q_ned_frd_wxyz), FLU_FROM_FRD)
    if w < 0:  # the same rotation; a non-negative w, as the sim's own quaternions come
        w, x, y, z = -w, -x, -y, -z
    return x, y, z, w


def euler_of(q_wxyz: Quadruple) -> Triple:
    """Roll, pitch, yaw (rad, Z-Y-X Tait-Bryan) of a body → world quaternion [w, x, y, z]."""
    w, x, y, z = q_wxyz
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


@dataclass(frozen=True, slots=True)
class Home:
    """Where the world's origin is on the earth: latitude and longitude (deg), altitude AMSL (m)."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float

    def geodetic(self, north_east_down_m: Triple) -> Triple:
        """Latitude, longitude (deg) and altitude AMSL (m) of a local NED position."""
        north, east, down = north_east_down_m
        latitude = self.latitude_deg + math.degrees(north / EARTH_RADIUS_M)
        scale = EARTH_RADIUS_M * math.cos(math.radians(self.latitude_deg))
        return latitude, self.longitude_deg + math.degrees(east / scale), self.altitude_m - down


def parse_home(text: str) -> Home:
    """'LAT,LON,ALT' (deg, deg, m AMSL) → Home; ValueError naming what is wrong."""
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"'{text}': expected LAT,LON,ALT (degrees, degrees, metres above sea level)")
    latitude, longitude, altitude = (float(part) for part in parts)
    if not all(math.isfinite(v) for v in (latitude, longitude, altitude)):
        raise ValueError(f"'{text}': every value must be finite")
    if not (-89.0 <= latitude <= 89.0 and -180.0 <= longitude <= 180.0 and -500.0 <= altitude <= 9000.0):
        raise ValueError(f"'{text}': latitude within ±89°, longitude ±180°, altitude -500..9000 m")
    return Home(latitude, longitude, altitude)
