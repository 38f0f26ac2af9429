"""avatar_host: the live 3D copy of the robot and its world, logged to the Rerun viewer."""
