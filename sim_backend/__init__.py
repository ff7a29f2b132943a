"""The simulated AUTAREP arm (``open_backend("sim")``) and the emulated servo-bridge board."""

# The core package first: autarep_hw.config imports sim_backend.plant, so importing
# sim_backend.plant before autarep_hw would otherwise meet a half-initialised module.
import autarep_hw  # noqa: F401
