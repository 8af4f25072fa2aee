"""Faulty robots of the earlier paper: a lagging wheel, and a robot that stopped.

Both compute normal targets; the fault is in how they move.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours.base import Behaviour, PlanContext

__all__ = ["LaggingWheel", "Stopped"]


@dataclass(frozen=True)
class LaggingWheel(Behaviour):
    """A normal robot one of whose wheels (chosen at random) reaches only a fraction of its
    desired rate (the fraction is the dynamics' ``wheel_lag_factor``, 0.01). Label 7; the
    kinematic model has no wheels and ignores this fault.

    Example:
        >>> LaggingWheel().sample_lagging_wheel(np.random.default_rng(0)) in range(4)
        True
    """

    name: ClassVar[str] = "lagging_wheel"
    label: ClassVar[int] = 7

    def sample_lagging_wheel(self, rng: np.random.Generator) -> int:
        return int(rng.integers(4))

    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: None
    ) -> NDArray[np.float64]:
        return context.centroids[robots]


@dataclass(frozen=True)
class Stopped(Behaviour):
    """A robot that never moves; it still broadcasts its position. Label 8.

    Example:
        >>> Stopped().drives
        False
    """

    name: ClassVar[str] = "stopped"
    label: ClassVar[int] = 8
    drives: ClassVar[bool] = False

    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: None
    ) -> NDArray[np.float64]:
        return context.true_positions[robots]
