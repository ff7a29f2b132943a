"""Calibration routines that drive any backend: homing, offsets, friction, identification."""
