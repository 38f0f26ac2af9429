"""The maths of one tick in one compiled call: the geometric law, the motors and the arm's PD.

The parts live and are tested in their own modules (`sim_host/control.py`'s law, `drive.py`'s
allocation and motors, `arm.py`'s PD); this chains them in the order the tick runs them, so the
tick goes from Python to compiled code once between two physics steps instead of three times, with
no Python object built per part (with the physics read in one array too, the tick went from ≈ 93
to ≈ 72 µs). The arithmetic is the parts' own, in the same order, so every flight figure is the same
to the last bit.

What a tick leaves for the next is one array, `memory` (the layout below): the controller's memory,
the thrust it asked for, the arm's moving target and torques, and the motors' tick (`Drive` order:
desired speeds, speeds and thrusts of the n rotors, then the wrench as PyBullet and the controller
take it). A tick returns a new one: the function stays pure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_host.arm import ArmGains
from sim_host.arm import _tick as arm_tick
from sim_host.compiled import kernel
from sim_host.control import MEMORY_SIZE, law
from sim_host.drive import _drive
from sim_host.physics import ARM_ANGLES, ARM_RATES, POSITION, RATES, ROTATION, VELOCITY
from sim_host.rotation import Vec

CONTROLLER = slice(0, MEMORY_SIZE)  # the geometric law's memory (sim_host/control.py)
FRESH = MEMORY_SIZE  # 1.0: the law's memory is unset (its first tick is next)
THRUST_COMMAND = MEMORY_SIZE + 1  # the collective thrust asked for, N (0 with the motors off)
ARM_TARGET = slice(MEMORY_SIZE + 2, MEMORY_SIZE + 5)  # the arm's rate-limited target, rad
ARM_TORQUE = slice(MEMORY_SIZE + 5, MEMORY_SIZE + 8)  # its PD torques, N*m
ARM = slice(ARM_TARGET.start, ARM_TORQUE.stop)  # both, as arm._tick returns them
DRIVEN = MEMORY_SIZE + 8  # where Drive's tick starts
WRENCH = 12  # Drive's tick after the rotors: centre of mass, force, torque about it, torque (FLU)
FORCE_AFTER_ROTORS, TORQUE_FLU_AFTER_ROTORS = 3, 9  # the force's and the FLU torque's place in it


@dataclass(frozen=True, slots=True)
class Layout:
    """Where the motors' part of `memory` lies for a vehicle of n rotors (Layout.of(n))."""

    size: int
    desired_speeds: slice  # rad/s, the next tick's lead reads them
    speeds: slice  # rad/s, reached
    thrusts: slice  # N
    com: slice  # the centre of mass, world ENU, m
    force: slice  # the rotors' force, world ENU, N
    torque_com: slice  # their torque about the centre of mass, world ENU, N*m
    torque_flu: slice  # their torque about the base origin, body FLU, N*m
    wrench: slice  # com, force and torque_com together, as PhysicsWorld.actuate() takes them

    @classmethod
    def of(cls, rotors: int) -> Layout:
        starts = [DRIVEN + i * rotors for i in range(3)] + [DRIVEN + 3 * rotors + 3 * i for i in range(4)]
        ends = [start + rotors for start in starts[:3]] + [start + 3 for start in starts[3:]]
        desired, speeds, thrusts, com, force, torque_com, torque_flu = (
            slice(start, end) for start, end in zip(starts, ends, strict=True)
        )
        wrench = slice(com.start, torque_com.stop)
        return cls(ends[-1], desired, speeds, thrusts, com, force, torque_com, torque_flu, wrench)

    def initial(self, arm_target_rad: Vec) -> Vec:
        """A vehicle at rest: the law's memory unset, the motors still, the arm at `arm_target_rad`."""
        memory = np.zeros(self.size)
        memory[FRESH] = 1.0
        memory[ARM_TARGET] = arm_target_rad
        return memory


def arm_constants(gains: ArmGains) -> Vec:
    """The arm's gains in one array, as flight_maths() reads them."""
    return np.concatenate(
        ([gains.max_rate_rad_s], gains.stiffness_nm_per_rad, gains.damping_nms_per_rad, gains.max_torque_nm)
    )


@kernel
def flight_maths(
    memory: Vec,
    readings: Vec,
    target: Vec,
    yaw_rad: float,
    wrench: Vec,
    motors_on: bool,
    law_on: bool,
    arm_goal_rad: Vec,
    law_constants: Vec,
    inverse: Vec,
    allocation_matrix: Vec,
    rotor: Vec,
    com_offset_m: Vec,
    arm: Vec,
    dt_s: float,
) -> Vec:
    """The next memory after `memory`. `readings`: PhysicsWorld.readings(), the base's state and the
    arm's joints; `target`: position, velocity, acceleration (sim_host/control.py target_array);
    `wrench`: [thrust, torque] from a controller other than the geometric law, read unless `law_on`
    (then the law makes it here, with `law_constants`); `inverse` .. `com_offset_m`: the Drive's;
    `arm`: arm_constants()."""
    out = memory.copy()
    rotors = (len(memory) - DRIVEN - WRENCH) // 3
    wrench_at = DRIVEN + 3 * rotors
    applied = memory[
        wrench_at + FORCE_AFTER_ROTORS : wrench_at + FORCE_AFTER_ROTORS + 3
    ]  # last tick's, world
    applied_torque = memory[wrench_at + TORQUE_FLU_AFTER_ROTORS : wrench_at + TORQUE_FLU_AFTER_ROTORS + 3]
    position, velocity, omega = readings[POSITION], readings[VELOCITY], readings[RATES]
    rotation, angles, rates = readings[ROTATION].reshape(3, 3), readings[ARM_ANGLES], readings[ARM_RATES]
    thrust_n, torque_flu_nm = wrench[0], wrench[1:4]
    if not motors_on:
        thrust_n, torque_flu_nm = 0.0, np.zeros(3)
        out[CONTROLLER] = 0.0
        out[FRESH] = 1.0
    elif law_on:
        fresh = memory[FRESH] != 0.0
        packed = law(
            position, velocity, rotation, omega, target, yaw_rad, memory[CONTROLLER], fresh, applied,
            applied_torque, law_constants, dt_s,
        )  # fmt: skip
        thrust_n, torque_flu_nm = packed[0], packed[1:4]
        out[CONTROLLER] = packed[4:]
        out[FRESH] = 0.0
    out[THRUST_COMMAND] = thrust_n
    out[DRIVEN:] = _drive(
        motors_on, thrust_n, torque_flu_nm, inverse, allocation_matrix, rotor,
        memory[DRIVEN : DRIVEN + rotors], memory[DRIVEN + rotors : DRIVEN + 2 * rotors],
        position, rotation, com_offset_m,
    )  # fmt: skip
    out[ARM] = arm_tick(
        angles, rates, memory[ARM_TARGET], arm_goal_rad, arm[0], arm[1:4],
        arm[4:7], arm[7:10], dt_s,
    )  # fmt: skip
    return out
