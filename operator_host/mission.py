"""Missions: a human-written TOML file of timed setpoints, arm commands and mode requests.

File format (times in s from the mission start, positions world ENU in m, angles in rad):

    name = "demo"
    [[step]]
    at_s = 0.0
    mode = "arm"                      # one of arm, takeoff, land, hold, resume, disarm
    [[step]]
    at_s = 3.0
    setpoint = { position_enu_m = [1.0, 0.5, 1.5], yaw_rad = 0.5 }   # velocity_enu_mps optional
    arm = { joint_positions_rad = [0.5, 0.3, 0.5], gripper_closed = false }
    [[step]]
    at_s = 20.0
    end = true                        # the mission is over at this time

A setpoint or arm command holds until the next one; the operator streams the current one at a
fixed rate; a land or disarm step stops the setpoint stream. A mission without an end step ends
1 s after its last step.
Pure: parsing and timeline lookup, no I/O except reading the file in load_mission.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from schemas import ArmCommand, ModeCommand, Setpoint
from schemas.fields import FieldError, check_struct
from schemas.runtime import parse_toml, read_file

_STEP_KEYS = {"at_s", "mode", "setpoint", "arm", "end"}
_STOP_STREAMING = ("land", "disarm")


class MissionError(ValueError):
    """A mission file that cannot be flown; the message names the step and the field."""


@dataclass(frozen=True, slots=True)
class Step:
    at_s: float
    mode: ModeCommand | None = None
    setpoint: Setpoint | None = None
    arm: ArmCommand | None = None


@dataclass(frozen=True, slots=True)
class Mission:
    name: str
    steps: tuple[Step, ...]
    duration_s: float

    def setpoint_at(self, t_s: float) -> Setpoint | None:
        """The setpoint to stream at t_s; none after a land or disarm request until a new one."""
        current = None
        for step in self.steps:
            if step.at_s > t_s:
                break
            if step.mode is not None and step.mode.request in _STOP_STREAMING:
                current = None
            current = step.setpoint or current
        return current

    def arm_at(self, t_s: float) -> ArmCommand | None:
        current = None
        for step in self.steps:
            if step.at_s > t_s:
                break
            current = step.arm or current
        return current

    def modes_between(self, after_s: float, until_s: float) -> list[ModeCommand]:
        """Mode requests due in (after_s, until_s]; the first call uses after_s = -inf."""
        return [s.mode for s in self.steps if s.mode is not None and after_s < s.at_s <= until_s]

    def setpoints(self) -> list[Setpoint]:
        return [step.setpoint for step in self.steps if step.setpoint is not None]


def _parse_message(cls: type, raw: object, where: str) -> object:
    if isinstance(raw, dict) and cls is Setpoint:
        raw = {"velocity_enu_mps": [0.0, 0.0, 0.0], "yaw_rad": 0.0, **raw}
    try:
        return check_struct(cls, raw, "")
    except FieldError as error:
        raise MissionError(f"{where}: {error.path}: {error.reason}") from None


def parse_mission(text: str, source: str = "<mission>") -> Mission:
    document = parse_toml(text, source, MissionError)
    raw_steps = document.get("step", [])
    if not isinstance(raw_steps, list) or not raw_steps:
        raise MissionError(f"{source}: no [[step]] entries")
    steps: list[Step] = []
    end_s: float | None = None
    previous_s = -math.inf
    for index, raw in enumerate(raw_steps):
        where = f"{source}: step {index + 1}"
        unknown = set(raw) - _STEP_KEYS
        if unknown:
            raise MissionError(f"{where}: unknown field(s) {sorted(unknown)}, known: {sorted(_STEP_KEYS)}")
        at_s = raw.get("at_s")
        if isinstance(at_s, bool) or not isinstance(at_s, int | float) or not math.isfinite(at_s) or at_s < 0:
            raise MissionError(f"{where}: at_s must be a non-negative number of seconds")
        if at_s < previous_s:
            raise MissionError(f"{where}: at_s {at_s} is earlier than the step before ({previous_s})")
        previous_s = float(at_s)
        if raw.get("end", False):
            end_s = float(at_s)
            break
        mode = _parse_message(ModeCommand, {"request": raw["mode"]}, where) if "mode" in raw else None
        setpoint = _parse_message(Setpoint, raw["setpoint"], where) if "setpoint" in raw else None
        arm = _parse_message(ArmCommand, raw["arm"], where) if "arm" in raw else None
        assert mode is None or isinstance(mode, ModeCommand)
        assert setpoint is None or isinstance(setpoint, Setpoint)
        assert arm is None or isinstance(arm, ArmCommand)
        steps.append(Step(float(at_s), mode, setpoint, arm))
    duration_s = end_s if end_s is not None else steps[-1].at_s + 1.0
    name = document.get("name", Path(source).stem)
    return Mission(str(name), tuple(steps), duration_s)


def load_mission(path: Path) -> Mission:
    return parse_mission(read_file(path, "mission", MissionError), str(path))
