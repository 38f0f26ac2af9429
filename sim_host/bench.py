"""sim-bench: how fast and how steady the simulator runs, and how well the vehicle flies.

Prints the tick's cost flying (SimCore.step on the 1 m step, steps/s), the real-time factor of
`sim-host --fast --scenario NAME` for each scenario (1 kHz physics, control and state publishing on,
a subscriber attached), tick jitter and overruns in real time (the tick thread under SCHED_FIFO where
permitted), and the flight figures (hover, 1 m step, arm sweep, pick and place, following a hand
through the operator's shaping) from the deterministic scenarios; with --peers, RotorPy beside it.
Everything is flown with the controller --controller names (sim_host/controllers.py).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import zenoh

from schemas import KeySpace, VehiclePose
from schemas.bus import Bus
from schemas.ports import free_tcp_port
from schemas.runtime import StopSignal, ZenohOptions, freeze_heap, zenoh_config
from sim_host import follow, scenarios
from sim_host.controllers import CONTROLLERS, DEFAULT_CONTROLLER
from sim_host.core import CoreConfig
from sim_host.daemon import SimConfig, SimHost
from sim_host.realtime import add_bench_priority_argument, tick_thread_policy

GOAL_STEPS_PER_S = 12_800  # a tick of <= 78 us flying with the arm: five times gym-pybullet-drones
GOAL_REAL_TIME_FACTOR = 12.0
GOAL_OVERRUN_FRACTION = 1e-4  # <= 0.01 % of the ticks
GOAL_JITTER_P99_MS = 0.2


def _sessions() -> tuple[zenoh.Session, zenoh.Session]:
    port = free_tcp_port()
    endpoint = (f"tcp/127.0.0.1:{port}",)
    sim = zenoh.open(
        zenoh_config(
            ZenohOptions(listen=endpoint, multicast_scouting=False, host_id="bench", log_level="WARNING")
        )
    )
    listener = zenoh.open(
        zenoh_config(
            ZenohOptions(connect=endpoint, multicast_scouting=False, host_id="bench", log_level="WARNING")
        )
    )
    return sim, listener


def run_loop(
    seconds: float | None,
    fast: bool,
    scenario: str | None = None,
    realtime_priority: int = 0,
    core: CoreConfig | None = None,
) -> dict[str, float]:
    """Run the real daemon loop with a subscriber on vehicle/pose: flying `scenario` to its end, or
    for `seconds` of sim time after arming and taking off (then it hovers)."""
    sim_session, listener = _sessions()
    try:
        # A ring of one: the listener's samples are delivered on the Rust side and never block it.
        subscriber = listener.declare_subscriber(KeySpace().of(VehiclePose), zenoh.handlers.RingChannel(1))
        config = replace(
            SimConfig(core=core or CoreConfig()),
            fast=fast,
            duration_s=seconds,
            scenario=scenario,
            realtime_priority=realtime_priority,
        )
        host = SimHost(Bus(sim_session, KeySpace(), "sim-host", "sim-bench"), config)
        if scenario is None:
            for request in ("arm", "takeoff"):  # measure the vehicle flying, with every controller on
                host.core.request_mode(request)
        deadline = time.monotonic() + 5.0
        while not host.pose_out.wait_matched(0.1) and time.monotonic() < deadline:
            pass
        started = time.perf_counter()
        host.run(StopSignal(()))
        wall_s = time.perf_counter() - started
        subscriber.undeclare()
        host.close()
        lateness_ms = host.lateness_ms()
        return {
            "sim_s": host.core.sim_time_s,
            "wall_s": wall_s,
            "real_time_factor": host.core.sim_time_s / wall_s,
            "tick_us": wall_s / max(host.ticks, 1) * 1e6,
            "ticks": float(host.ticks),
            "overruns": float(host.loop_overruns),
            "jitter_p50_ms": lateness_ms["p50"],
            "jitter_p99_ms": lateness_ms["p99"],
            "jitter_max_ms": lateness_ms["max"],
        }
    finally:
        listener.close()
        sim_session.close()


def tick_rate(seconds: float = 20.0, rounds: int = 3, config: CoreConfig | None = None) -> dict[str, float]:
    """SimCore.step() flying the 1 m step with the arm on, no network: steps per second of wall
    time and of this thread's CPU time, the median of `rounds` flights (the first in a process runs
    colder than the rest). The start-up's objects are frozen out of the collector first, as
    sim-host does when its loop starts."""
    freeze_heap()
    wall: list[float] = []
    cpu: list[float] = []
    for _ in range(rounds):
        core, hover = scenarios.airborne(config)
        flight = scenarios.step(core, hover, 1.0, seconds)
        wall_start, cpu_start = time.perf_counter(), time.thread_time()
        scenarios.play(core, flight)
        wall.append(time.perf_counter() - wall_start)
        cpu.append(time.thread_time() - cpu_start)
        core.close()
    steps = round(seconds / core.dt_s)
    return {
        "steps": steps,
        "steps_per_s": steps / statistics.median(wall),
        "cpu_steps_per_s": steps / statistics.median(cpu),
    }


def flight_figures(config: CoreConfig | None = None) -> dict[str, Any]:
    """The deterministic scenarios' figures, flown with `config` (the default core's if None)."""
    pick = scenarios.pick_and_place(config=config)
    return {
        "hover_rms_m": scenarios.hover_rms_m(10.0, config),
        "lateral_step_1m": asdict(scenarios.lateral_step(1.0, config)),
        "arm_sweep": asdict(scenarios.arm_sweep(1.0, config)),
        "pick_and_place": {k: (v.item() if hasattr(v, "item") else v) for k, v in asdict(pick).items()},
        "hand_follow": asdict(follow.hand_follow(config=config)),
    }


def realtime_run(
    seconds: float, priority: int, core: CoreConfig | None = None
) -> tuple[dict[str, float], str]:
    """run_loop() in real time on a thread of its own (SCHED_FIFO, where permitted, stays with it):
    its figures and the tick thread's policy."""
    result: list[tuple[dict[str, float], str]] = []

    def tick_thread() -> None:
        figures = run_loop(seconds, False, None, priority, core)
        result.append((figures, tick_thread_policy()))

    thread = threading.Thread(target=tick_thread, name="sim-bench-tick")
    thread.start()
    thread.join()
    if not result:
        raise RuntimeError("the real-time run failed; see the log above")
    return result[0]


def print_speed(
    tick: dict[str, float], fast: dict[str, dict[str, float]], real: dict[str, float], policy: str
) -> None:
    print(
        f"  tick flying the 1 m step: {tick['steps_per_s']:,.0f} steps/s "
        f"({1e6 / tick['steps_per_s']:.0f} us a tick; {tick['cpu_steps_per_s']:,.0f} steps/s of CPU time; "
        f"goal >= {GOAL_STEPS_PER_S:,})"
    )
    for name, run in fast.items():
        print(
            f"  sim-host --fast --scenario {name}: {run['sim_s']:.1f} s simulated in {run['wall_s']:.2f} s, "
            f"real-time factor {run['real_time_factor']:.1f} (goal >= {GOAL_REAL_TIME_FACTOR:.0f})"
        )
    fraction = real["overruns"] / max(real["ticks"], 1.0)
    print(
        f"  real time, tick thread {policy}: tick jitter p50 {real['jitter_p50_ms']:.3f} ms, "
        f"p99 {real['jitter_p99_ms']:.3f} ms (goal <= {GOAL_JITTER_P99_MS}), "
        f"max {real['jitter_max_ms']:.2f} ms; "
        f"overruns {real['overruns']:.0f} of {real['ticks']:.0f} ticks = {fraction * 100:.3f} % "
        f"(goal <= {GOAL_OVERRUN_FRACTION * 100:.2f} %)"
    )


def print_flight(flight: dict[str, Any]) -> None:
    step = flight["lateral_step_1m"]
    sweep = flight["arm_sweep"]
    pick = flight["pick_and_place"]
    hand = flight["hand_follow"]
    print(f"  hover RMS error {flight['hover_rms_m'] * 1e3:.3f} mm (goal <= 10 mm)")
    print(
        f"  1 m step: 95 % rise {step['rise_95_s']:.3f} s (<= 1.2), "
        f"overshoot {step['overshoot'] * 100:.2f} % (<= 2), "
        f"steady-state error {step['steady_state_error_m'] * 1e3:.2f} mm (<= 10), "
        f"altitude deviation {step['altitude_deviation_m'] * 1e3:.2f} mm (<= 10)"
    )
    print(
        f"  arm sweep: excursion {sweep['max_excursion_m'] * 1e3:.1f} mm (<= 50), "
        f"tilt {sweep['max_tilt_deg']:.2f} deg (<= 5)"
    )
    print(
        f"  pick and place: grasped {pick['grasped']}, in zone {pick['ends_in_zone']}, "
        f"dip {pick['altitude_dip_m'] * 1e3:.1f} mm (<= 50), recovered in {pick['recovery_s']:.2f} s (<= 2)"
    )
    print(
        f"  hand on a 0.4 m circle in 8 s: setpoints {hand['setpoint_lag_s'] * 1e3:.0f} ms and vehicle "
        f"{hand['vehicle_lag_s'] * 1e3:.0f} ms behind (<= 80); setpoint / vehicle past a dead stop "
        f"{hand['stop_setpoint_overshoot_m'] * 1e3:.1f} / {hand['stop_vehicle_overshoot_m'] * 1e3:.1f} mm, "
        f"past a 0.5 m reach {hand['reach_setpoint_overshoot_m'] * 1e3:.1f} / "
        f"{hand['reach_vehicle_overshoot_m'] * 1e3:.1f} mm"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sim-bench", description=__doc__)
    parser.add_argument(
        "--tick-seconds",
        type=float,
        default=20.0,
        help="sim seconds of each of the tick's three measures, the median printed (default: 20)",
    )
    parser.add_argument(
        "--scenario",
        action="append",
        choices=sorted(scenarios.SCENARIOS),
        default=None,
        help="the scenario(s) flown by sim-host --fast (repeatable; default: all)",
    )
    parser.add_argument(
        "--realtime-seconds", type=float, default=60.0, help="seconds in real time (default: 60)"
    )
    add_bench_priority_argument(parser)
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the figures here")
    parser.add_argument(
        "--controller",
        choices=sorted(CONTROLLERS),
        default=DEFAULT_CONTROLLER,
        help="the flight controller the sim flies everything with (default: %(default)s)",
    )
    parser.add_argument(
        "--peers", action="store_true", help="also fly the 1 m step in RotorPy ([peers] extra), side by side"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    core = CoreConfig(controller=args.controller)
    print(
        f"controller: {args.controller}\n"
        f"speed: the tick (3 x {args.tick_seconds:.0f} s simulated), sim-host --fast, real time"
    )
    tick = tick_rate(args.tick_seconds, config=core)
    fast = {name: run_loop(None, True, name, core=core) for name in args.scenario or scenarios.SCENARIOS}
    real, policy = realtime_run(args.realtime_seconds, args.realtime_priority, core)
    print_speed(tick, fast, real, policy)
    print("flight figures (deterministic) ...", flush=True)
    flight = flight_figures(core)
    print_flight(flight)
    figures: dict[str, Any] = {
        "controller": args.controller,
        "tick": tick,
        "fast": fast,
        "realtime": real,
        "flight": flight,
    }
    if args.peers:
        from sim_host import peers  # RotorPy comes with the [peers] extra only

        print(f"peers: the 1 m step, {scenarios.STEP_FLIGHT_S:.0f} s at 1 kHz, ours and RotorPy", flush=True)
        runs = peers.compare()
        print("\n".join(f"  {line}" for line in peers.comparison_lines(*runs)))
        figures["peers"] = [asdict(run) for run in runs]
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2, default=float))
    return 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
