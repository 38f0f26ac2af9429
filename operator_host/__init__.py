"""operator_host: the pilot's station. It turns the pilot's input (VR controllers through the
WebXR page, a gamepad, the keyboard or the terminal pilot, or a mission file) into cmd/setpoint,
cmd/arm and cmd/mode, streamed to the vehicle at a fixed rate."""
