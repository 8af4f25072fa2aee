"""The exceptions swarmguard raises: one root, each also a standard Python exception.

Catch :class:`SwarmguardError` to handle anything swarmguard reports; catch the builtin
(``ValueError``, ...) where the kind of failure matters more than its source.

A message names the argument it is about first (``fpr: expected ...``), and a way out that sets
a keyword argument is a :class:`KeywordFix`, so that the command line can say its own flags
instead (``--fpr: expected ...``, ``pass --overwrite``).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ConfigurationError",
    "DatasetError",
    "GeometryError",
    "InputError",
    "KeywordFix",
    "ModelFileError",
    "SwarmguardError",
    "UnsafePickleError",
]


@dataclass(frozen=True)
class KeywordFix:
    """A way out of an error by a keyword argument.

    Attributes:
        keyword: the argument's name. value: what to pass. purpose: what that does, read
            after the value ("to replace it").

    Example:
        >>> str(KeywordFix("overwrite", True, "to replace it"))
        'pass overwrite=True to replace it'
    """

    keyword: str
    value: object
    purpose: str

    def __str__(self) -> str:
        return f"pass {self.keyword}={self.value!r} {self.purpose}"


class SwarmguardError(Exception):
    """Root of every error swarmguard raises on purpose.

    Args:
        message: what is wrong and what to do, naming the argument it is about first.
        fix: a way out by a keyword argument, said after the message (a command line says
            the flag instead, or nothing where it has none).

    Example:
        >>> str(SwarmguardError("out holds another dataset: choose another folder",
        ...                     fix=KeywordFix("overwrite", True, "to replace it")))
        'out holds another dataset: choose another folder, or pass overwrite=True to replace it'
    """

    def __init__(self, message: str, *, fix: KeywordFix | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.fix = fix

    def __str__(self) -> str:
        return self.message if self.fix is None else f"{self.message}, or {self.fix}"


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
