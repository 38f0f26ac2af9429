"""`sim-host --fast --scenario NAME`: the sim flies a scripted flight by itself, publishing as it
does, refuses the commands sent meanwhile (saying why), and exits when the flight ends; the flights
are the ones the figures are measured on."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import loopback_options, wait_until

from harness.hosts import start_host
from schemas import KeySpace, ModeCommand, Setpoint, VehiclePose, VehicleStatus, WorldObjects
from schemas.bus import Bus
from schemas.runtime import zenoh_config
from sim_host import scenarios
from sim_host.core import CoreConfig, SimCore

START_S = 60.0  # process start, kernel cache, first poses: a loaded machine
FLIGHT_S = 120.0


def test_a_scenario_played_in_process_is_the_flight_the_figures_measure() -> None:
    """The step scenario and the step figures' flight fly the same path, tick for tick."""
    flown = SimCore(CoreConfig())
    positions: list[np.ndarray] = []
    flight = scenarios.SCENARIOS["step"](flown)
    scenarios.play(flown, flight, lambda c: positions.append(c.state.position_enu_m))
    flown.close()
    core, hover = scenarios.airborne()
    x_m, _ = scenarios.fly_lateral_step(core, hover, 1.0)
    core.close()
    takeoff_ticks = len(positions) - len(x_m)
    assert takeoff_ticks == round(5.1 / core.dt_s)
    assert np.allclose([p[0] - hover[0] for p in positions[takeoff_ticks:]], x_m, atol=1e-12)
    assert positions[-1][0] == pytest.approx(hover[0] + 1.0, abs=0.01)


def test_a_refused_scripted_setpoint_stops_the_scenario_with_the_reason() -> None:
    core = SimCore(CoreConfig())
    with pytest.raises(scenarios.ScenarioError, match="geofence"):
        scenarios.play(core, scenarios.hold(core, 0.1, scenarios.hover_target([0.0, 0.0, 500.0])))
    core.close()


def test_sim_host_flies_a_scenario_fast_publishing_refusing_commands_and_exits(
    tmp_path: Path, port: int
) -> None:
    stats = tmp_path / "stats.json"
    sim = start_host(
        "sim-host",
        [
            *("--listen", f"tcp/127.0.0.1:{port}", "--no-multicast-scouting"),
            *("--fast", "--scenario", "pick-and-place", "--stats-json", str(stats)),
        ],
        tmp_path,
    )
    session = zenoh.open(zenoh_config(loopback_options(port, listen=False)))
    try:
        bus = Bus(session, KeySpace(), "operator-host", "pilot")
        poses, statuses = bus.inbox(VehiclePose), bus.inbox(VehicleStatus)
        objects = bus.inbox(WorldObjects)
        setpoints, modes = bus.publisher(Setpoint), bus.publisher(ModeCommand)
        seen: list[VehiclePose] = []
        rejections: list[str] = []
        payloads: list[WorldObjects] = []

        def pilot_meddles() -> bool:
            """Send a land and a setpoint while it flies; true once the sim has said it refused."""
            seen.extend(p.body for p in poses.drain())
            payloads.extend(o.body for o in objects.drain())
            rejections.extend(s.body.last_rejection for s in statuses.drain() if s.body.last_rejection)
            if seen:
                modes.publish(ModeCommand("land"))
                setpoints.publish(Setpoint((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0))
            return bool(rejections)

        assert wait_until(pilot_meddles, START_S, poll_s=0.05), sim.log_text()
        assert sim.process.wait(timeout=FLIGHT_S) == 0, sim.log_text()
        pilot_meddles()
    finally:
        session.close()
    assert "scenario 'pick-and-place' flown" in sim.log_text()
    assert "refused: sim-host is flying the scenario 'pick-and-place' (--scenario)" in rejections[0]
    summary = json.loads(stats.read_text())
    assert summary["sim_time_s"] == pytest.approx(29.1, abs=0.01)
    assert summary["keys"]["cmd/mode"]["accepted"] == 0 and summary["keys"]["cmd/mode"]["refused"] >= 1
    assert summary["keys"]["cmd/setpoint"]["accepted"] == 0
    payload = next(o for o in payloads[-1].objects if o.name == "payload")
    assert payload.position_enu_m[1] == pytest.approx(2.0, abs=0.1)  # carried to the drop zone
    assert seen[-1].position_enu_m[1] == pytest.approx(2.0, abs=0.05)
