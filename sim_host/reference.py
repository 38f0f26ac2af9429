"""The controller's reference from the setpoint stream: acceleration feed-forward and extrapolation. Pure.

A setpoint carries a position and a velocity (cmd/setpoint has no acceleration). Flown as is, a
moving setpoint is a staircase, held for a whole period while its velocity says it moves on, and
with no acceleration to turn on a curve the vehicle follows it only through its position error:
on the operator's 50 Hz stream that is most of its lag. So, as PX4 flies a trajectory setpoint
(position, velocity and acceleration, each the feed-forward of the one before):

- the acceleration is derived from successive setpoints' velocities, unless the setpoint carries
  one of its own; a velocity that changes faster than `max_acceleration_mps2` is a step, not a
  trajectory, and gets none; after a gap in the stream the derivation starts afresh;
- between setpoints the reference moves on with the setpoint's velocity, its acceleration ramping
  over one stream period from the one flown when it arrived (the vehicle tilts to accelerate, and
  follows a ramp much better than a step), for at most `horizon_s`; past it the reference rests
  there: a stream that stalls is a trajectory that stopped.

A stream of setpoints with zero velocity (hovers, steps, waypoints) is flown exactly as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_host.control import Target
from sim_host.rotation import Vec


@dataclass(frozen=True, slots=True)
class ReferenceConfig:
    max_acceleration_mps2: float = 5.0  # a velocity changing faster is a step: no feed-forward
    max_gap_s: float = 0.15  # setpoints further apart than this start the derivation afresh
    horizon_s: float = 0.1  # how long past its setpoint the reference moves on


@dataclass(frozen=True, slots=True)
class Stream:
    """What the reference remembers of the setpoints: the last one's velocity and arrival, and how
    its acceleration ramps in (from the one flown when it arrived, at `jerk`, for `ramp_s`)."""

    velocity_enu_mps: Vec | None = None
    at_s: float = -math.inf
    ramp_from_enu_mps2: Vec = field(default_factory=lambda: np.zeros(3))
    jerk_enu_mps3: Vec = field(default_factory=lambda: np.zeros(3))
    ramp_s: float = 0.0
    still: bool = True  # no velocity, no acceleration and none to ramp from: nothing to move on


def with_acceleration(
    target: Target, now_s: float, stream: Stream, flown_enu_mps2: Vec, config: ReferenceConfig
) -> tuple[Target, Stream]:
    """The setpoint `target` arriving at `now_s` while the vehicle flies `flown_enu_mps2` of
    acceleration feed-forward: the setpoint with its acceleration, and what to remember."""
    velocity = np.asarray(target.velocity_enu_mps, dtype=float)
    elapsed_s = now_s - stream.at_s
    fresh = stream.velocity_enu_mps is None or not 0.0 < elapsed_s <= config.max_gap_s
    if _moving(target.acceleration_enu_mps2):  # the sender gave its own: it knows best
        acceleration = target.acceleration_enu_mps2
    elif fresh or stream.velocity_enu_mps is None:
        acceleration = np.zeros(3)
    else:
        acceleration = _derived_mps2(velocity - stream.velocity_enu_mps, elapsed_s, config)
    ramp_s = 0.0 if fresh else min(elapsed_s, config.horizon_s)
    jerk = (acceleration - flown_enu_mps2) / ramp_s if ramp_s > 0.0 else np.zeros(3)
    still = not (_moving(velocity) or _moving(acceleration) or _moving(flown_enu_mps2))
    following = Stream(velocity, now_s, flown_enu_mps2, jerk, ramp_s, still)
    return Target(target.position_enu_m, velocity, target.yaw_rad, acceleration), following


def _moving(vector: Vec) -> bool:
    """Whether any component is nonzero (numpy's any() on a 3-vector costs ten times as much)."""
    return any(vector.tolist())


def _derived_mps2(change_mps: Vec, elapsed_s: float, config: ReferenceConfig) -> Vec:
    """The acceleration of a velocity change over `elapsed_s`; none for a step."""
    derived: Vec = change_mps / elapsed_s
    return derived if float(derived @ derived) <= config.max_acceleration_mps2**2 else np.zeros(3)


def acceleration_at(target: Target, since_s: float, stream: Stream, config: ReferenceConfig) -> Vec:
    """The acceleration feed-forward `since_s` after the setpoint `target` arrived."""
    if since_s >= config.horizon_s:
        return np.zeros(3)
    if since_s >= stream.ramp_s:
        return target.acceleration_enu_mps2
    ramped: Vec = stream.ramp_from_enu_mps2 + stream.jerk_enu_mps3 * max(since_s, 0.0)
    return ramped


def extrapolated(
    target: Target, since_s: float, stream: Stream, config: ReferenceConfig, low: Vec, high: Vec
) -> Target:
    """The reference `since_s` after the setpoint `target` arrived (`stream` is what its arrival
    left), within the box low..high."""
    if stream.still:
        return target  # as it is, and as cheaply: this runs every tick
    ahead_s = min(max(since_s, 0.0), config.horizon_s)
    position, velocity = _moved_on(target, ahead_s, stream)
    position = np.minimum(np.maximum(position, low), high)
    if since_s >= config.horizon_s:
        return Target(position, np.zeros(3), target.yaw_rad)
    return Target(position, velocity, target.yaw_rad, acceleration_at(target, ahead_s, stream, config))


def _moved_on(target: Target, t_s: float, stream: Stream) -> tuple[Vec, Vec]:
    """Position and velocity t_s on: the acceleration ramps in over the ramp time, then holds."""
    start, jerk = stream.ramp_from_enu_mps2, stream.jerk_enu_mps3
    ramping_s = min(t_s, stream.ramp_s)
    velocity = target.velocity_enu_mps
    position = target.position_enu_m + ramping_s * (
        velocity + ramping_s * (start / 2.0 + jerk * (ramping_s / 6.0))
    )
    velocity = velocity + ramping_s * (start + jerk * (ramping_s / 2.0))
    after_s = t_s - ramping_s
    if after_s <= 0.0:
        return position, velocity
    end = target.acceleration_enu_mps2
    return position + after_s * (velocity + end * (after_s / 2.0)), velocity + end * after_s
