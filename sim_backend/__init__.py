"""The simulated AUTAREP arm (``open_backend("sim")``) and the emulated servo-bridge board."""
