"""Validation of tables read from TOML files or given as keyword options.

Every helper raises ``ConfigError`` whose message starts with ``where`` (for example
``"exp.toml: [plant]"``) and names the key, so a user can find and fix the line.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from autarep_hw.errors import ConfigError


def read_toml(path: Path, what: str, error: type[ConfigError] = ConfigError) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file raises ``error`` naming the file."""
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise error(f"{path}: cannot read {what}: {exc}") from exc


def check_keys(table: Mapping[str, Any], allowed: Iterable[str], where: str) -> None:
    """Unknown keys are errors, never silently ignored."""
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown key '{unknown[0]}' "
                          f"(allowed: {', '.join(sorted(allowed))})")


def as_table(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: must be a table, got {type(value).__name__}")
    return dict(value)


def number(value: Any, key: str, where: str, *, minimum: float | None = None,
           positive: bool = False) -> float:
    """A finite float; ``minimum`` inclusive, ``positive`` means > 0."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}: key '{key}' must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"{where}: key '{key}' must be > 0, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{where}: key '{key}' must be ≥ {minimum}, got {value!r}")
    return float(value)


def integer(value: Any, key: str, where: str, *, minimum: int | None = None,
            maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where}: key '{key}' must be an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{where}: key '{key}' must be ≥ {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{where}: key '{key}' must be ≤ {maximum}, got {value!r}")
    return value


def per_joint(value: Any, key: str, where: str, n: int, *, minimum: float | None = None,
              positive: bool = False) -> np.ndarray:
    """A scalar (same for every joint) or a list of n numbers → array of shape (n,)."""
    if isinstance(value, list):
        if len(value) != n:
            raise ConfigError(f"{where}: key '{key}' needs {n} values (one per joint), "
                              f"got {len(value)}")
        return np.array([number(v, key, where, minimum=minimum, positive=positive)
                         for v in value])
    return np.full(n, number(value, key, where, minimum=minimum, positive=positive))


def choice(value: Any, key: str, where: str, options: Iterable[str]) -> str:
    options = tuple(options)
    if value not in options:
        raise ConfigError(f"{where}: key '{key}' must be one of {', '.join(options)}; "
                          f"got {value!r}")
    return str(value)


def boolean(value: Any, key: str, where: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where}: key '{key}' must be true or false, got {value!r}")
    return value
