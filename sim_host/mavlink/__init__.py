"""sim-host --mavlink: the simulated vehicle on MAVLink 2, as PX4 SITL speaks it (QGroundControl,
MAVSDK, MAVROS). `frames` turns the Zenoh world's ENU into MAVLink's NED, `px4` holds PX4's facts
(modes, parameters), `telemetry` and `commands` are the pure halves of what goes out and comes in,
and `link` is the I/O."""
