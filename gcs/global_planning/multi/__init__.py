"""Multi-vehicle global planning in space and time (the paper's equal-level multi-UAV A*).

Every vehicle is planned on the same 26-connected voxel grid with a common clock: one grid
move or one wait per *tick* (``tick_s`` seconds). Paths already planned are kept in a
space-time :class:`~gcs.global_planning.multi.reservations.ReservationTable` that uses the
separation spec's cylinder metric, and each new vehicle is planned against it with SIPP
(safe-interval path planning). See docs/planning_multi.md.
"""
