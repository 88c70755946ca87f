"""swarm-gcs: a ground station that plans and flies quadrotor swarms over MAVLink.

Everything in this package is in local NED (x north, y east, z down; metres, m/s,
radians, seconds). See docs/frames-and-units.md.
"""

__version__ = "0.1.0"
