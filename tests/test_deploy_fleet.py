"""Two vehicles behind one secure router, across two network namespaces: identity is per vehicle.

The fleet's certificates and policy come from aerial-avatar-certs (init and configs with
--vehicle fleet/a --vehicle fleet/b). Two sims run in the vehicle namespace; from the ground one,
rogue clients holding the *other* vehicle's certificates (and, for the clock, vehicle A's own
avatar and monitor certificates) try to command A and B, announce and speak for A's sim, serve
its model and answer on its clock key, while a watcher of each vehicle records what it sees.
Then the two pilots fly their own vehicles, with presence and clock under their namespaces.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import wait_until
from fleet_client import ROGUE_ID
from test_daemons import SHORT_MISSION

from deploy import certs, secure
from deploy.check import LinkReport
from deploy.router import READY_MESSAGE
from harness.deployment import START_TIMEOUT_S, Site
from harness.hosts import BIN_DIR, HostProcess, start_host
from harness.netns import NamespacePair, namespace_pair, requirements_missing

pytestmark = pytest.mark.skipif(requirements_missing() is not None, reason=str(requirements_missing()))

FLEET = ("fleet/a", "fleet/b")
SIM_ID = {"fleet/a": "sim-a", "fleet/b": "sim-b"}
OTHER = {"fleet/a": "fleet/b", "fleet/b": "fleet/a"}
CLIENT = Path(__file__).with_name("fleet_client.py")
ATTACK_S = 3.0
PROCESS_TIMEOUT_S = 90.0  # generous: a busy 2-vCPU machine
MISSION_TIMEOUT_S = 90.0


@dataclass
class Fleet:
    pair: NamespacePair
    configs: secure.SecureConfigs
    out: Path
    hosts: list[HostProcess]

    @property
    def endpoint(self) -> str:
        return f"tls/{self.pair.vehicle_address}:{secure.PORT}"

    def config(self, namespace: str, role: str) -> Path:
        return self.configs.hosts[namespace][role]

    def start(self, executable: str, arguments: list[str], site: str, name: str) -> HostProcess:
        prefix = Site(site).prefix()
        self.hosts.append(start_host(executable, arguments, self.out / "logs", name=name, prefix=prefix))
        return self.hosts[-1]

    def host_flags(self, namespace: str, role: str) -> list[str]:
        flags = ["--zenoh-config", str(self.config(namespace, role)), "--namespace", namespace]
        return flags if role == "vehicle" else [*flags, "--connect", self.endpoint]

    def client(self, mode: str, namespace: str, target: str, role: str, *extra: str) -> list[str]:
        """fleet_client.py in the ground namespace with `role`'s certificate of vehicle `namespace`."""
        command = ["ip", "netns", "exec", self.pair.ground, sys.executable, str(CLIENT), mode]
        command += ["--zenoh-config", str(self.config(namespace, role)), "--connect", self.endpoint]
        return [*command, "--target", target, "--role", role, "--sim-id", SIM_ID[target], *extra]

    def check(self, namespace: str, roles: list[str]) -> tuple[bool, LinkReport]:
        """aerial-avatar-check from the ground, as vehicle `namespace`'s monitor."""
        command = ["ip", "netns", "exec", self.pair.ground, str(BIN_DIR / "aerial-avatar-check")]
        command += [*self.host_flags(namespace, "monitor"), "--json", "--log-level", "WARNING"]
        command += ["--timeout-s", str(START_TIMEOUT_S), *(f for r in roles for f in ("--wait-for", r))]
        result = subprocess.run(command, capture_output=True, text=True, timeout=START_TIMEOUT_S + 30.0)
        lines = result.stdout.strip().splitlines()
        assert lines, f"aerial-avatar-check printed nothing: {result.stderr}\n{self.logs()}"
        return result.returncode == 0, LinkReport(**json.loads(lines[-1]))

    def logs(self) -> str:
        return "\n".join(f"--- {host.name}\n{host.log_text()[-3000:]}" for host in self.hosts)

    def stop(self) -> dict[str, int]:
        return {host.name: host.stop() for host in reversed(self.hosts)}


@dataclass
class FleetTrial:
    rogues: dict[str, dict[str, object]]  # "<role>@<certificate's vehicle> -> <target>": its report
    watched: dict[str, dict[str, object]]  # vehicle -> what its watcher saw
    after_attack: dict[str, LinkReport]
    operator_codes: dict[str, int]
    after_flight: dict[str, LinkReport]
    stopped: dict[str, int]
    logs: str


# (certificate's vehicle, role, target): the other vehicle's pilot and sim, both ways, and A's own
# avatar and monitor trying to answer on A's sim's clock key.
ROGUES = [("fleet/b", "operator", "fleet/a"), ("fleet/b", "vehicle", "fleet/a"),
          ("fleet/a", "operator", "fleet/b"), ("fleet/a", "vehicle", "fleet/b"),
          ("fleet/a", "avatar", "fleet/a"), ("fleet/a", "monitor", "fleet/a")]  # fmt: skip


def run_json(command: list[str], timeout_s: float) -> dict[str, object]:
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)
    assert result.stdout.strip(), f"{' '.join(command)}: {result.stderr}"
    report: dict[str, object] = json.loads(result.stdout.strip().splitlines()[-1])
    return report


def attack(fleet: Fleet) -> tuple[dict[str, dict[str, object]], dict[str, dict[str, object]]]:
    """Watchers of both vehicles (A's with A's monitor certificate) record while every rogue attacks."""
    stop = fleet.out / "stop"
    watchers = {}
    for namespace, role in (("fleet/a", "monitor"), ("fleet/b", "avatar")):
        ready = fleet.out / f"ready-{namespace.replace('/', '-')}"
        command = fleet.client("watch", namespace, namespace, role, "--ready-file", str(ready))
        watchers[namespace] = (subprocess.Popen([*command, "--stop-file", str(stop)], stdout=subprocess.PIPE,
                                                stderr=subprocess.PIPE, text=True), ready)  # fmt: skip
    for process, ready in watchers.values():
        started = wait_until(lambda p=process, r=ready: r.exists() or p.poll() is not None, START_TIMEOUT_S)
        assert started and ready.exists(), f"the watcher saw no pose: {process.communicate()}\n{fleet.logs()}"
    rogues = {
        f"{role}@{namespace} -> {target}": subprocess.Popen(
            fleet.client("rogue", namespace, target, role, "--attack-s", str(ATTACK_S)),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        for namespace, role, target in ROGUES
    }  # fmt: skip
    reports = {}
    for name, process in rogues.items():
        out, err = process.communicate(timeout=PROCESS_TIMEOUT_S)
        assert out.strip(), f"{name}: {err}"
        reports[name] = json.loads(out.strip().splitlines()[-1])
    stop.touch()
    watched = {}
    for namespace, (process, _) in watchers.items():
        out, err = process.communicate(timeout=PROCESS_TIMEOUT_S)
        assert out.strip(), f"watcher of {namespace}: {err}"
        watched[namespace] = json.loads(out.strip().splitlines()[-1])
    return reports, watched


def fly_both(fleet: Fleet) -> dict[str, int]:
    mission = fleet.out / "short.toml"
    mission.write_text(SHORT_MISSION.read_text())
    operators = {
        namespace: fleet.start(
            "operator-host",
            [*fleet.host_flags(namespace, "operator"), "--host-id", f"pilot-{namespace[-1]}",
             "--mission", str(mission)],
            fleet.pair.ground,
            f"operator-host-{namespace[-1]}",
        )
        for namespace in FLEET
    }  # fmt: skip
    return {namespace: host.process.wait(timeout=MISSION_TIMEOUT_S) for namespace, host in operators.items()}


def start_fleet(fleet: Fleet) -> None:
    router = fleet.start(
        "zenoh-router", ["--zenoh-config", str(fleet.configs.router)], fleet.pair.vehicle, "zenoh-router"
    )
    assert router.wait_for_log(READY_MESSAGE, START_TIMEOUT_S), router.log_text()
    for namespace in FLEET:
        flags = [*fleet.host_flags(namespace, "vehicle"), "--host-id", SIM_ID[namespace]]
        fleet.start("sim-host", flags, fleet.pair.vehicle, f"sim-host-{namespace[-1]}")
    for namespace in FLEET:
        online, report = fleet.check(namespace, ["sim-host"])
        assert online, f"{namespace}: {report.as_text()}\n{fleet.logs()}"


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> FleetTrial:
    out = tmp_path_factory.mktemp("fleet")
    vehicles = [flag for namespace in FLEET for flag in ("--vehicle", namespace)]
    with namespace_pair() as pair:
        certs_dir = out / "certs"
        assert certs.main(["--dir", str(certs_dir), "init", "--router-address", pair.vehicle_address,
                           *vehicles]) == 0  # fmt: skip
        network = secure.Network(ground_dials=pair.vehicle_address)
        configs = secure.write_configs(out / "zenoh", secure.Fleet(FLEET), certs_dir.resolve(), network)
        fleet = Fleet(pair, configs, out, [])
        try:
            start_fleet(fleet)
            rogues, watched = attack(fleet)
            after_attack = {namespace: fleet.check(namespace, ["sim-host"])[1] for namespace in FLEET}
            codes = fly_both(fleet)
            after_flight = {namespace: fleet.check(namespace, ["sim-host"])[1] for namespace in FLEET}
            logs = fleet.logs()
        finally:
            stopped = fleet.stop()
    return FleetTrial(rogues, watched, after_attack, codes, after_flight, stopped, logs)


def test_fleet_each_pilot_flies_its_own_vehicle_with_presence_and_clock_in_its_namespace(
    trial: FleetTrial,
) -> None:
    assert trial.operator_codes == {"fleet/a": 0, "fleet/b": 0}, trial.logs
    for namespace in FLEET:
        report = trial.after_flight[namespace]
        assert report.online.get("sim-host") == [SIM_ID[namespace]], report.online
        assert report.accepted["cmd/setpoint"] > 0 and report.accepted["cmd/mode"] >= 2, report.accepted
        assert report.position_enu_m is not None and report.position_enu_m[2] > 1.0  # flown up to 1.2 m
    assert all(code == 0 for code in trial.stopped.values()), (trial.stopped, trial.logs)


def test_fleet_the_other_vehicle_s_pilot_cannot_command(trial: FleetTrial) -> None:
    for target in FLEET:
        assert int(str(trial.rogues[f"operator@{OTHER[target]} -> {target}"]["sent"])) > 50
        report = trial.after_attack[target]
        assert report.mode == "disarmed", report
        assert set(report.accepted.values()) == {0}, report.accepted
        assert set(report.rejected.values()) == {0}, report.rejected  # never even reached the sim


def test_fleet_the_other_vehicle_s_sim_cannot_speak_for_it_nor_listen(trial: FleetTrial) -> None:
    for target in FLEET:
        seen = trial.watched[target]
        assert seen["online"] == [f"sim-host/{SIM_ID[target]}"], seen  # no rogue presence
        assert set(dict(seen["pose_sources"])) == {SIM_ID[target]}, seen  # type: ignore[call-overload]
        assert set(dict(seen["model_sources"])) == {SIM_ID[target]}, seen  # type: ignore[call-overload]
        for role in ("operator", "vehicle"):
            assert trial.rogues[f"{role}@{OTHER[target]} -> {target}"]["heard"] == 0  # nothing of target's


def test_fleet_only_the_sim_answers_on_its_clock_key(trial: FleetTrial) -> None:
    for target in FLEET:
        seen = trial.watched[target]
        replies = dict(seen["clock_replies"])  # type: ignore[call-overload]
        assert replies.get(f"clock/sim-host/{SIM_ID[target]}", 0) > 0, seen
        assert all(key.startswith("clock/sim-host/") for key in replies), seen  # no forged role's reply
        assert ROGUE_ID not in " ".join(replies), seen
        assert float(str(seen["largest_clock_offset_s"])) < 60.0, seen  # no forged hour-ahead answer
    assert int(str(trial.rogues["avatar@fleet/a -> fleet/a"]["heard"])) > 0  # its own vehicle: it reads
