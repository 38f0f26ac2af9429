"""Shared fixtures: loopback Zenoh sessions with scouting off, the deploy/ launch helpers, and the
hypothesis profiles."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator

import pytest
import zenoh
from hypothesis import HealthCheck, settings

from schemas.ports import free_tcp_port
from schemas.runtime import ZenohOptions, zenoh_config


def loopback_options(port: int, listen: bool, namespace: str = "") -> ZenohOptions:
    endpoint = (f"tcp/127.0.0.1:{port}",)
    return ZenohOptions(
        connect=() if listen else endpoint,
        listen=endpoint if listen else (),
        multicast_scouting=False,
        namespace=namespace,
        host_id="test",
    )


# CI (CI=true) runs the same examples every time and keeps no example database, so a property
# cannot fail on one run and pass on the next; elsewhere each run tries new examples and replays
# the failures it saved in .hypothesis/. No deadline and no speed health check: the machine is
# shared, and the fuzz tests bound decode times themselves. HYPOTHESIS_PROFILE=thorough tries
# ten times as many examples (a few minutes).
_PROFILE = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("ci", _PROFILE, derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", _PROFILE)
settings.register_profile("thorough", _PROFILE, max_examples=3000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


@pytest.fixture
def port() -> int:
    return free_tcp_port()


@pytest.fixture
def session_pair(port: int) -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two real Zenoh peers on one loopback endpoint: the first listens, the second connects."""
    listener = zenoh.open(zenoh_config(loopback_options(port, listen=True)))
    connector = zenoh.open(zenoh_config(loopback_options(port, listen=False)))
    try:
        yield listener, connector
    finally:
        connector.close()
        listener.close()


def wait_until(condition: Callable[[], bool], timeout_s: float, poll_s: float = 0.01) -> bool:
    """Poll `condition` until it is true or the deadline passes; returns its last value."""
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(poll_s)
    return condition()
