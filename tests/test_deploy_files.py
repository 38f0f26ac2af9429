"""deploy/: configs, access-control policy, certificates, service units, the router; the ping-pong."""

from __future__ import annotations

import json
import re
import shutil
import stat
import subprocess
import tomllib
from pathlib import Path

import pytest
import zenoh
from conftest import wait_until
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from deploy import certs, secure
from deploy.layouts import CONFIG_DIR, LAYOUTS
from deploy.router import READY_MESSAGE
from harness import pingpong
from harness.hosts import start_host
from schemas import ArmJoints, RobotModel, VehiclePose, VehicleStatus, WorldDescription, WorldObjects
from schemas.ports import free_tcp_port

ROOT = Path(__file__).resolve().parent.parent
SYSTEMD_DIR = ROOT / "deploy" / "systemd"
CONFIGS = sorted(CONFIG_DIR.glob("*.json5"))


def config_json(path: Path, key: str) -> object:
    return json.loads(zenoh.Config.from_file(str(path)).get_json(key))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_every_config_is_valid_zenoh_json5_with_scouting_off(path: Path) -> None:
    assert config_json(path, "scouting/multicast/enabled") is False
    assert config_json(path, "transport/link/tx/lease") == 1000


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_every_host_config_retries_a_lost_link_at_least_every_half_second(path: Path) -> None:
    if config_json(path, "mode") == "router":
        assert config_json(path, "connect/endpoints") == []  # a router only listens here
        return
    retry = config_json(path, "connect/retry")
    assert isinstance(retry, dict) and retry["period_max_ms"] <= 500 and retry["period_init_ms"] <= 100, retry


def test_every_layout_names_existing_configs() -> None:
    for layout in LAYOUTS.values():
        for name in (layout.router, layout.vehicle, layout.operator, layout.avatar):
            assert name is None or (CONFIG_DIR / name).is_file(), name


@pytest.mark.parametrize("name", ["router-secure", "vehicle-secure", "operator-secure", "avatar-secure"])
def test_secure_configs_speak_only_mutual_tls_with_the_tool_s_files(name: str) -> None:
    path = CONFIG_DIR / f"{name}.json5"
    assert config_json(path, "transport/link/protocols") == ["tls"]
    tls = config_json(path, "transport/link/tls")
    assert isinstance(tls, dict) and tls["enable_mtls"] is True
    role = name.removesuffix("-secure")
    expected = {"ca.pem", f"{role}.pem", f"{role}-key.pem"}
    paths = {value for value in tls.values() if isinstance(value, str) and value.endswith(".pem")}
    assert {Path(p).name for p in paths} == expected
    assert all(Path(p).parent == secure.INSTALLED_TLS_DIR for p in paths)


def _allowed(
    subject: str, message: str, flow: str, key: str, router: Path = CONFIG_DIR / "router-secure.json5"
) -> bool:
    """Does the router's policy let `subject` send (ingress) or receive (egress) `message` on `key`?"""
    acl = config_json(router, "access_control")
    assert isinstance(acl, dict) and acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {rule["id"]: rule for rule in acl["rules"]}
    subjects = {s["id"] for s in acl["subjects"] if subject in s.get("cert_common_names", [])}
    for policy in acl["policies"]:
        if subjects.intersection(policy["subjects"]):
            for rule in (rules[r] for r in policy["rules"]):
                assert rule["permission"] == "allow"  # so any matching rule decides
                # As Zenoh decides: a rule applies to a message whose key its key expression includes.
                matches = any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rule["key_exprs"])
                if message in rule["messages"] and flow in rule["flows"] and matches:
                    return True
    return False


@pytest.mark.parametrize("key", ["cmd/setpoint", "cmd/arm", "cmd/mode"])
def test_policy_only_the_operator_may_put_commands(key: str) -> None:
    assert _allowed("operator", "put", "ingress", key)
    for subject in ("vehicle", "avatar", "router", "intruder"):
        assert not _allowed(subject, "put", "ingress", key), subject
    assert _allowed("vehicle", "put", "egress", key)  # and the vehicle receives them


@pytest.mark.parametrize("key", ["vehicle/pose", "vehicle/status", "arm/joints", "world/objects"])
def test_policy_only_the_vehicle_may_put_state_or_answer_queries(key: str) -> None:
    for message in ("put", "declare_queryable", "reply"):
        assert _allowed("vehicle", message, "ingress", key), message
        for subject in ("operator", "avatar", "intruder"):
            assert not _allowed(subject, message, "ingress", key), (subject, message)


def test_policy_the_avatar_only_subscribes_queries_and_announces_itself() -> None:
    acl = config_json(CONFIG_DIR / "router-secure.json5", "access_control")
    assert isinstance(acl, dict)
    rules = {rule["id"]: rule for rule in acl["rules"]}
    (avatar_policy,) = [p for p in acl["policies"] if p["subjects"] == ["avatar"]]

    def clock_only(rule: dict[str, list[str]]) -> bool:  # every host answers time-of-day queries
        return all(key.startswith("clock/") for key in rule["key_exprs"])

    sent = {m for r in avatar_policy["rules"] if "ingress" in rules[r]["flows"] and not clock_only(rules[r])
            for m in rules[r]["messages"]}  # fmt: skip
    assert sent == {"declare_subscriber", "query", "liveliness_token", "declare_liveliness_subscriber",
                    "liveliness_query"}  # fmt: skip
    assert not _allowed("avatar", "declare_queryable", "ingress", "vehicle/model")
    assert not _allowed("avatar", "put", "ingress", "cmd/setpoint")
    for key in ("vehicle/pose", "arm/joints", "vehicle/status"):
        assert _allowed("avatar", "put", "egress", key) and _allowed(
            "avatar", "declare_subscriber", "ingress", key
        )
    assert _allowed("avatar", "query", "ingress", "world/objects")
    assert _allowed("avatar", "reply", "egress", "world/objects")


def test_policy_the_operator_reads_exactly_what_the_pilot_s_page_draws() -> None:
    streams = [t.KEY for t in (VehiclePose, ArmJoints, WorldObjects, VehicleStatus)]
    queries = [t.KEY for t in (RobotModel, WorldDescription)]
    for key in streams:
        assert _allowed("operator", "declare_subscriber", "ingress", key), key
        assert _allowed("operator", "put", "egress", key), key
        assert not _allowed("operator", "query", "ingress", key), key
    for key in queries:
        assert _allowed("operator", "query", "ingress", key), key
        assert _allowed("operator", "reply", "egress", key), key
        assert not _allowed("operator", "declare_subscriber", "ingress", key), key
    for key in ("vehicle/other", "arm/other", "world/other"):  # anything the page does not draw
        for message, flow in [("declare_subscriber", "ingress"), ("query", "ingress"), ("put", "egress")]:
            assert not _allowed("operator", message, flow, key), (key, message)
    for key in (*streams, *queries):  # and it sees no one's interest in state, nor serves it
        for message in ("declare_subscriber", "declare_queryable", "query"):
            assert not _allowed("operator", message, "egress", key), (key, message)
    assert not _allowed("operator", "declare_subscriber", "ingress", "cmd/setpoint")  # sends, not reads
    assert _allowed("operator", "declare_subscriber", "egress", "cmd/setpoint")  # sees the sim take them


@pytest.mark.parametrize("role", ["sim-host", "operator-host", "avatar-host"])
def test_policy_every_host_announces_only_its_own_role_and_sees_all(role: str) -> None:
    subject = {"sim-host": "vehicle", "operator-host": "operator", "avatar-host": "avatar"}[role]
    assert _allowed(subject, "liveliness_token", "ingress", f"hosts/{role}/x")
    for other in {"sim-host", "operator-host", "avatar-host"} - {role}:
        assert not _allowed(subject, "liveliness_token", "ingress", f"hosts/{other}/x")
        assert _allowed(subject, "liveliness_token", "egress", f"hosts/{other}/x")
    assert _allowed(subject, "declare_liveliness_subscriber", "ingress", "hosts/**")
    assert not _allowed("intruder", "liveliness_token", "ingress", f"hosts/{role}/x")


def test_certificates_carry_the_names_the_policy_and_tls_check(tmp_path: Path) -> None:
    files = certs.create_all(tmp_path, ["192.0.2.10", "vehicle.example"])
    ca = x509.load_pem_x509_certificate(files[0].certificate.read_bytes())
    for issued, name in zip(files[1:], [certs.ROUTER_NAME, *certs.HOST_NAMES], strict=True):
        certificate = x509.load_pem_x509_certificate(issued.certificate.read_bytes())
        certificate.verify_directly_issued_by(ca)
        assert certificate.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        usages = certificate.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert (ExtendedKeyUsageOID.SERVER_AUTH in usages) == (name == certs.ROUTER_NAME)
        assert stat.S_IMODE(issued.private_key.stat().st_mode) == 0o600
    router = x509.load_pem_x509_certificate(files[1].certificate.read_bytes())
    names = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "vehicle.example" in names.get_values_for_type(x509.DNSName)
    assert {str(a) for a in names.get_values_for_type(x509.IPAddress)} >= {"192.0.2.10", "127.0.0.1"}


def test_certificate_tool_refuses_to_replace_a_ca_and_rotates_one_certificate(tmp_path: Path) -> None:
    certs.create_all(tmp_path, ["192.0.2.10"])
    with pytest.raises(FileExistsError, match="issue NAME"):
        certs.create_all(tmp_path, ["192.0.2.10"])
    before = x509.load_pem_x509_certificate((tmp_path / "operator.pem").read_bytes()).serial_number
    assert certs.main(["--dir", str(tmp_path), "issue", "operator"]) == 0
    after = x509.load_pem_x509_certificate((tmp_path / "operator.pem").read_bytes())
    assert after.serial_number != before
    with pytest.raises(ValueError, match="not valid"):
        certs.check_name("Operator!")


def test_certificate_tool_says_where_every_file_goes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert certs.main(["--dir", str(tmp_path), "init", "--router-address", "192.0.2.10"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"vehicle machine: ca.pem router.pem router-key.pem vehicle.pem vehicle-key.pem", out)
    ground = "ca.pem operator.pem operator-key.pem avatar.pem avatar-key.pem monitor.pem monitor-key.pem"
    assert f"ground machine: {ground}\n" in out
    assert "ca-key.pem offline" in out


def _unit_settings(path: Path) -> dict[str, str]:
    lines = [line for line in path.read_text().splitlines() if "=" in line and not line.startswith("#")]
    return dict(line.split("=", 1) for line in lines)


@pytest.mark.parametrize("unit", sorted(SYSTEMD_DIR.glob("*.service")), ids=lambda p: p.name)
def test_service_units_run_a_console_script_with_an_env_file_naming_a_shipped_config(unit: Path) -> None:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    settings = _unit_settings(unit)
    executable, *arguments = settings["ExecStart"].split()
    assert Path(executable).name in scripts
    assert arguments[:2] == ["--zenoh-config", "${ZENOH_CONFIG}"]
    environment = _unit_settings(SYSTEMD_DIR / Path(settings["EnvironmentFile"]).name)
    assert (CONFIG_DIR / Path(environment["ZENOH_CONFIG"]).name).is_file()
    for variable in re.findall(r"\$\{?([A-Z_]+)\}?", settings["ExecStart"]):
        assert variable in environment, variable
    assert settings["KillSignal"] == "SIGINT"
    if shutil.which("systemd-analyze"):
        result = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True)
        # The only complaint allowed: the project is not installed in /opt/aerial-avatar here.
        problems = [line for line in result.stderr.splitlines() if "is not executable" not in line]
        assert not problems, problems


def test_zenoh_router_routes_between_clients_and_stops_on_sigint(tmp_path: Path) -> None:
    port = free_tcp_port()
    router = start_host("zenoh-router", ["--listen", f"tcp/127.0.0.1:{port}"], tmp_path)
    try:
        assert router.wait_for_log(READY_MESSAGE, 30.0), router.log_text()
        sessions = []
        for _ in range(2):
            config = zenoh.Config()
            config.insert_json5("mode", '"client"')
            config.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
            sessions.append(zenoh.open(config))
        received: list[bytes] = []
        sessions[1].declare_subscriber("cmd/x", lambda sample: received.append(sample.payload.to_bytes()))
        assert wait_until(lambda: (sessions[0].put("cmd/x", b"hi"), bool(received))[1], 10.0, poll_s=0.1)
        for session in sessions:
            session.close()
    finally:
        assert router.stop() == 0, router.log_text()


def test_pingpong_measures_plain_and_secure_one_way_delays() -> None:
    results = pingpong.run(["plain", "secure"], samples=200, rounds=2)
    for layout in ("plain", "secure"):
        assert results[layout]["samples"] == 200
        assert 0 < results[layout]["p50_us"] <= results[layout]["p99_us"] < 1e6


def test_policy_the_monitor_watches_everything_and_puts_nothing() -> None:
    for key in ("cmd/setpoint", "cmd/arm", "vehicle/pose", "arm/joints", "world/objects"):
        assert _allowed("monitor", "declare_subscriber", "ingress", key), key
        assert _allowed("monitor", "put", "egress", key), key  # deliveries to it
        assert not _allowed("monitor", "put", "ingress", key), key
    assert not _allowed("monitor", "declare_queryable", "ingress", "vehicle/model")
    assert not _allowed("monitor", "liveliness_token", "ingress", "hosts/sim-host/fake")


def test_committed_secure_configs_are_the_generator_s_output(tmp_path: Path) -> None:
    written = secure.write_configs(tmp_path, secure.Fleet(), secure.INSTALLED_TLS_DIR, secure.Network())
    for path in [written.router, *written.hosts[""].values()]:
        committed = CONFIG_DIR / path.name
        assert committed.read_text() == path.read_text(), (
            f"{committed} differs from deploy/secure.py's output: regenerate it with "
            "aerial-avatar-certs configs --out deploy/zenoh --tls-dir /etc/aerial-avatar/tls"
        )


@pytest.mark.parametrize("role", ["sim-host", "operator-host", "avatar-host"])
def test_policy_a_host_answers_clock_queries_under_its_own_role_only(role: str) -> None:
    subject = {"sim-host": "vehicle", "operator-host": "operator", "avatar-host": "avatar"}[role]
    for message in ("declare_queryable", "reply"):
        assert _allowed(subject, message, "ingress", f"clock/{role}/x"), message
        for other in {"sim-host", "operator-host", "avatar-host", "teleop-bench"} - {role}:
            assert not _allowed(subject, message, "ingress", f"clock/{other}/x"), (other, message)
        assert not _allowed(subject, message, "ingress", "clock/**")  # a reply on the query's wildcard
    for asked in ("clock/**", "clock/sim-host/*", "clock/operator-host/x"):
        assert _allowed(subject, "query", "ingress", asked)
        assert _allowed(subject, "query", "egress", asked)  # its queryable hears queries on every key


def test_policy_the_monitor_only_asks_the_time() -> None:
    assert _allowed("monitor", "query", "ingress", "clock/**")
    assert _allowed("monitor", "reply", "egress", "clock/sim-host/x")
    for message in ("declare_queryable", "reply"):
        assert not _allowed("monitor", message, "ingress", "clock/teleop-bench/x")
        assert not _allowed("monitor", message, "ingress", "clock/sim-host/x")


def test_policy_for_a_fleet_binds_every_certificate_to_its_vehicle(tmp_path: Path) -> None:
    fleet = secure.Fleet(("fleet/a", "fleet/b"))
    router = secure.write_configs(tmp_path, fleet, tmp_path, secure.Network()).router
    zenoh.Config.from_file(str(router))  # Zenoh takes it

    def allowed(subject: str, message: str, flow: str, key: str) -> bool:
        return _allowed(subject, message, flow, key, router)

    for mine, other in (("fleet/a", "fleet/b"), ("fleet/b", "fleet/a")):
        assert allowed(f"operator@{mine}", "put", "ingress", f"{mine}/cmd/setpoint")
        assert not allowed(f"operator@{other}", "put", "ingress", f"{mine}/cmd/setpoint")
        for message, key in [
            ("put", "vehicle/pose"),
            ("declare_queryable", "vehicle/model"),
            ("liveliness_token", "hosts/sim-host/x"),
            ("reply", "clock/sim-host/x"),
        ]:
            assert allowed(f"vehicle@{mine}", message, "ingress", f"{mine}/{key}"), (mine, key)
            assert not allowed(f"vehicle@{other}", message, "ingress", f"{mine}/{key}"), (other, key)
        for role in ("vehicle", "operator", "avatar", "monitor"):  # presence and clock under the namespace
            assert allowed(f"{role}@{mine}", "declare_liveliness_subscriber", "ingress", f"{mine}/hosts/**")
            assert allowed(f"{role}@{mine}", "query", "ingress", f"{mine}/clock/**")
            assert not allowed(f"{role}@{mine}", "query", "ingress", f"{other}/clock/**")
    for name in ("vehicle", "operator", "avatar", "monitor"):  # a name without a vehicle has no rights
        assert not allowed(name, "put", "ingress", "fleet/a/cmd/setpoint")
        assert not allowed(name, "declare_liveliness_subscriber", "ingress", "fleet/a/hosts/**")


@pytest.mark.parametrize(
    ("namespaces", "reason"),
    [((), "at least one"), (("a", "a"), "twice"), (("a", "a/b"), "overlap"), (("", "a"), "overlap"),
     (("a/*",), "not valid")],
)  # fmt: skip
def test_fleet_refuses_vehicles_whose_keys_would_mix(namespaces: tuple[str, ...], reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        secure.Fleet(namespaces)


def test_certificate_tool_issues_per_vehicle_certificates_and_says_where_they_go(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flags = ["--vehicle", "fleet/a", "--vehicle", "fleet/b"]
    assert certs.main(["--dir", str(tmp_path), "init", "--router-address", "192.0.2.10", *flags]) == 0
    out = capsys.readouterr().out
    assert "router machine: ca.pem router.pem router-key.pem" in out
    assert "vehicle machine of fleet/a: ca.pem fleet/a/vehicle.pem fleet/a/vehicle-key.pem" in out
    assert "ground machine of fleet/b: ca.pem fleet/b/operator.pem fleet/b/operator-key.pem" in out
    for namespace in ("fleet/a", "fleet/b"):
        for role in certs.HOST_NAMES:
            certificate = x509.load_pem_x509_certificate((tmp_path / namespace / f"{role}.pem").read_bytes())
            assert certificate.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == (
                f"{role}@{namespace}"
            )
    assert not (tmp_path / "operator.pem").exists()
    assert certs.main(["--dir", str(tmp_path), "issue", "router", "--vehicle", "fleet/a",
                       "--router-address", "x"]) == 1  # fmt: skip
    assert "whole fleet" in capsys.readouterr().err


def test_certificate_tool_writes_configs_for_a_chosen_port_and_address(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    certs_dir, out = tmp_path / "certs", tmp_path / "zenoh"
    arguments = ["--dir", str(certs_dir), "configs", "--out", str(out), "--vehicle", "v1"]
    assert certs.main(arguments) == 1  # no certificates yet
    assert "init, with the same --vehicle list" in capsys.readouterr().err
    certs.create_all(certs_dir, ["127.0.0.1"], secure.Fleet(("v1",)))
    network = ["--port", "17447", "--listen-address", "127.0.0.1", "--router-address", "127.0.0.1"]
    assert certs.main([*arguments, *network]) == 0
    assert config_json(out / "router-secure.json5", "listen/endpoints") == ["tls/127.0.0.1:17447"]
    assert config_json(out / "v1" / "operator-secure.json5", "connect/endpoints") == ["tls/127.0.0.1:17447"]
    assert config_json(out / "v1" / "vehicle-secure.json5", "connect/endpoints") == ["tls/localhost:17447"]
    tls = config_json(out / "v1" / "monitor-secure.json5", "transport/link/tls")
    assert isinstance(tls, dict)
    assert tls["connect_certificate"] == str(certs_dir.resolve() / "v1" / "monitor.pem")
    assert certs.main([*arguments, "--port", "70000"]) == 1
    assert "not a TCP port" in capsys.readouterr().err


@pytest.mark.parametrize("key", ["vehicle/pose", "vehicle/status", "arm/joints", "world/objects"])
def test_policy_only_the_vehicle_keeps_the_state_caches_and_every_reader_may_ask_them(key: str) -> None:
    """Zenoh's advanced pub/sub under <key>/@adv/pub/<zid>/<eid>/_ (which `vehicle/**` does not
    include): the vehicle's heartbeats, cache queryable, replies and publisher token; the readers'
    heartbeat subscriptions, cache queries and publisher detection."""
    adv = f"{key}/@adv/pub/0123456789abcdef/7/_"
    assert not zenoh.KeyExpr("vehicle/**").includes(zenoh.KeyExpr(adv))
    for message in ("put", "declare_queryable", "reply", "liveliness_token"):
        assert _allowed("vehicle", message, "ingress", adv), message
        for subject in ("operator", "avatar", "monitor", "intruder"):
            assert not _allowed(subject, message, "ingress", adv), (subject, message)
    for subject in ("operator", "avatar", "monitor"):
        for message in ("declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"):
            assert _allowed(subject, message, "ingress", f"{key}/@adv/pub/**"), (subject, message)
        for message in ("put", "reply", "liveliness_token"):
            assert _allowed(subject, message, "egress", adv), (subject, message)
        assert _allowed(subject, "reply", "egress", key), subject  # the cache replies on the stream's key
    assert not _allowed("intruder", "query", "ingress", f"{key}/@adv/pub/**")
    assert not _allowed("operator", "query", "ingress", "vehicle/other/@adv/pub/**")
