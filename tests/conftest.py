"""Shared fixtures: loopback Zenoh sessions with scouting off, and the deploy/ launch helpers."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
import zenoh

from deploy.launch import free_tcp_port
from schemas.cli import ZenohOptions, zenoh_config


def loopback_options(port: int, listen: bool, namespace: str = "") -> ZenohOptions:
    endpoint = (f"tcp/127.0.0.1:{port}",)
    return ZenohOptions(
        None,
        () if listen else endpoint,
        endpoint if listen else (),
        None,
        False,
        namespace,
        "test",
        "INFO",
    )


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
