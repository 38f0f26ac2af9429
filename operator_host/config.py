"""operator-host's settings: the one place each default of its flags lives.

The mapping's (scale, heading, staleness) are MappingConfig's (mapping.py), and the setpoint limits
in it Limits' (limits.py); the headset page's server and the host's own are here. A light module:
the flags are built from it without loading the page's server (aiohttp) or the TLS code
(cryptography).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from operator_host.ingest import GateLimits
from operator_host.mapping import MappingConfig

INPUTS = ("script", "webxr", "gamepad", "keyboard", "replay")


def default_tls_directory() -> Path:
    return Path.home() / ".local" / "state" / "aerial-avatar" / "webxr-tls"


@dataclass(frozen=True, slots=True)
class WebConfig:
    """The headset page's server (operator_host/webxr.py)."""

    host: str = "127.0.0.1"
    port: int = 8080  # 0: any free port
    https: bool = False
    certificate: Path | None = None  # with https: your own; default: a self-signed one, made once
    private_key: Path | None = None
    tls_directory: Path = field(default_factory=default_tls_directory)
    gate: GateLimits = field(default_factory=GateLimits)
    modules: Path | None = None  # node_modules with three.js and urdf-loader; None: find_web_modules()
    page_settings: dict[str, object] = field(default_factory=dict)  # sent in operator/status


@dataclass(frozen=True, slots=True)
class OperatorConfig:
    input: str = "script"  # one of INPUTS
    rate_hz: float = 50.0  # the command stream's
    wait_for_vehicle_s: float = 60.0  # give up when no vehicle is online for this long
    own_schedule: bool = False  # True: commands not timed to the sim's tick (operator_host/phase.py)
    gamepad_index: int = 0
    web: WebConfig = field(default_factory=WebConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
