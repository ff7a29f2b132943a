"""The simulated AUTAREP arm (``open_backend("sim")``) and, later, emulators of the bridge board."""
