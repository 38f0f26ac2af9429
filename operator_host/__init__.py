"""operator_host: turns a pilot's input (missions now, VR controllers later) into commands."""
