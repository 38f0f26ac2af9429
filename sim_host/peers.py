"""Peers in sim-bench: RotorPy flying our vehicle's 1 m step next to our own simulator, in one run.

RotorPy (the `peers` extra) gets the Typhoon H480 hexarotor from the same facts ours flies: the
rotors (positions, spin, thrust and moment constants, speed limit, motor time constant) from the
Airframe, mass and inertia from the URDF with the arm frozen where it flies, and its SE3Control
the same gains as ours. Its Multirotor is a rigid body integrated with RK45 (scipy's solve_ivp), no
aerodynamics (ours has none either), no contacts, no arm; its motor model has one time constant,
so it gets our spin-up one. Both fly the step for the same sim time at 1 kHz, and both sets of
figures come from scenarios.step_figures. Steps/s are counted over the step alone, in thread CPU
time (so other load on the machine weighs less) and in wall time.
"""

from __future__ import annotations

import contextlib
import time
import unittest.mock
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pybullet
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.trajectories.hover_traj import HoverTraj
from rotorpy.vehicles.multirotor import Multirotor

from sim_host import rotors, scenarios
from sim_host.control import GRAVITY_MPS2, Gains
from sim_host.core import CoreConfig, SimCore
from sim_host.rotation import Vec, matrix_from_quaternion
from sim_host.scenarios import StepFigures
from sim_host.vehicle import ARM_JOINTS, Airframe

OURS = "ours (SimCore)"
ROTORPY = "RotorPy SE3Control"


@dataclass(frozen=True, slots=True)
class RigidBody:
    mass_kg: float
    com_flu_m: Vec  # base link origin → centre of mass, body frame
    inertia_flu_kgm2: Vec  # 3x3, about the centre of mass, body axes


@dataclass(frozen=True, slots=True)
class PeerRun:
    """One simulator's flight of the step: its figures and what the ticks cost."""

    name: str
    ticks: int
    cpu_s: float
    wall_s: float
    figures: StepFigures

    @property
    def steps_per_s_cpu(self) -> float:
        return self.ticks / self.cpu_s

    @property
    def steps_per_s_wall(self) -> float:
        return self.ticks / self.wall_s


def composite(masses_kg: Vec, positions_m: Vec, inertias_kgm2: Vec) -> RigidBody:
    """Links (mass, centre of mass, 3x3 inertia about it, all in one frame) as one rigid body."""
    mass_kg = float(masses_kg.sum())
    com = masses_kg @ positions_m / mass_kg
    offsets = positions_m - com
    # Parallel axes: each link's inertia moved from its own centre of mass to the body's.
    moved = masses_kg[:, None, None] * (
        np.einsum("ij,ij->i", offsets, offsets)[:, None, None] * np.eye(3)
        - np.einsum("ij,ik->ijk", offsets, offsets)
    )
    return RigidBody(mass_kg, com, (inertias_kgm2 + moved).sum(axis=0))


def rigid_body(urdf_path: Path, arm_rad: Vec) -> RigidBody:
    """The vehicle of `urdf_path` with its arm held at `arm_rad`, frozen into one rigid body (read in
    a PyBullet client of its own, the base link at the origin, level, so world axes are body axes)."""
    client = pybullet.connect(pybullet.DIRECT)
    try:
        robot = pybullet.loadURDF(
            str(urdf_path), flags=pybullet.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client
        )
        count = pybullet.getNumJoints(robot, physicsClientId=client)
        index = {pybullet.getJointInfo(robot, i, physicsClientId=client)[1].decode(): i for i in range(count)}
        for name, angle in zip(ARM_JOINTS, arm_rad.tolist(), strict=True):
            pybullet.resetJointState(robot, index[name], angle, 0.0, physicsClientId=client)
        # Each link's centre-of-mass frame: the base's, then every link's (forward kinematics).
        frames = [pybullet.getBasePositionAndOrientation(robot, physicsClientId=client)] + [
            pybullet.getLinkState(robot, i, computeForwardKinematics=True, physicsClientId=client)[:2]
            for i in range(count)
        ]
        masses, positions, inertias = [], [], []
        for link, (position, orientation) in zip(range(-1, count), frames, strict=True):
            info = pybullet.getDynamicsInfo(robot, link, physicsClientId=client)
            rotation = matrix_from_quaternion(np.array(orientation))
            masses.append(info[0])
            positions.append(position)
            inertias.append(rotation @ np.diag(info[2]) @ rotation.T)
    finally:
        pybullet.disconnect(client)
    return composite(np.array(masses), np.array(positions), np.array(inertias))


def quad_params(airframe: Airframe, body: RigidBody, gains: Gains) -> dict[str, Any]:
    """RotorPy's vehicle parameters (see rotorpy/vehicles/hummingbird_params.py) for our airframe."""
    rotor = airframe.rotor
    inertia = body.inertia_flu_kgm2
    positions = airframe.rotor_positions_flu_m() - body.com_flu_m  # RotorPy's are from the centre of mass
    return {
        "mass": body.mass_kg,
        "Ixx": float(inertia[0, 0]),
        "Iyy": float(inertia[1, 1]),
        "Izz": float(inertia[2, 2]),
        "Ixy": float(inertia[0, 1]),
        "Iyz": float(inertia[1, 2]),
        "Ixz": float(inertia[0, 2]),
        "num_rotors": len(airframe.rotors),
        "rotor_pos": {f"r{i + 1}": position for i, position in enumerate(positions)},
        # RotorPy's yaw moment is rotor_directions * k_m * omega**2: our reaction-torque signs.
        "rotor_directions": airframe.yaw_torque_signs().copy(),
        "rI": np.zeros(3),
        "c_Dx": 0.0,
        "c_Dy": 0.0,
        "c_Dz": 0.0,
        "k_eta": rotor.thrust_coefficient_n_per_rad2s2,
        "k_m": rotor.moment_constant_m * rotor.thrust_coefficient_n_per_rad2s2,
        "k_d": 0.0,
        "k_z": 0.0,
        "k_h": 0.0,
        "k_flap": 0.0,
        "tau_m": rotor.time_constant_up_s,
        "rotor_speed_min": 0.0,
        "rotor_speed_max": rotor.max_speed_rad_s,
        "motor_noise_std": 0.0,
        # SE3Control's attitude gains (per unit inertia, as ours); its position gains are attributes.
        "kp_att": gains.attitude_per_s2.copy(),
        "kd_att": gains.rate_per_s.copy(),
    }


def _pseudo_inverse(matrix: Vec) -> Vec:
    inverse: Vec = np.linalg.pinv(matrix).astype(np.float64)
    return inverse


def _pack_state_any_rotors(state: dict[str, Vec]) -> Vec:
    keys = ("x", "v", "q", "w", "wind", "rotor_speeds")
    packed: Vec = np.concatenate([np.asarray(state[key], dtype=float) for key in keys])
    return packed


@contextlib.contextmanager
def _six_rotors() -> Iterator[None]:
    """RotorPy 3.0.0 assumes four rotors in two places: it inverts the 4xN allocation matrix with
    np.linalg.inv (square only) and packs the state into 16 + 4 numbers. While the peer is built and
    flown, the allocation is the Moore-Penrose pseudo-inverse (as our Allocator's; for a square
    matrix it is the inverse) and the state has room for every rotor."""
    with (
        unittest.mock.patch.object(np.linalg, "inv", _pseudo_inverse),
        unittest.mock.patch.object(Multirotor, "_pack_state", staticmethod(_pack_state_any_rotors)),
    ):
        yield


def _timed(name: str, ticks: int, fly: Callable[[], StepFigures]) -> PeerRun:
    cpu_s, wall_s = time.thread_time(), time.perf_counter()
    figures = fly()
    return PeerRun(name, ticks, time.thread_time() - cpu_s, time.perf_counter() - wall_s, figures)


def fly_rotorpy(
    body: RigidBody, config: CoreConfig, hover: Vec, step_m: float, seconds: float = scenarios.STEP_FLIGHT_S
) -> PeerRun:
    """RotorPy's Multirotor and SE3Control, starting at rest at `hover` with the rotors at hover
    speed, stepping `step_m` along x for `seconds` at our physics rate."""
    airframe, dt_s = config.airframe, 1.0 / config.physics_rate_hz
    params = quad_params(airframe, body, config.gains)
    hover_speed = rotors.hover_speed_rad_s(body.mass_kg, GRAVITY_MPS2, airframe)
    start = {
        "x": np.array(hover, dtype=float),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.full(len(airframe.rotors), hover_speed),
    }
    trajectory = HoverTraj(x0=hover + np.array([step_m, 0.0, 0.0]))
    ticks = round(seconds / dt_s)
    with _six_rotors():
        vehicle = Multirotor(params, start, control_abstraction="cmd_motor_speeds", aero=False)
        controller = SE3Control(params)
        controller.kp_pos = config.gains.position_per_s2.copy()
        controller.kd_pos = config.gains.velocity_per_s.copy()

        def fly() -> StepFigures:
            state = start
            x: list[float] = []
            z: list[float] = []
            for tick in range(ticks):
                command = controller.update(tick * dt_s, state, trajectory.update(tick * dt_s))
                state = vehicle.step(state, command, dt_s)
                x.append(float(state["x"][0] - hover[0]))
                z.append(float(state["x"][2] - hover[2]))
            return scenarios.step_figures(x, z, step_m, dt_s)

        return _timed(ROTORPY, ticks, fly)


def fly_ours(core: SimCore, hover: Vec, step_m: float, seconds: float = scenarios.STEP_FLIGHT_S) -> PeerRun:
    """Our SimCore, airborne at `hover`, flying the lateral step of scenarios."""
    ticks = round(seconds / core.dt_s)

    def fly() -> StepFigures:
        x, z = scenarios.fly_lateral_step(core, hover, step_m, seconds)
        return scenarios.step_figures(x, z, step_m, core.dt_s)

    return _timed(OURS, ticks, fly)


def compare(step_m: float = 1.0, seconds: float = scenarios.STEP_FLIGHT_S) -> tuple[PeerRun, PeerRun]:
    """Ours, then RotorPy on the same vehicle (its arm where ours holds it), through the same step."""
    config = CoreConfig()
    core, hover = scenarios.airborne(config)
    try:
        body = rigid_body(config.urdf_path, core.joints().arm_positions_rad)
        ours = fly_ours(core, hover, step_m, seconds)
    finally:
        core.close()
    return ours, fly_rotorpy(body, config, hover, step_m, seconds)


_COLUMNS = ("steps/s CPU", "steps/s wall", "95 % rise s", "overshoot %", "final err mm", "alt dev mm")
_DECIMALS = (0, 0, 3, 2, 2, 2)


def _cells(run: PeerRun) -> tuple[float, ...]:
    f = run.figures
    return (
        run.steps_per_s_cpu,
        run.steps_per_s_wall,
        f.rise_95_s,
        f.overshoot * 100,
        f.steady_state_error_m * 1e3,
        f.altitude_deviation_m * 1e3,
    )


def _ratio(ours: float, peer: float, decimals: int) -> str:
    """ours / peer, where both print as positive numbers (a ratio to a printed 0.00 says nothing)."""
    if round(ours, decimals) <= 0.0 or round(peer, decimals) <= 0.0:
        return "-"
    return f"{ours / peer:.2f}x"


def comparison_lines(ours: PeerRun, peer: PeerRun) -> list[str]:
    """The side-by-side table: one row per simulator, then ours / the peer's, column by column."""
    ratio_name = "ours / RotorPy"
    width = max(len(ours.name), len(peer.name), len(ratio_name))
    header = f"{'':{width}}" + "".join(f"{c:>14}" for c in _COLUMNS)
    rows = [
        f"{run.name:{width}}" + "".join(f"{v:14,.{d}f}" for v, d in zip(_cells(run), _DECIMALS, strict=True))
        for run in (ours, peer)
    ]
    ratios = "".join(
        f"{_ratio(a, b, d):>14}" for a, b, d in zip(_cells(ours), _cells(peer), _DECIMALS, strict=True)
    )
    return [header, *rows, f"{ratio_name:{width}}" + ratios]
