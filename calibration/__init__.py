"""Calibration routines that drive any backend: encoder directions, homing into the stops
(offsets), friction, dynamic identification. ``calibrate(backend, robot, steps=…)``."""

from autarep_hw.calibration.routine import DEFAULT_STEPS, STEPS, CalibrationResult, calibrate

__all__ = ["DEFAULT_STEPS", "STEPS", "CalibrationResult", "calibrate"]
