"""The layouts across two network namespaces: plain and routed fly; secure lets only the pilot command."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from intruder import ATTACK_TARGET_ENU_M, FAKE_HOST_ID, FAKE_POSE_ENU_M
from test_daemons import SHORT_MISSION

from avatar_host.overlays import JOINTS_PLOT, delay_entity
from avatar_host.recording import read_scalars
from avatar_host.robot import read_base
from avatar_host.web_viewer import DEFAULT_WEB_PORT
from deploy import certs
from deploy.check import LinkReport
from deploy.layouts import LAYOUTS, config_files
from harness.deployment import Deployment, Site
from harness.netns import NamespacePair, namespace_pair, requirements_missing
from operator_host.mission import load_mission
from sim_host.core import CoreConfig

ON_ITS_LEGS_M = CoreConfig().start_position_enu_m[2]  # it starts there and settles below

pytestmark = pytest.mark.skipif(requirements_missing() is not None, reason=str(requirements_missing()))

MISSION_TIMEOUT_S = 60.0
INTRUDER = Path(__file__).with_name("intruder.py")


def mission_file(directory: Path) -> Path:
    mission = directory / "short.toml"
    mission.write_text(SHORT_MISSION.read_text())
    return mission


def deployment(layout: str, pair: NamespacePair, out: Path, certs_dir: Path | None) -> Deployment:
    configs = config_files(LAYOUTS[layout], out / "zenoh", certs_dir)
    return Deployment(
        LAYOUTS[layout], configs, Site(pair.vehicle), Site(pair.ground), pair.vehicle_address, out / "logs"
    )


def assert_reached_target(mission: Path, recording: Path) -> None:
    target = np.array(load_mission(mission).setpoints()[0].position_enu_m)
    stamps_ns, positions_m, _ = read_base(recording)
    assert len(stamps_ns) > 500
    assert positions_m[0, 2] < 0.3
    assert np.linalg.norm(positions_m[-1] - target) < 0.05


@pytest.mark.parametrize("layout", ["plain", "routed"])
def test_layout_flies_the_mission_from_the_ground_namespace(layout: str, tmp_path: Path) -> None:
    mission, recording = mission_file(tmp_path), tmp_path / "flight.rrd"
    with namespace_pair() as pair:
        trial = deployment(layout, pair, tmp_path, None)
        try:
            code = trial.fly(mission, recording, MISSION_TIMEOUT_S)
            logs = trial.logs()
        finally:
            stopped = trial.stop()
    assert code == 0, logs
    assert all(exit_code == 0 for exit_code in stopped.values()), (stopped, logs)
    assert_reached_target(mission, recording)


@dataclass
class SecureTrial:
    mission: Path
    recording: Path
    no_certificate: dict[str, object]
    other_ca: dict[str, object]
    plain_tcp: dict[str, object]
    intruder: dict[str, object]
    at_start: LinkReport
    after_attack: LinkReport
    operator_code: int
    after_flight: LinkReport
    avatar_log: str
    stopped: dict[str, int]
    logs: str


def probe(pair: NamespacePair, config: Path, endpoint: str, attack_s: float = 0.0) -> dict[str, object]:
    """Run the intruder script in the ground namespace with `config`; its JSON report."""
    command = ["ip", "netns", "exec", pair.ground, sys.executable, str(INTRUDER)]
    command += ["--zenoh-config", str(config), "--connect", endpoint, "--attack-s", str(attack_s)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60.0)
    assert result.stdout.strip(), result.stderr
    report: dict[str, object] = json.loads(result.stdout.strip().splitlines()[-1])
    return report


def intruder_configs(
    out: Path, certs_dir: Path, operator_config: Path, router_address: str
) -> dict[str, Path]:
    """Client configs of the attackers: no certificate, another CA, a valid one with another name, TCP."""
    (out / "no-cert.json5").write_text(
        json.dumps(
            {
                "mode": "client",
                "scouting": {"multicast": {"enabled": False}},
                "transport": {"link": {"tls": {"root_ca_certificate": str(certs_dir / "ca.pem")}}},
            }
        )
    )
    other_ca = certs.create_all(out / "other-ca", [router_address])[0].certificate.parent
    operator_text = operator_config.read_text()
    (out / "other-ca.json5").write_text(
        operator_text.replace(str(certs_dir.resolve()), str(other_ca.resolve()))
    )
    certs.issue(certs_dir, FAKE_HOST_ID)
    (out / "intruder.json5").write_text(
        operator_text.replace("operator.pem", f"{FAKE_HOST_ID}.pem").replace(
            "operator-key.pem", f"{FAKE_HOST_ID}-key.pem"
        )
    )
    (out / "tcp.json5").write_text('{ mode: "client", scouting: { multicast: { enabled: false } } }')
    return {name: out / f"{name}.json5" for name in ("no-cert", "other-ca", "intruder", "tcp")}


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> SecureTrial:
    """The secure layout across two namespaces: attackers first, then the pilot flies."""
    out = tmp_path_factory.mktemp("secure")
    mission, recording = mission_file(out), out / "flight.rrd"
    with namespace_pair() as pair:
        certs_dir = out / "certs"
        certs.create_all(certs_dir, [pair.vehicle_address])
        trial = deployment("secure", pair, out, certs_dir)
        attackers = intruder_configs(out, certs_dir, trial.configs["operator"], pair.vehicle_address)
        try:
            trial.start_vehicle()
            avatar = trial.start_avatar(recording, "--serve-web", str(DEFAULT_WEB_PORT))  # a fresh namespace
            online, at_start = trial.wait_online(["sim-host", "avatar-host", "avatar-web"])
            assert online, f"{at_start.as_text()}\n{trial.logs()}"
            endpoint = trial.ground_endpoint
            no_certificate = probe(pair, attackers["no-cert"], endpoint)
            other_ca = probe(pair, attackers["other-ca"], endpoint)
            plain_tcp = probe(pair, attackers["tcp"], f"tcp/{pair.vehicle_address}:7447")
            intruder = probe(pair, attackers["intruder"], endpoint, attack_s=3.0)
            _, after_attack = trial.check(["sim-host"])
            operator = trial.start_operator(mission)
            operator_code = operator.process.wait(timeout=MISSION_TIMEOUT_S)
            _, after_flight = trial.check(["sim-host"])
            logs = trial.logs()
        finally:
            stopped = trial.stop()
    return SecureTrial(
        mission, recording, no_certificate, other_ca, plain_tcp, intruder,
        at_start, after_attack, operator_code, after_flight, avatar.log_text(), stopped, logs,
    )  # fmt: skip


def test_secure_layout_the_operator_flies_the_vehicle(secure: SecureTrial) -> None:
    assert secure.operator_code == 0, secure.logs
    assert_reached_target(secure.mission, secure.recording)
    assert secure.after_flight.accepted["cmd/setpoint"] > 0
    assert secure.after_flight.accepted["cmd/mode"] >= 2  # arm, take off
    assert all(code == 0 for code in secure.stopped.values()), (secure.stopped, secure.logs)


def test_secure_layout_a_client_without_a_certificate_cannot_connect(secure: SecureTrial) -> None:
    assert secure.no_certificate["connected"] is False
    assert "Unable to connect" in str(secure.no_certificate["error"])


def test_secure_layout_a_certificate_from_another_ca_cannot_connect(secure: SecureTrial) -> None:
    # Its common name is 'operator', the one name allowed to command: the CA is what counts.
    assert secure.other_ca["connected"] is False
    assert "Unable to connect" in str(secure.other_ca["error"])


def test_secure_layout_plain_tcp_cannot_reach_the_router(secure: SecureTrial) -> None:
    assert secure.plain_tcp["connected"] is False


def test_secure_layout_another_name_connects_but_its_commands_never_reach_the_sim(
    secure: SecureTrial,
) -> None:
    assert secure.intruder["connected"] is True
    assert int(str(secure.intruder["sent"])) > 50  # it streamed arm, take-off and setpoints for 3 s
    report = secure.after_attack
    assert report.mode == "disarmed"
    assert set(report.accepted.values()) == {0}, report.accepted
    assert set(report.rejected.values()) == {0}, report.rejected  # not even seen, let alone refused
    assert report.position_enu_m is not None and report.position_enu_m[2] < ON_ITS_LEGS_M
    assert np.linalg.norm(np.array(report.position_enu_m[:2])) < 0.01
    assert np.linalg.norm(np.array(report.position_enu_m) - ATTACK_TARGET_ENU_M) > 5.0


def test_secure_layout_the_web_viewers_avatar_announces_itself_under_the_avatars_certificate(
    secure: SecureTrial,
) -> None:
    web_avatars = secure.at_start.online.get("avatar-web", [])
    assert len(web_avatars) == 1 and web_avatars[0].endswith("-web"), secure.at_start.online
    assert "web viewer: open " in secure.avatar_log


def test_secure_layout_the_avatar_sees_everything_and_nothing_from_the_intruder(secure: SecureTrial) -> None:
    _, positions_m, _ = read_base(secure.recording)
    _, joints_rad = read_scalars(secure.recording, f"/{JOINTS_PLOT}")
    assert len(positions_m) > 500 and len(joints_rad) > 500
    assert np.allclose(joints_rad[-1], [0.4, 0.3, 0.6], atol=0.02)
    for key in ("vehicle/pose", "arm/joints", "vehicle/status"):
        _, delays_ms = read_scalars(secure.recording, f"/{delay_entity(key)}")
        assert len(delays_ms) > 0, key
    assert np.linalg.norm(positions_m - np.array(FAKE_POSE_ENU_M), axis=1).min() > 40.0  # no fake pose
    assert "sim-host" in secure.avatar_log and "operator-host" in secure.avatar_log  # presence works
    assert FAKE_HOST_ID not in secure.avatar_log  # its fake presence tokens were dropped
