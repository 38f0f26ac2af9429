"""The viewer layout sent at start: the scene, a view that follows the vehicle, the onboard camera,
the time series and the event log."""

from __future__ import annotations

import rerun.blueprint as rrb

from avatar_host import scene
from avatar_host.robot import BASE_ENTITY, ROBOT_PREFIX

HIDE_COLLISIONS = f"- /{ROBOT_PREFIX}/collision_geometries/**"


def blueprint() -> rrb.Blueprint:
    world = rrb.Spatial3DView(name="World", origin="/", contents=["+ /**", HIDE_COLLISIONS, "- /plots/**"])
    follow = rrb.Spatial3DView(
        name="Following the vehicle",
        origin="/",
        contents=["+ /**", HIDE_COLLISIONS, "- /plots/**"],
        eye_controls=rrb.EyeControls3D(tracking_entity=f"/{BASE_ENTITY}"),
    )
    camera = rrb.Spatial2DView(
        name="Onboard camera", origin=f"/{scene.CAMERA}", contents=["+ /**", HIDE_COLLISIONS]
    )
    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            name="Position vs setpoint (m)",
            origin="/plots",
            contents=[f"+ /{scene.POSITION_PLOT}", f"+ /{scene.SETPOINT_PLOT}"],
        ),
        rrb.TimeSeriesView(name="Attitude (deg)", origin=f"/{scene.ATTITUDE_PLOT}"),
        rrb.TimeSeriesView(
            name="Joints vs commands (rad)",
            origin="/plots",
            contents=[f"+ /{scene.JOINTS_PLOT}", f"+ /{scene.JOINT_COMMANDS_PLOT}"],
        ),
        rrb.TimeSeriesView(name="Delay per key (ms)", origin="/delay_ms"),
        rrb.TimeSeriesView(name="Rate (Hz) and gaps", origin="/", contents=["+ /rate_hz/**", "+ /gaps/**"]),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(world, rrb.Horizontal(follow, camera), row_shares=[3, 2]),
            rrb.Vertical(plots, rrb.TextLogView(name="Events", origin=f"/{scene.EVENTS}"), row_shares=[4, 1]),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
