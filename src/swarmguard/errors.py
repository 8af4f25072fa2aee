"""The exceptions swarmguard raises: one root, each also a standard Python exception.

Catch :class:`SwarmguardError` to handle anything swarmguard reports; catch the builtin
(``ValueError``, ...) where the kind of failure matters more than its source.
"""

from __future__ import annotations

__all__ = [
    "ConfigurationError",
    "DatasetError",
    "GeometryError",
    "InputError",
    "ModelFileError",
    "SwarmguardError",
    "UnsafePickleError",
]


class SwarmguardError(Exception):
    """Root of every error swarmguard raises on purpose."""


class InputError(SwarmguardError, ValueError):
    """An argument has the wrong shape, type, range or contains NaN/inf."""


class GeometryError(InputError):
    """A polygon or a set of positions cannot be used (non-convex, degenerate, ...)."""


class ConfigurationError(InputError):
    """A configuration value is unknown, out of range or inconsistent with another."""


class DatasetError(InputError):
    """A dataset folder, its manifest or one of its tables does not match the stored format."""


class UnsafePickleError(DatasetError):
    """A pickle references a global that could run code, so the file was refused unloaded."""


class ModelFileError(InputError):
    """A saved model file is missing, corrupt, unsafe or of another format or version."""
