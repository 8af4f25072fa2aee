"""Dataclasses of batched arrays: take some rows of every field, and put them back.

The simulation keeps its state (robot dynamics, behaviour memory) as small dataclasses whose
fields share leading batch dimensions; these two helpers restrict such a state to some runs or
robots and write the restricted copy back.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ["put_rows", "take_rows"]

ArrayState = TypeVar("ArrayState", bound=Any)


def take_rows(arrays: ArrayState, rows: NDArray[np.int64] | NDArray[np.bool_]) -> ArrayState:
    """A copy of a dataclass of arrays restricted to some rows: an index of the leading
    dimension, or a boolean mask of the leading dimensions.

    Example:
        >>> from swarmguard.dynamics import KinematicState
        >>> state = KinematicState(np.arange(12.0).reshape(2, 3, 2))
        >>> take_rows(state, np.array([[True, False, False], [False, False, True]])).positions
        array([[ 0.,  1.],
               [10., 11.]])
    """
    return replace(arrays, **{f.name: getattr(arrays, f.name)[rows] for f in fields(arrays)})


def put_rows(
    arrays: ArrayState, rows: NDArray[np.int64] | NDArray[np.bool_], part: ArrayState
) -> None:
    """Write a restricted copy back where :func:`take_rows` took it (in place)."""
    for item in fields(arrays):
        getattr(arrays, item.name)[rows] = getattr(part, item.name)
