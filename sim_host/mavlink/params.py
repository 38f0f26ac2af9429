"""The PX4 parameters sim-host --mavlink answers for (PARAM_REQUEST_LIST / READ / SET), each read
from and written to the sim's SafetyConfig."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from sim_host.safety import SafetyConfig

# PX4's COM_OBL_RC_ACT values: what follows the loss of offboard setpoints. The sim holds, then lands
# COM_FAIL_ACT_T later (sim_host/safety.py): "Hold mode".
OFFBOARD_LOSS_HOLD = 5


@dataclass(frozen=True, slots=True)
class Parameter:
    """One PX4 parameter the sim answers for: its type (MAV_PARAM_TYPE), range, and how it reads and
    sets the sim's SafetyConfig (None: read only, set with sim-host's flags)."""

    name: str
    integer: bool
    low: float
    high: float
    read: Callable[[SafetyConfig], float]
    write: Callable[[SafetyConfig, float], SafetyConfig] | None
    meaning: str

    def refusal(self, value: float) -> str | None:
        """Why `value` cannot be set, or None."""
        if self.write is None:
            return f"{self.name} is read only here (set it with sim-host's flags)"
        if not math.isfinite(value) or not self.low <= value <= self.high:
            return f"{self.name} = {value}: outside {self.low}..{self.high}"
        if self.integer and value != int(value):
            return f"{self.name} = {value}: an integer"
        return None


def _fence_horizontal_m(config: SafetyConfig) -> float:
    """The largest circle about home inside the geofence's box (PX4's fence is a circle)."""
    low, high = config.geofence_min_enu_m, config.geofence_max_enu_m
    return min(-low[0], high[0], -low[1], high[1])


def _setting(name: str, low: float, high: float, field_name: str, meaning: str) -> Parameter:
    """A parameter that reads and sets the SafetyConfig field `field_name` (a float)."""

    def read(config: SafetyConfig) -> float:
        value: float = getattr(config, field_name)
        return value

    def write(config: SafetyConfig, value: float) -> SafetyConfig:
        changes: dict[str, Any] = {field_name: value}
        return replace(config, **changes)

    return Parameter(name, False, low, high, read, write, meaning)


def _reading(name: str, integer: bool, read: Callable[[SafetyConfig], float], meaning: str) -> Parameter:
    """A read-only parameter (what it says is set with sim-host's flags, or fixed)."""
    return Parameter(name, integer, -math.inf, math.inf, read, None, meaning)


PARAMETERS: tuple[Parameter, ...] = (
    _setting("MIS_TAKEOFF_ALT", 0.2, 10.0, "takeoff_altitude_m", "take-off climb, m above where it rests"),
    _setting("COM_OF_LOSS_T", 0.1, 10.0, "setpoint_timeout_s", "offboard setpoints lost this long: hold, s"),
    _setting("COM_FAIL_ACT_T", 0.0, 25.0, "hold_before_land_s", "hold this long, then the failsafe lands, s"),
    _setting("COM_DISARM_LAND", 0.0, 20.0, "disarm_after_touchdown_s", "disarm this long after touchdown, s"),
    _reading(
        "COM_DL_LOSS_T", False, lambda c: c.commander_silence_s,
        "a commander silent this long loses command to whoever commands next, s",
    ),
    _reading("COM_OBL_RC_ACT", True, lambda c: OFFBOARD_LOSS_HOLD, "offboard lost: 5, hold (then land)"),
    _reading(
        "GF_MAX_HOR_DIST", False, _fence_horizontal_m,
        "the geofence's horizontal reach from home, m (the sim's fence is a box: sim-host --geofence)",
    ),
    _reading("GF_MAX_VER_DIST", False, lambda c: c.geofence_max_enu_m[2], "the fence's top above home, m"),
    _reading("GF_ACTION", True, lambda c: 0, "0: setpoints outside the fence are refused"),
)  # fmt: skip
BY_NAME = {parameter.name: parameter for parameter in PARAMETERS}
