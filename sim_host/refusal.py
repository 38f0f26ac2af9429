"""Why the sim refuses a valid command, in the protocol's words (schemas/README.md, Validation).

A refusal names the field at fault when one is (a position outside the geofence, a stale stamp),
and none when the vehicle's mode is (a setpoint while disarmed). Its text names the key:
    cmd/setpoint: field 'position_enu_m': refused: [0.0, 0.0, 40.0] m is outside the geofence ...
    cmd/setpoint: refused: vehicle is disarmed
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Refusal:
    reason: str
    field: str = ""  # the field at fault, e.g. 'position_enu_m' or 'header.stamp_ns'; '' for the mode

    def text(self, key: str) -> str:
        """The reason as vehicle/status's last_rejection carries it: key, field, 'refused:', why."""
        where = f" field '{self.field}':" if self.field else ""
        return f"{key}:{where} refused: {self.reason}"
