"""autarep-hw: SMC/PBC with disturbance observers for the AUTAREP arm, simulated or on a bench."""

from autarep_hw.model import RobotModel, load_robot

__version__ = "0.1.0"

__all__ = ["RobotModel", "__version__", "load_robot"]
