"""What a PX4 vehicle says about itself on MAVLink: its ids and its custom modes (what MAVSDK and
QGroundControl read of them: the project's reference notes on MAVLink). Pure constants and maps;
sim-host --mavlink shows its modes with them and px4-bridge reads a PX4 vehicle's.

PX4's custom_mode is main_mode << 16 | sub_mode << 24; the sim's flight modes
(sim_host/safety.py) are shown as the PX4 mode that does the same: the take-off as AUTO.TAKEOFF,
flying on the setpoint stream as OFFBOARD, every other flying (after the take-off, a hold, the
link-loss hold) as AUTO.LOITER (MAVSDK's "Hold"), a landing as AUTO.LAND.
"""

from __future__ import annotations

SYSTEM_ID = 1
COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1

MAIN_AUTO, MAIN_OFFBOARD = 4, 6  # of PX4's main modes (1 MANUAL .. 7 STABILIZED), the two the sim flies
SUB_TAKEOFF, SUB_LOITER, SUB_LAND = 2, 3, 6  # AUTO's sub modes the sim flies


def custom_mode(main: int, sub: int = 0) -> int:
    return main << 16 | sub << 24


OFFBOARD = custom_mode(MAIN_OFFBOARD)
TAKEOFF = custom_mode(MAIN_AUTO, SUB_TAKEOFF)
LOITER = custom_mode(MAIN_AUTO, SUB_LOITER)
LAND = custom_mode(MAIN_AUTO, SUB_LAND)
MODE_NAMES = {OFFBOARD: "OFFBOARD", TAKEOFF: "AUTO.TAKEOFF", LOITER: "AUTO.LOITER", LAND: "AUTO.LAND"}


def shown_mode(mode: str, offboard: bool) -> int:
    """The PX4 custom_mode a sim flight mode is shown as."""
    if mode == "takeoff":
        return TAKEOFF
    if mode == "landing":
        return LAND
    if mode == "flying" and offboard:
        return OFFBOARD
    return LOITER


def mode_name(main: int, sub: int) -> str:
    known = MODE_NAMES.get(custom_mode(main, sub if main == MAIN_AUTO else 0))
    return known or f"main mode {main}, sub mode {sub}"
