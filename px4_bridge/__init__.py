"""px4-bridge: the operator and the avatar on a PX4 vehicle. A vehicle-side daemon that speaks MAVLink
to a PX4 autopilot (SITL or real) and is the vehicle on the Zenoh bus, as sim-host is."""
