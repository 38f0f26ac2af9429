"""deploy/README.md's troubleshooting table, reproduced: what a client and the router really print.

One secure router on loopback (configs and certificates from aerial-avatar-certs, no root needed);
aerial-avatar-check dials it with each broken setup, and the messages the table quotes must be in
its output and in the router's log.
"""

from __future__ import annotations

import datetime
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import wait_until

from deploy import certs, secure
from deploy.router import READY_MESSAGE
from harness.deployment import START_TIMEOUT_S
from harness.hosts import BIN_DIR, HostProcess, start_host
from schemas.ports import free_tcp_port

README = Path(__file__).resolve().parent.parent / "deploy" / "README.md"
CHECK_TIMEOUT_S = 2.0
OPEN_FILE_HINT = "Hint: increase the system open file limit"
NOW = datetime.datetime.now(datetime.UTC)


@dataclass(frozen=True)
class Case:
    client_says: str
    router_says: str


# What each broken setup makes the client and the router print (the table quotes both).
CASES = {
    "plain-tcp": Case("early eof", "InvalidContentType"),
    "expired": Case("received fatal alert: CertificateExpired", "certificate expired"),
    "not-yet-valid": Case("received fatal alert: CertificateExpired", "certificate not valid yet"),
    "client-of-another-ca": Case("received fatal alert: UnknownCA", "UnknownIssuer"),
    "trusts-another-ca": Case("invalid peer certificate: UnknownIssuer", "received fatal alert: UnknownCA"),
}


@dataclass
class Router:
    process: HostProcess
    port: int
    client_configs: dict[str, Path]


def client_configs(out: Path, avatar: Path, own: Path, other: Path) -> dict[str, Path]:
    """The avatar's config, with each broken certificate setup in turn."""
    swaps = {
        "expired": [("avatar.pem", "expired.pem"), ("avatar-key.pem", "expired-key.pem")],
        "not-yet-valid": [("avatar.pem", "future.pem"), ("avatar-key.pem", "future-key.pem")],
        "client-of-another-ca": [(f"{own}/avatar", f"{other}/avatar")],
        "trusts-another-ca": [(f"{own}/ca.pem", f"{other}/ca.pem")],
    }
    files = {"plain-tcp": out / "plain-tcp.json5"}
    files["plain-tcp"].write_text('{ mode: "client", scouting: { multicast: { enabled: false } } }')
    for name, replacements in swaps.items():
        text = avatar.read_text()
        for old, new in replacements:
            assert old in text, old
            text = text.replace(old, new)
        files[name] = out / f"{name}.json5"
        files[name].write_text(text)
    return files


@pytest.fixture(scope="module")
def router(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Router]:
    out = tmp_path_factory.mktemp("troubleshooting")
    own, other = out / "certs", out / "other-ca"
    certs.create_all(own, ["127.0.0.1"])
    certs.issue(own, "expired", valid_from=NOW - datetime.timedelta(days=10), days=1)
    certs.issue(own, "future", valid_from=NOW + datetime.timedelta(days=1), days=10)
    certs.create_ca(other, organisation="someone-else")  # a CA of another name: UnknownIssuer
    certs.issue(other, "avatar")
    port = free_tcp_port()
    network = secure.Network(port, "127.0.0.1", "127.0.0.1")
    configs = secure.write_configs(out / "zenoh", secure.Fleet(), own.resolve(), network)
    process = start_host("zenoh-router", ["--zenoh-config", str(configs.router)], out / "logs")
    try:
        assert process.wait_for_log(READY_MESSAGE, START_TIMEOUT_S), process.log_text()
        avatar = configs.hosts[""]["avatar"]
        yield Router(process, port, client_configs(out, avatar, own.resolve(), other.resolve()))
    finally:
        assert process.stop() == 0, process.log_text()


@pytest.mark.parametrize("name", list(CASES))
def test_troubleshooting_row_is_what_client_and_router_print(router: Router, name: str) -> None:
    scheme = "tcp" if name == "plain-tcp" else "tls"
    before = len(router.process.log_text())
    command = [str(BIN_DIR / "aerial-avatar-check"), "--zenoh-config", str(router.client_configs[name])]
    command += ["--connect", f"{scheme}/127.0.0.1:{router.port}", "--timeout-s", str(CHECK_TIMEOUT_S)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=START_TIMEOUT_S + 30.0)
    assert result.returncode == 2, result  # cannot open the session at all
    case = CASES[name]
    printed = result.stdout + result.stderr  # Zenoh's warnings go to stdout, the tool's error to stderr
    assert case.client_says in printed, printed

    def router_said() -> str:
        return router.process.log_text()[before:]

    assert wait_until(lambda: case.router_says in router_said(), START_TIMEOUT_S, poll_s=0.05), router_said()
    assert OPEN_FILE_HINT in router_said()  # Zenoh's hint on every refused handshake, whatever the cause
    table = README.read_text()
    for text in (case.client_says, case.router_says, OPEN_FILE_HINT.removeprefix("Hint: ")):
        assert text in table, f"deploy/README.md's troubleshooting table does not quote '{text}'"
