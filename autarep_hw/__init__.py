"""autarep-hw: SMC/PBC with disturbance observers for the AUTAREP arm, simulated or on a bench.

The names below are imported on first use (PEP 562), so ``autarep --version`` and ``--help`` do
not pay for Pinocchio and NumPy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from autarep_hw.backend import open_backend
    from autarep_hw.config import load_config
    from autarep_hw.experiment import run_experiment
    from autarep_hw.model import RobotModel, load_robot

__version__ = "0.4.0"              # CHANGELOG.md

__all__ = ["RobotModel", "__version__", "load_config", "load_robot", "open_backend",
           "run_experiment"]

_HOME = {"open_backend": "autarep_hw.backend", "load_config": "autarep_hw.config",
         "run_experiment": "autarep_hw.experiment", "RobotModel": "autarep_hw.model",
         "load_robot": "autarep_hw.model"}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module 'autarep_hw' has no attribute {name!r}")
    return getattr(importlib.import_module(_HOME[name]), name)
