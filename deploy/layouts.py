"""The two-machine layouts (plain, routed, secure): which config each process uses.

harness/deployment.py starts a layout's processes on one machine (in network namespaces) to try it.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from deploy import secure

CONFIG_DIR = Path(str(resources.files("deploy") / "zenoh"))
PORT = secure.PORT


@dataclass(frozen=True, slots=True)
class Layout:
    """Config files (in deploy/zenoh/) of each process; the router, if any, runs on the vehicle machine."""

    name: str
    scheme: str  # what the ground machine dials: tcp or tls
    router: str | None
    vehicle: str
    operator: str
    avatar: str
    monitor: str  # read-only tools on the ground machine (teleop-bench's probe)


LAYOUTS = {
    "plain": Layout("plain", "tcp", None, "vehicle.json5", "ground.json5", "ground.json5", "ground.json5"),
    "routed": Layout(
        "routed",
        "tcp",
        "router.json5",
        "vehicle-routed.json5",
        "ground-routed.json5",
        "ground-routed.json5",
        "ground-routed.json5",
    ),
    "secure": Layout(
        "secure",
        "tls",
        "router-secure.json5",
        "vehicle-secure.json5",
        "operator-secure.json5",
        "avatar-secure.json5",
        "monitor-secure.json5",
    ),
}


def config_files(layout: Layout, out_dir: Path, certs_dir: Path | None) -> dict[str, Path]:
    """The layout's config files in out_dir: copies of the shipped ones, or for a TLS layout the
    secure configs generated for one vehicle (deploy/secure.py) reading certificates from certs_dir.

    Returns the file of each process: 'router' (if the layout has one), 'vehicle', 'operator',
    'avatar', 'monitor'.
    """
    if layout.scheme == "tls":
        if certs_dir is None:
            raise ValueError(f"layout '{layout.name}' needs certificates (aerial-avatar-certs init)")
        configs = secure.write_configs(out_dir, secure.Fleet(), certs_dir.resolve(), secure.Network())
        return {"router": configs.router, **configs.hosts[""]}
    out_dir.mkdir(parents=True, exist_ok=True)
    names = {
        "vehicle": layout.vehicle,
        "operator": layout.operator,
        "avatar": layout.avatar,
        "monitor": layout.monitor,
    }
    if layout.router is not None:
        names["router"] = layout.router
    files: dict[str, Path] = {}
    for process, name in names.items():
        files[process] = out_dir / name
        files[process].write_text((CONFIG_DIR / name).read_text())
    return files
