"""The world description as a wire message (what the sim answers on world/description)."""

from __future__ import annotations

from schemas import WorldBody, WorldDescription, WorldZone
from sim_host.world import World


def world_message(world: World) -> WorldDescription:
    bodies = tuple(
        WorldBody(
            b.name,
            b.shape,
            b.size_m,
            b.position_enu_m,
            b.yaw_rad,
            b.mass_kg,
            tuple(float(c) for c in b.color_rgb),
            b.graspable,
        )
        for b in world.bodies
    )
    zones = tuple(
        WorldZone(z.name, z.center_enu_m, z.size_m, tuple(float(c) for c in z.color_rgb)) for z in world.zones
    )
    return WorldDescription(world.name[:64], bodies, zones)
