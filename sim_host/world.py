"""The world description: static scenery, movable objects and zones, read from a TOML file.

World ENU in metres. Pure: parsing and validation only; physics.py builds the bodies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from schemas.messages import SHAPES
from schemas.runtime import parse_toml, read_file

_BODY_KEYS = {"name", "shape", "size_m", "position_enu_m", "yaw_rad", "mass_kg", "color_rgb", "graspable"}
_ZONE_KEYS = {"name", "center_enu_m", "size_m", "color_rgb"}


class WorldError(ValueError):
    """A world file that cannot be used; the message names the entry and the field."""


@dataclass(frozen=True, slots=True)
class Body:
    name: str
    shape: str  # "box": size = x, y, z extents; "cylinder": size = diameter, diameter, height
    size_m: tuple[float, float, float]
    position_enu_m: tuple[float, float, float]
    yaw_rad: float
    mass_kg: float  # 0 = static
    color_rgb: tuple[int, int, int]
    graspable: bool

    @property
    def movable(self) -> bool:
        return self.mass_kg > 0


@dataclass(frozen=True, slots=True)
class Zone:
    name: str
    center_enu_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    color_rgb: tuple[int, int, int]

    def contains(self, position_enu_m: tuple[float, float, float]) -> bool:
        """Whether a point lies inside the zone's footprint (x, y)."""
        return all(
            abs(position_enu_m[axis] - self.center_enu_m[axis]) <= self.size_m[axis] / 2 for axis in (0, 1)
        )


@dataclass(frozen=True, slots=True)
class World:
    name: str
    bodies: tuple[Body, ...]
    zones: tuple[Zone, ...]

    def body(self, name: str) -> Body:
        return next(b for b in self.bodies if b.name == name)

    def zone(self, name: str) -> Zone:
        return next(z for z in self.zones if z.name == name)


def _vector(raw: object, where: str, positive: bool = False) -> tuple[float, float, float]:
    if not isinstance(raw, list) or len(raw) != 3:
        raise WorldError(f"{where}: expected 3 numbers")
    values = []
    for item in raw:
        if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(item):
            raise WorldError(f"{where}: {item!r} is not a finite number")
        if positive and item <= 0:
            raise WorldError(f"{where}: sizes must be positive, got {item}")
        values.append(float(item))
    return values[0], values[1], values[2]


def _color(raw: object, where: str) -> tuple[int, int, int]:
    if (
        not isinstance(raw, list)
        or len(raw) != 3
        or not all(isinstance(c, int) and 0 <= c <= 255 for c in raw)
    ):
        raise WorldError(f"{where}: expected [r, g, b] integers 0-255")
    return raw[0], raw[1], raw[2]


def _check_keys(raw: dict[str, object], known: set[str], where: str) -> None:
    unknown = set(raw) - known
    if unknown:
        raise WorldError(f"{where}: unknown field(s) {sorted(unknown)}")
    if not isinstance(raw.get("name"), str) or not raw["name"]:
        raise WorldError(f"{where}: name must be a non-empty string")


def _body(raw: dict[str, object], where: str) -> Body:
    _check_keys(raw, _BODY_KEYS, where)
    shape = raw.get("shape", "box")
    if shape not in SHAPES:
        raise WorldError(f"{where}.shape: '{shape}' is not one of {list(SHAPES)}")
    mass = raw.get("mass_kg", 0.0)
    if isinstance(mass, bool) or not isinstance(mass, int | float) or not 0 <= mass < 1000:
        raise WorldError(f"{where}.mass_kg: must be a number in [0, 1000)")
    yaw = raw.get("yaw_rad", 0.0)
    if isinstance(yaw, bool) or not isinstance(yaw, int | float) or not math.isfinite(yaw):
        raise WorldError(f"{where}.yaw_rad: must be a finite number")
    return Body(
        str(raw["name"]),
        str(shape),
        _vector(raw.get("size_m"), f"{where}.size_m", positive=True),
        _vector(raw.get("position_enu_m"), f"{where}.position_enu_m"),
        float(yaw),
        float(mass),
        _color(raw.get("color_rgb", [128, 128, 128]), f"{where}.color_rgb"),
        bool(raw.get("graspable", False)),
    )


def _zone(raw: dict[str, object], where: str) -> Zone:
    _check_keys(raw, _ZONE_KEYS, where)
    return Zone(
        str(raw["name"]),
        _vector(raw.get("center_enu_m"), f"{where}.center_enu_m"),
        _vector(raw.get("size_m"), f"{where}.size_m", positive=True),
        _color(raw.get("color_rgb", [60, 200, 60]), f"{where}.color_rgb"),
    )


def parse_world(text: str, source: str = "<world>") -> World:
    document = parse_toml(text, source, WorldError)
    bodies = tuple(_body(raw, f"{source}: body {i + 1}") for i, raw in enumerate(document.get("body", [])))
    zones = tuple(_zone(raw, f"{source}: zone {i + 1}") for i, raw in enumerate(document.get("zone", [])))
    names = [b.name for b in bodies] + [z.name for z in zones]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise WorldError(f"{source}: names must be unique, repeated: {duplicates}")
    return World(str(document.get("name", Path(source).stem)), bodies, zones)


def default_world_path() -> Path:
    return Path(str(resources.files("sim_host") / "worlds" / "default.toml"))


def load_world(path: Path) -> World:
    return parse_world(read_file(path, "world", WorldError), str(path))
