"""The controller's reference from the setpoint stream: acceleration feed-forward and extrapolation. Pure.

A setpoint carries a position and a velocity (cmd/setpoint has no acceleration). Flown as is, a
moving setpoint is a staircase: held for a whole period while its velocity says it moves on, and
with no acceleration to turn on a curve the vehicle only follows it through its position error.
So, as PX4 treats a trajectory setpoint (position, velocity and acceleration, each a feed-forward
of the one before):

- the acceleration is derived from successive setpoints' velocities (low-pass filtered; a velocity
  that changes faster than `max_acceleration_mps2` is a step, not a trajectory, and gets none; after
  a gap in the stream it starts afresh), unless the setpoint carries one itself;
- between setpoints the reference moves on with that velocity and acceleration, for at most
  `horizon_s`; past it, it rests there (a stream that stalls is a trajectory that stopped).

A setpoint with zero velocity (a hover, a step) is flown exactly as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from sim_host.control import Target
from sim_host.rotation import Vec


@dataclass(frozen=True, slots=True)
class ReferenceConfig:
    max_acceleration_mps2: float = 5.0  # a velocity changing faster is a step: no feed-forward
    filter_s: float = 0.02  # time constant of the derived acceleration's low-pass
    max_gap_s: float = 0.15  # setpoints further apart than this start the derivation afresh
    horizon_s: float = 0.1  # how long past its setpoint the reference moves on


@dataclass(frozen=True, slots=True)
class Stream:
    """What the derivation remembers of the setpoints before."""

    velocity_enu_mps: Vec | None = None
    at_s: float = -math.inf
    acceleration_enu_mps2: Vec = field(default_factory=lambda: np.zeros(3))


def with_acceleration(
    target: Target, now_s: float, stream: Stream, config: ReferenceConfig
) -> tuple[Target, Stream]:
    """The setpoint `target` that arrived at `now_s`, with its acceleration feed-forward."""
    velocity = np.asarray(target.velocity_enu_mps, dtype=float)
    elapsed_s = now_s - stream.at_s
    if stream.velocity_enu_mps is None or not 0.0 < elapsed_s <= config.max_gap_s:
        return target, Stream(velocity.copy(), now_s)
    raw = (velocity - stream.velocity_enu_mps) / elapsed_s
    if float(np.linalg.norm(raw)) > config.max_acceleration_mps2:
        raw = np.zeros(3)
    blend = elapsed_s / (config.filter_s + elapsed_s)
    filtered = stream.acceleration_enu_mps2 + blend * (raw - stream.acceleration_enu_mps2)
    following = Stream(velocity.copy(), now_s, filtered)
    if np.any(target.acceleration_enu_mps2):  # the sender gave its own: it knows best
        return target, following
    return replace(target, acceleration_enu_mps2=filtered), following


def extrapolated(target: Target, since_s: float, config: ReferenceConfig, low: Vec, high: Vec) -> Target:
    """Where the reference is `since_s` after its setpoint arrived, within the box low..high."""
    ahead_s = min(max(since_s, 0.0), config.horizon_s)
    acceleration = target.acceleration_enu_mps2
    position = target.position_enu_m + target.velocity_enu_mps * ahead_s + 0.5 * acceleration * ahead_s**2
    position = np.minimum(np.maximum(position, low), high)
    if since_s >= config.horizon_s:
        return Target(position, np.zeros(3), target.yaw_rad)
    return Target(position, target.velocity_enu_mps + acceleration * ahead_s, target.yaw_rad, acceleration)
