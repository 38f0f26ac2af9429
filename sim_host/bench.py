"""sim-bench: how fast and how steady the simulator runs, and how well the vehicle flies.

Prints the real-time factor in --fast mode (1 kHz physics, control and state publishing on, with a
subscriber attached), tick jitter and overruns in real-time mode, and the flight figures (hover,
1 m step, arm sweep, pick and place, following a hand through the operator's shaping) from the
deterministic scenarios.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import zenoh

from deploy.launch import free_tcp_port
from schemas import KeySpace, VehiclePose
from schemas.bus import Bus
from schemas.cli import StopSignal, ZenohOptions, zenoh_config
from sim_host import follow, scenarios
from sim_host.daemon import SimConfig, SimHost


def _sessions() -> tuple[zenoh.Session, zenoh.Session]:
    port = free_tcp_port()
    endpoint = (f"tcp/127.0.0.1:{port}",)
    sim = zenoh.open(zenoh_config(ZenohOptions(None, (), endpoint, None, False, "", "bench", "WARNING")))
    listener = zenoh.open(zenoh_config(ZenohOptions(None, endpoint, (), None, False, "", "bench", "WARNING")))
    return sim, listener


def run_loop(seconds: float, fast: bool) -> dict[str, float]:
    """Run the real daemon loop for `seconds` of sim time with a subscriber on vehicle/pose."""
    sim_session, listener = _sessions()
    try:
        # A ring of one: the listener's samples are delivered on the Rust side and never block it.
        subscriber = listener.declare_subscriber(KeySpace().of(VehiclePose), zenoh.handlers.RingChannel(1))
        host = SimHost(
            Bus(sim_session, KeySpace(), "sim-host", "sim-bench"),
            replace(SimConfig(), fast=fast, duration_s=seconds),
        )
        for request in ("arm", "takeoff"):  # measure the vehicle flying, with every controller on
            host.core.request_mode(request)
        deadline = time.monotonic() + 5.0
        while not host.pose_out.wait_matched(0.1) and time.monotonic() < deadline:
            pass
        started = time.perf_counter()
        host.run(StopSignal(()))
        wall_s = time.perf_counter() - started
        subscriber.undeclare()
        host.core.close()
        lateness_ms = host.lateness_ms()
        return {
            "sim_s": host.core.sim_time_s,
            "wall_s": wall_s,
            "real_time_factor": host.core.sim_time_s / wall_s,
            "tick_us": wall_s / max(host.ticks, 1) * 1e6,
            "overruns": float(host.loop_overruns),
            "jitter_p50_ms": lateness_ms["p50"],
            "jitter_p99_ms": lateness_ms["p99"],
            "jitter_max_ms": lateness_ms["max"],
        }
    finally:
        listener.close()
        sim_session.close()


def flight_figures() -> dict[str, Any]:
    return {
        "hover_rms_m": scenarios.hover_rms_m(10.0),
        "lateral_step_1m": asdict(scenarios.lateral_step(1.0)),
        "arm_sweep": asdict(scenarios.arm_sweep(1.0)),
        "pick_and_place": {
            k: (v.item() if hasattr(v, "item") else v) for k, v in asdict(scenarios.pick_and_place()).items()
        },
        "hand_follow": asdict(follow.hand_follow()),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sim-bench", description=__doc__)
    parser.add_argument(
        "--fast-seconds", type=float, default=20.0, help="sim seconds in --fast mode (default: 20)"
    )
    parser.add_argument(
        "--realtime-seconds", type=float, default=60.0, help="seconds in real time (default: 60)"
    )
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the figures here")
    parser.add_argument(
        "--peers", action="store_true", help="also fly the 1 m step in RotorPy ([peers] extra), side by side"
    )
    args = parser.parse_args(argv)
    print(f"fast mode, {args.fast_seconds:.0f} s simulated at 1 kHz ...", flush=True)
    fast = run_loop(args.fast_seconds, fast=True)
    print(f"  real-time factor {fast['real_time_factor']:.1f} ({fast['tick_us']:.0f} us a tick, goal: >= 20)")
    print(f"real-time mode, {args.realtime_seconds:.0f} s ...", flush=True)
    real = run_loop(args.realtime_seconds, fast=False)
    print(
        f"  tick jitter p50 {real['jitter_p50_ms']:.3f} ms, p99 {real['jitter_p99_ms']:.3f} ms, "
        f"max {real['jitter_max_ms']:.2f} ms, overruns {real['overruns']:.0f} (goal: p99 < 1 ms, 0 overruns)"
    )
    print("flight figures (deterministic) ...", flush=True)
    flight = flight_figures()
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
    figures: dict[str, Any] = {"fast": fast, "realtime": real, "flight": flight}
    if args.peers:
        from sim_host import peers  # RotorPy comes with the [peers] extra only

        print(f"peers: the 1 m step, {scenarios.STEP_FLIGHT_S:.0f} s at 1 kHz, ours and RotorPy", flush=True)
        runs = peers.compare()
        print("\n".join(f"  {line}" for line in peers.comparison_lines(*runs)))
        figures["peers"] = [asdict(run) for run in runs]
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
