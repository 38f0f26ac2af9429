"""sim_host: the simulated aerial manipulator (physics, control, flight modes) as a Zenoh daemon."""
