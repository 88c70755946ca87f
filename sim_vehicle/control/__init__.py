"""Onboard control: cascaded PID (position, velocity, attitude, Euler rates) and allocation.

Works in NWU / Euler ZYX of R_nwu_flu, batched over K vehicles; see cascade.py for the chain.
"""
