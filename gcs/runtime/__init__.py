"""Running a mission: the simulated fleet's supervisor, the waypoint mission runner, and the
operator's controls (hold all, land all, disarm one)."""
