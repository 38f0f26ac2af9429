"""Every default has one home: each host's flags take theirs from its config dataclasses.

Each parser is built as shipped, where its defaults must equal the configs' (and parse back into the
default config), and again with configs whose every default is changed, where the flags must follow:
a literal written back into a parser fails here even when it equals today's value. The limits the
operator shares with the vehicle are checked against the vehicle's own definitions. No Zenoh session.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from types import ModuleType
from typing import Any, TypeVar

import pytest

import avatar_host.cli as avatar_cli
import operator_host.daemon as operator_daemon
import operator_host.options as operator_options
import px4_bridge.cli as bridge_cli
import sim_host.cli as sim_cli
from avatar_host.daemon import AvatarConfig
from avatar_host.web_viewer import WebViewerConfig
from operator_host.config import OperatorConfig, WebConfig
from operator_host.limits import Limits
from operator_host.mapping import MappingConfig
from px4_bridge.bridge import BridgeConfig
from schemas import runtime, vehicle_limits
from sim_host.core import CoreConfig
from sim_host.daemon import SimConfig
from sim_host.mavlink.frames import Home
from sim_host.mavlink.link import MavlinkConfig
from sim_host.physics import default_urdf
from sim_host.safety import SafetyConfig
from sim_host.scenarios import SCENARIOS
from teleop_bench import cli as teleop_cli

C = TypeVar("C")


def changed(config: C) -> C:
    """`config` with each of its numbers, switches and tuples of numbers changed (not the configs in it)."""
    changes: dict[str, Any] = {}
    for field in dataclasses.fields(config):  # type: ignore[arg-type]
        value = getattr(config, field.name)
        if isinstance(value, bool):
            changes[field.name] = not value
        elif isinstance(value, int | float):
            changes[field.name] = value * 2 + 1
        elif isinstance(value, tuple) and value and all(isinstance(v, float) for v in value):
            changes[field.name] = tuple(v + 0.5 for v in value)
    return dataclasses.replace(config, **changes)  # type: ignore[type-var]


def flag_defaults(parser: argparse.ArgumentParser) -> dict[str, Any]:
    return vars(parser.parse_args([]))


def action(parser: argparse.ArgumentParser, dest: str) -> argparse.Action:
    return next(a for a in parser._actions if a.dest == dest)


# schemas/runtime.py's flags, the same on every host (the Zenoh session's, the log's).
COMMON_FLAGS = {"mode", "connect", "listen", "zenoh_config", "no_multicast_scouting", "namespace"}
COMMON_FLAGS |= {"host_id", "log_level"}


def assert_flags(parser: argparse.ArgumentParser, expected: dict[str, Any]) -> None:
    defaults = flag_defaults(parser)
    wrong = {dest: (defaults[dest], value) for dest, value in expected.items() if defaults[dest] != value}
    assert not wrong, f"flag default != config default (dest: (flag, config)): {wrong}"
    unchecked = {
        dest: value
        for dest, value in defaults.items()
        if dest not in expected and dest not in COMMON_FLAGS and value not in (None, False, [], "")
    }
    assert not unchecked, f"flags with a default not compared with a config here: {unchecked}"


def same_named(config: object, *names: str) -> dict[str, Any]:
    """The flags whose dest is the name of the config's field they default to."""
    return {name: getattr(config, name) for name in names}


def numbers_in(text: str | None, values: list[float]) -> bool:
    return text is not None and " ".join(f"{v:g}" for v in values) in text


# --- sim-host ---


def sim_flags(config: SimConfig) -> dict[str, Any]:
    core, safety = config.core, config.core.safety
    mavlink = config.mavlink or MavlinkConfig()
    home = mavlink.home
    return {
        "mavlink": config.mavlink is not None,
        "mavlink_api": mavlink.api_address,
        "mavlink_gcs": mavlink.gcs_address,
        "home": f"{home.latitude_deg},{home.longitude_deg},{home.altitude_m}",
        **same_named(safety, "commander_silence_s"),
        **same_named(core, "physics_rate_hz"),
        **same_named(config, "state_rate_hz", "status_rate_hz", "objects_rate_hz", "fast", "scenario"),
        **same_named(config, "realtime_priority", "max_command_age_s", "command_budget_s"),
        **same_named(safety, "setpoint_timeout_s", "hold_before_land_s", "disarm_after_touchdown_s"),
        "duration": config.duration_s,
        "start_position": list(core.start_position_enu_m),
        "geofence": [*safety.geofence_min_enu_m, *safety.geofence_max_enu_m],
    }


def changed_sim_config() -> SimConfig:
    core = dataclasses.replace(changed(CoreConfig()), safety=changed(SafetyConfig()))
    mavlink = MavlinkConfig("192.168.7.2:14541", "192.168.7.3:14551", Home(10.5, -20.25, 100.0))
    return dataclasses.replace(
        changed(SimConfig()), core=core, scenario=sorted(SCENARIOS)[0], duration_s=12.5, mavlink=mavlink
    )


def test_sim_flags_default_to_the_sim_config() -> None:
    assert_flags(sim_cli.build_parser(), sim_flags(SimConfig()))


def test_sim_default_flags_give_the_default_config() -> None:
    built = sim_cli.config_from(sim_cli.build_parser().parse_args([]))
    default = SimConfig()
    assert dataclasses.replace(built, core=default.core) == default
    assert built.core.safety == default.core.safety
    take = ("physics_rate_hz", "start_position_enu_m", "urdf_path", "world_path")
    assert [getattr(built.core, n) for n in take] == [getattr(default.core, n) for n in take]


# --- px4-bridge ---


def test_bridge_flags_default_to_the_bridge_config() -> None:
    config = BridgeConfig()
    expected = {**same_named(config, *(f.name for f in dataclasses.fields(config)))}
    assert_flags(bridge_cli.build_parser(), expected)
    assert runtime.from_flags(BridgeConfig, bridge_cli.build_parser().parse_args([])) == config


def test_bridge_flags_follow_a_changed_config(monkeypatch: pytest.MonkeyPatch) -> None:
    config = dataclasses.replace(changed(BridgeConfig()), px4_url="serial:///dev/ttyUSB0:921600")
    monkeypatch.setattr(bridge_cli, "BridgeConfig", lambda: config)
    assert_flags(bridge_cli.build_parser(), same_named(config, *(f.name for f in dataclasses.fields(config))))


# --- operator-host ---


def operator_flags(config: OperatorConfig) -> dict[str, Any]:
    mapping, limits, web = config.mapping, config.mapping.limits, config.web
    return {
        **same_named(config, "input", "rate_hz", "wait_for_vehicle_s", "gamepad_index", "own_schedule"),
        **same_named(web, "https", "certificate", "private_key"),
        "web_host": web.host,
        "web_port": web.port,
        "web_modules": web.modules,
        "scale": mapping.translation_scale,
        "pilot_heading_deg": math.degrees(mapping.pilot_heading_rad),
        "controller_yaw": mapping.yaw_from_controller,
        "input_stale_s": mapping.stale_after_s,
        **same_named(limits, "max_speed_mps", "max_acceleration_mps2"),
        "geofence": [*limits.geofence_min_enu_m, *limits.geofence_max_enu_m],
    }


def changed_operator_config() -> OperatorConfig:
    mapping = dataclasses.replace(changed(MappingConfig()), limits=changed(Limits()), pilot_heading_rad=0.5)
    return dataclasses.replace(
        changed(OperatorConfig()), input="keyboard", web=changed(WebConfig()), mapping=mapping
    )


def test_operator_flags_default_to_the_operator_config() -> None:
    assert_flags(operator_daemon.build_parser(), operator_flags(OperatorConfig()))


def test_operator_default_flags_give_the_default_mapping() -> None:
    parser = operator_daemon.build_parser()
    scripted = operator_options.mapping_config(parser.parse_args([]))
    assert scripted == dataclasses.replace(MappingConfig(), frozen_pose_s=None)  # no frozen poses
    assert operator_options.mapping_config(parser.parse_args(["--input", "webxr"])) == MappingConfig()


@pytest.mark.parametrize(
    ("build_parser", "flags", "changed_config", "modules", "config_class"),
    [
        (sim_cli.build_parser, sim_flags, changed_sim_config, (sim_cli,), "SimConfig"),
        (
            operator_daemon.build_parser,
            operator_flags,
            changed_operator_config,
            (operator_daemon, operator_options),
            "OperatorConfig",
        ),
    ],
    ids=["sim-host", "operator-host"],
)
def test_flags_follow_a_changed_config(
    monkeypatch: pytest.MonkeyPatch,
    build_parser: Callable[[], argparse.ArgumentParser],
    flags: Callable[[Any], dict[str, Any]],
    changed_config: Callable[[], object],
    modules: tuple[ModuleType, ...],
    config_class: str,
) -> None:
    """sim-host's and operator-host's flags, each from one config (read in `modules`), follow it; so
    does the geofence their help states."""
    config = changed_config()
    for module in modules:
        monkeypatch.setattr(module, config_class, lambda: config)
    parser = build_parser()
    assert_flags(parser, flags(config))
    fence = flags(config)["geofence"]
    assert numbers_in(action(parser, "geofence").help, fence), "the help states the config's fence"


# --- avatar-host ---


def avatar_flags(config: AvatarConfig, web: WebViewerConfig) -> dict[str, Any]:
    return {
        "stale_after_s": config.stale_after_s,
        "trail_points": config.trail_points,
        "stats_json": config.stats_json,
        "log_window_ms": config.log_window_s * 1e3,
        "plot_window_ms": config.plot_window_s * 1e3,
        "web_host": web.host,
        "web_memory_limit": web.memory_limit,
        "web_draw_rate_hz": web.draw_rate_hz,
    }


def test_avatar_flags_default_to_the_avatar_config() -> None:
    parser = avatar_cli.build_parser()
    assert_flags(parser, avatar_flags(AvatarConfig(), WebViewerConfig()))
    assert action(parser, "serve_web").const == WebViewerConfig().port


def test_avatar_flags_follow_a_changed_config(monkeypatch: pytest.MonkeyPatch) -> None:
    config, web = changed(AvatarConfig()), changed(WebViewerConfig())
    monkeypatch.setattr(avatar_cli, "AvatarConfig", lambda: config)
    monkeypatch.setattr(avatar_cli, "WebViewerConfig", lambda: web)
    parser = avatar_cli.build_parser()
    assert_flags(parser, avatar_flags(config, web))
    serve = action(parser, "serve_web")
    assert serve.const == web.port and str(web.port) in (serve.help or "")


def test_avatar_default_flags_give_the_default_config() -> None:
    assert avatar_cli.avatar_config(avatar_cli.build_parser().parse_args([])) == AvatarConfig()


# --- what the hosts share ---


def test_the_vehicle_limits_are_the_sims_and_the_operators_stay_inside_them() -> None:
    safety, limits = SafetyConfig(), Limits()
    assert safety.geofence_min_enu_m == vehicle_limits.GEOFENCE_MIN_ENU_M
    assert safety.geofence_max_enu_m == vehicle_limits.GEOFENCE_MAX_ENU_M
    assert safety.max_speed_mps == vehicle_limits.MAX_SPEED_MPS
    assert limits.max_speed_mps <= vehicle_limits.MAX_SPEED_MPS
    inside = zip(
        safety.geofence_min_enu_m,
        limits.geofence_min_enu_m,
        limits.geofence_max_enu_m,
        safety.geofence_max_enu_m,
        strict=True,
    )
    assert all(a < b < c < d for a, b, c, d in inside)


def test_the_shared_joint_ranges_are_the_urdfs() -> None:
    joints = {joint.get("name"): joint.find("limit") for joint in ET.parse(default_urdf()).iter("joint")}
    for name, (low, high) in (
        ("arm_pitch", vehicle_limits.ARM_PITCH_RANGE_RAD),
        ("wrist", vehicle_limits.WRIST_RANGE_RAD),
    ):
        limit = joints[name]
        assert limit is not None
        assert (float(limit.get("lower", "nan")), float(limit.get("upper", "nan"))) == (low, high), name


# --- the benchmarks start the hosts at the hosts' own defaults ---


def test_teleop_bench_starts_the_hosts_at_their_own_default_rates() -> None:
    parser = teleop_cli.build_parser()
    for mode in ("local", "two-hosts", "soak"):
        args = parser.parse_args([mode])
        sim = SimConfig()
        assert (args.physics_rate_hz, args.state_rate_hz) == (sim.core.physics_rate_hz, sim.state_rate_hz)
        assert args.command_rate_hz == OperatorConfig().rate_hz
        assert args.floor_rate_hz == sim.state_rate_hz  # the floor carries the state keys' load
