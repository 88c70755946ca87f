"""Quadrotor dynamics: eq.1 (propeller), eq.6 (mixer), eq.10 (model), RK4, ground contact.

NWU world / FLU body inside; see sim_vehicle/frames.py for the conversion to NED.
"""
