"""teleop-bench two-hosts: network namespaces and a veth pair (root only), cleaned up even on Ctrl-C."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
from pathlib import Path

import psutil
import pytest
from conftest import wait_until
from test_bench import HOPS, assert_ordered, run_bench

from harness import netns
from harness.hosts import BIN_DIR
from teleop_bench import cli

needs_root = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("ip") is None,
    reason="two-hosts creates network namespaces and a veth pair: needs root and iproute2",
)


def bench_namespaces(pid: int) -> list[str]:
    return [name for name in netns.listed() if netns.owner(name) == pid]


@needs_root
def test_two_hosts_measures_every_hop_across_the_veth_and_removes_its_namespaces(tmp_path: Path) -> None:
    figures, _ = run_bench(tmp_path, "two-hosts", "--duration", "5")
    assert figures["setup"]["mode"] == "two-hosts"
    for key in HOPS:
        hop = figures["hops"][key]
        assert_ordered(hop, key)
        # Publishers drop when congested: on this CPU-starved 2-core VM a stalled sender loses the odd
        # message across the veth (both the avatar and the probe see the gap). Loopback must lose none.
        assert hop["lost"] <= max(2, 0.01 * hop["count"]), key
    assert_ordered(figures["end_to_end"], "end_to_end")
    assert_ordered(figures["floor"], "floor")
    assert netns.stale() == []


@needs_root
def test_two_hosts_through_the_secure_layout_measures_every_hop(tmp_path: Path) -> None:
    """The TLS + access-control cost is measured with the same tool: every host behind the router,
    on mutual TLS with its own certificate, the probe on the read-only 'monitor' one."""
    figures, _ = run_bench(tmp_path, "two-hosts", "--layout", "secure", "--duration", "4")
    assert figures["setup"]["layout"] == "secure"
    for key in HOPS:
        hop = figures["hops"][key]
        assert hop["count"] > 0, key
        assert_ordered(hop, key)
        assert hop["lost"] <= max(2, 0.01 * hop["count"]), key
    assert_ordered(figures["end_to_end"], "end_to_end")
    router_log = (tmp_path / "logs" / "zenoh-router.log").read_text()
    assert "Traceback" not in router_log


@needs_root
def test_two_hosts_interrupted_stops_everything_and_removes_its_namespaces(tmp_path: Path) -> None:
    bench = subprocess.Popen(
        [str(BIN_DIR / "teleop-bench"), "two-hosts", "--duration", "30", "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        assert wait_until(lambda: (tmp_path / "probe.ready").exists(), 60.0), "the hosts did not start"
        assert len(bench_namespaces(bench.pid)) == 2
        parent = psutil.Process(bench.pid)
        # sim, pong, avatar, probe, then operator and ping once the probe is ready
        assert wait_until(lambda: len(parent.children(recursive=True)) >= 6, 30.0)
        children = parent.children(recursive=True)
        bench.send_signal(signal.SIGINT)
        assert bench.wait(60) == 130
    finally:
        if bench.poll() is None:
            bench.kill()
            bench.wait()
    assert bench_namespaces(bench.pid) == []
    assert [child.pid for child in children if child.is_running() and child.status() != "zombie"] == []


def test_two_hosts_without_root_says_it_needs_root(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert cli.main(["two-hosts", "--duration", "1"]) == 2
    assert "needs root" in capsys.readouterr().err
