"""Validation of configuration values, shared by every settings dataclass.

Each check raises :class:`~swarmguard.errors.ConfigurationError` naming the field, what was
expected and what arrived; booleans are never accepted as numbers.
"""

from __future__ import annotations

import importlib
import math
from types import ModuleType

import numpy as np

from swarmguard.errors import ConfigurationError

__all__ = [
    "check_count",
    "check_non_negative",
    "check_positive",
    "check_probability",
    "import_extra",
]


def import_extra(
    module: str, extra: str, needed_for: str, package: str | None = None
) -> ModuleType:
    """Import an optional extra's module (from the PyPI ``package``, by default its name).

    Raises:
        ConfigurationError: it is not installed; the message says what needs it and how to
            install it.

    Example:
        >>> import_extra("math", "none", "nothing").pi > 3
        True
    """
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ConfigurationError(
            f'{needed_for} needs {module}, an optional extra: pip install -e ".[{extra}]" '
            f"(or pip install {package or module})"
        ) from None


def _is_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float | np.integer | np.floating)


def check_positive(name: str, value: object) -> None:
    """Require a finite number > 0.

    Example:
        >>> check_positive("reach", 4.0)
        >>> check_positive("reach", float("nan"))
        Traceback (most recent call last):
        ...
        swarmguard.errors.ConfigurationError: reach: expected a finite value > 0, got nan
    """
    if not (_is_number(value) and math.isfinite(value) and value > 0):  # type: ignore[arg-type]
        raise ConfigurationError(f"{name}: expected a finite value > 0, got {value!r}")


def check_non_negative(name: str, value: object) -> None:
    """Require a finite number >= 0.

    Example:
        >>> check_non_negative("floor", -0.1)
        Traceback (most recent call last):
        ...
        swarmguard.errors.ConfigurationError: floor: expected a finite value >= 0, got -0.1
    """
    if not (_is_number(value) and math.isfinite(value) and value >= 0):  # type: ignore[arg-type]
        raise ConfigurationError(f"{name}: expected a finite value >= 0, got {value!r}")


def check_probability(name: str, value: object) -> float:
    """Require a number strictly between 0 and 1; return it as a float.

    Example:
        >>> check_probability("fpr", 0.05)
        0.05
        >>> check_probability("fpr", 1.0)
        Traceback (most recent call last):
        ...
        swarmguard.errors.ConfigurationError: fpr: expected a probability in (0, 1), got 1.0
    """
    if not (_is_number(value) and 0 < value < 1):  # type: ignore[operator]
        raise ConfigurationError(f"{name}: expected a probability in (0, 1), got {value!r}")
    return float(value)  # type: ignore[arg-type]


def check_count(name: str, value: object, minimum: int = 1) -> None:
    """Require an integer >= ``minimum``.

    Example:
        >>> check_count("max_steps", 0)
        Traceback (most recent call last):
        ...
        swarmguard.errors.ConfigurationError: max_steps: expected an integer >= 1, got 0
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ConfigurationError(f"{name}: expected an integer >= {minimum}, got {value!r}")
