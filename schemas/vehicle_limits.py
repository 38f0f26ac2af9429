"""What the vehicle takes, as its operator and its avatar must know it: its joints' names, and the
one definition of the sim's default geofence and speed limit (SafetyConfig's defaults, sim-host
--geofence) and of the arm's joint ranges (its URDF, sim_host/model; a test checks they agree).
sim_host's safety rules and operator_host's setpoint shaping read them from here, so neither
package imports the other.

The wire's own bounds (what a message may hold at all) are in messages.py.
"""

from __future__ import annotations

Triple = tuple[float, float, float]

# The arm's joints and the gripper's fingers by their URDF names, in the order arm/joints and cmd/arm
# carry them.
ARM_JOINTS = ("arm_yaw", "arm_pitch", "wrist")
FINGER_JOINTS = ("finger_left", "finger_right")

# Setpoints outside this box, world ENU, m, or faster than this are refused by the sim.
GEOFENCE_MIN_ENU_M: Triple = (-50.0, -50.0, 0.0)
GEOFENCE_MAX_ENU_M: Triple = (50.0, 50.0, 30.0)
MAX_SPEED_MPS = 5.0
# Joint targets outside these ranges, rad, are refused (the URDF's limits; arm_yaw turns freely).
ARM_PITCH_RANGE_RAD = (-0.785, 0.785)
WRIST_RANGE_RAD = (-1.05, 2.09)
