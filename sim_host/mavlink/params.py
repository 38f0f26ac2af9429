"""The PX4 parameters sim-host --mavlink answers for (PARAM_REQUEST_LIST / READ / SET), each read
from and written to the sim's SafetyConfig."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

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


PARAMETERS: tuple[Parameter, ...] = (
    Parameter(
        "MIS_TAKEOFF_ALT", False, 0.2, 10.0,
        lambda c: c.takeoff_altitude_m, lambda c, v: replace(c, takeoff_altitude_m=v),
        "take-off climb, m above where the vehicle rests",
    ),
    Parameter(
        "COM_OF_LOSS_T", False, 0.1, 10.0,
        lambda c: c.setpoint_timeout_s, lambda c, v: replace(c, setpoint_timeout_s=v),
        "offboard setpoints missing this long: hold, s",
    ),
    Parameter(
        "COM_FAIL_ACT_T", False, 0.0, 25.0,
        lambda c: c.hold_before_land_s, lambda c, v: replace(c, hold_before_land_s=v),
        "hold this long before the failsafe's landing, s",
    ),
    Parameter(
        "COM_DISARM_LAND", False, 0.0, 20.0,
        lambda c: c.disarm_after_touchdown_s, lambda c, v: replace(c, disarm_after_touchdown_s=v),
        "disarm this long after touchdown, s",
    ),
    Parameter(
        "COM_DL_LOSS_T", False, 1.0, 300.0, lambda c: c.commander_silence_s, None,
        "a commander silent this long loses command to whoever commands next, s",
    ),
    Parameter(
        "COM_OBL_RC_ACT", True, 0, 7, lambda c: OFFBOARD_LOSS_HOLD, None,
        "after offboard loss: 5, hold (then land after COM_FAIL_ACT_T)",
    ),
    Parameter(
        "GF_MAX_HOR_DIST", False, 0.0, 1e4, _fence_horizontal_m, None,
        "the geofence's horizontal reach from home, m (the sim's fence is a box: sim-host --geofence)",
    ),
    Parameter(
        "GF_MAX_VER_DIST", False, 0.0, 1e4, lambda c: c.geofence_max_enu_m[2], None,
        "the geofence's ceiling above home, m",
    ),
    Parameter(
        "GF_ACTION", True, 0, 5, lambda c: 0, None,
        "0: setpoints outside the fence are refused, so the vehicle never crosses it",
    ),
)  # fmt: skip
BY_NAME = {parameter.name: parameter for parameter in PARAMETERS}
