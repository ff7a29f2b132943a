"""autarep-hw: SMC/PBC with disturbance observers for the AUTAREP arm, simulated or on a bench."""

from autarep_hw.backend import open_backend
from autarep_hw.config import load_config
from autarep_hw.experiment import run_experiment
from autarep_hw.model import RobotModel, load_robot

__version__ = "0.1.0"

__all__ = ["RobotModel", "__version__", "load_config", "load_robot", "open_backend",
           "run_experiment"]
