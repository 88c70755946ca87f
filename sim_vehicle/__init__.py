"""A simulated quadrotor that speaks MAVLink like a PX4 SITL vehicle.

The outside world (MAVLink) is local NED. Inside ``dynamics/`` and ``control/`` the
paper's eq.10 is integrated in a z-up world frame, NWU (x north, y west, z up), with a
FLU body frame; ``sim_vehicle/frames.py`` is the only module that converts.
sim_vehicle shares no imports with gcs: only MAVLink on the wire.
"""

__version__ = "0.1.0"
