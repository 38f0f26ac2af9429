"""The viewer layout sent at start: the scene, a view that follows the vehicle, the onboard camera,
the time series and the event log."""

from __future__ import annotations

import rerun.blueprint as rrb

from avatar_host import overlays
from avatar_host.robot import ROBOT_PREFIX

DEFAULT_ROBOT = "aerial_manipulator"  # the shipped model's name; the layout is sent again for another


def blueprint(robot_name: str = DEFAULT_ROBOT) -> rrb.Blueprint:
    robot = f"/{ROBOT_PREFIX}/{robot_name}"
    hide_collisions = f"- {robot}/collision_geometries/**"
    contents = ["+ /**", hide_collisions, "- /plots/**"]
    world = rrb.Spatial3DView(
        name="World",
        origin="/",
        contents=contents,
        eye_controls=rrb.EyeControls3D(
            position=[-2.5, -4.5, 3.5], look_target=[1.0, 1.0, 0.8], eye_up=[0, 0, 1]
        ),
    )
    follow = rrb.Spatial3DView(
        name="Following the vehicle",
        origin="/",
        contents=contents,
        eye_controls=rrb.EyeControls3D(
            tracking_entity=f"{robot}/visual_geometries/base_link",
            position=[-1.5, -1.5, 2.2],
            look_target=[0.0, 0.0, 1.2],
            eye_up=[0, 0, 1],
        ),
    )
    camera = rrb.Spatial2DView(
        name="Onboard camera", origin=f"/{overlays.CAMERA}", contents=["+ /**", hide_collisions]
    )
    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            name="Position vs setpoint (m)",
            origin="/plots",
            contents=[f"+ /{overlays.POSITION_PLOT}", f"+ /{overlays.SETPOINT_PLOT}"],
        ),
        rrb.TimeSeriesView(name="Attitude (deg)", origin=f"/{overlays.ATTITUDE_PLOT}"),
        rrb.TimeSeriesView(
            name="Joints vs commands (rad)",
            origin="/plots",
            contents=[f"+ /{overlays.JOINTS_PLOT}", f"+ /{overlays.JOINT_COMMANDS_PLOT}"],
        ),
        rrb.TimeSeriesView(
            name="Delay per key, and processing (ms)",
            origin="/",
            contents=["+ /delay_ms/**", f"+ /{overlays.PROCESSING_PLOT}"],
        ),
        rrb.TimeSeriesView(name="Rate (Hz) and gaps", origin="/", contents=["+ /rate_hz/**", "+ /gaps/**"]),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(world, rrb.Horizontal(follow, camera), row_shares=[3, 2]),
            rrb.Vertical(
                plots, rrb.TextLogView(name="Events", origin=f"/{overlays.EVENTS}"), row_shares=[4, 1]
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
