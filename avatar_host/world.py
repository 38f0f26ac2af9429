"""The static world (scenery, zones) from world/description, and the live poses of movable objects."""

from __future__ import annotations

import rerun as rr

from avatar_host.columns import Columns
from schemas import Header, WorldBody, WorldDescription, WorldObjects

SCENERY = "world/scenery"
ZONES = "world/zones"
OBJECTS = "world/objects"
# Every moving transform of the scene, a row each, placed by its named parent and child frames: the
# vehicle's (world → base link), each moving joint's (parent → child link), each object's (world →
# object). One entity, so one sim tick's scene goes as one chunk.
FRAMES_ENTITY = "world/frames"
WORLD_FRAME = "tf#/world"  # the implicit frame of the "world" entity, where the scenery lives


def object_entity(name: str) -> str:
    return f"{OBJECTS}/{name}"


def object_frame(name: str) -> str:
    """The named frame an object's shape is drawn in (moved by its rows on FRAMES_ENTITY)."""
    return f"object/{name}"


def _shape(body: WorldBody, center: tuple[float, ...]) -> rr.Boxes3D | rr.Cylinders3D:
    color = [int(c) for c in body.color_rgb]
    if body.shape == "cylinder":
        return rr.Cylinders3D(
            lengths=[body.size_m[2]],
            radii=[body.size_m[0] / 2],
            centers=[center],
            colors=[color],
            fill_mode="solid",
        )
    return rr.Boxes3D(
        centers=[center], half_sizes=[[s / 2 for s in body.size_m]], colors=[color], fill_mode="solid"
    )


def log_world(rec: rr.RecordingStream, world: WorldDescription) -> None:
    """Static scenery at its place, movable objects as shapes under their own (moving) entity."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        f"{SCENERY}/ground",
        rr.Boxes3D(
            centers=[[0.0, 0.0, -0.005]],
            half_sizes=[[15.0, 15.0, 0.005]],
            colors=[[90, 110, 90]],
            fill_mode="solid",
        ),
        static=True,
    )
    for body in world.bodies:
        if body.mass_kg > 0:
            frame = object_frame(body.name)
            rec.log(
                object_entity(body.name),
                _shape(body, (0.0, 0.0, 0.0)),
                rr.CoordinateFrame(frame),
                static=True,
            )
            start = rr.Transform3D(
                translation=body.position_enu_m, parent_frame=WORLD_FRAME, child_frame=frame
            )
            rec.log(FRAMES_ENTITY, start)
        else:
            rec.log(f"{SCENERY}/{body.name}", _shape(body, body.position_enu_m), static=True)
    for zone in world.zones:
        color = [int(c) for c in zone.color_rgb] + [140]
        rec.log(
            f"{ZONES}/{zone.name}",
            rr.Boxes3D(
                centers=[zone.center_enu_m],
                half_sizes=[[s / 2 for s in zone.size_m]],
                colors=[color],
                fill_mode="solid",
                labels=[zone.name],
            ),
            static=True,
        )


def batch_objects(columns: Columns, header: Header, objects: WorldObjects, now_ns: int) -> None:
    """Each movable object's pose, as a row of the batched columns."""
    for pose in objects.objects:
        pose_m = (*pose.position_enu_m, *pose.orientation_xyzw)
        columns.transform(
            FRAMES_ENTITY, header.stamp_ns, pose_m, (WORLD_FRAME, object_frame(pose.name)), now_ns
        )
