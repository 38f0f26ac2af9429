"""Free TCP and UDP ports on this machine, for sessions and processes that a run starts side by side."""

from __future__ import annotations

import socket


def free_tcp_port() -> int:
    """A loopback TCP port nothing listens on now (the kernel's pick)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def free_udp_port() -> int:
    """A loopback UDP port nothing is bound to now (the kernel's pick): a MAVLink listener's."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def free_port_pair() -> int:
    """A port P with P+1 free too (avatar-host --serve-web P serves its data on P+1), on every address."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as first, socket.socket() as second:
            first.bind(("", 0))
            port: int = first.getsockname()[1]
            try:
                second.bind(("", port + 1))
            except (OSError, OverflowError):  # taken, or past 65535
                continue
            return port
