"""The brute-force antagonist: it charges straight at its region of interest."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours.base import Behaviour, PlanContext
from swarmguard.behaviours.sampling import uniform_in_polygon
from swarmguard.geometry import ConvexPolygon

__all__ = ["BruteForce"]


@dataclass(frozen=True)
class BruteForce(Behaviour):
    """ROI uniform in the polygon; target = ROI at every step (label 1).

    Example:
        >>> BruteForce().label
        1
    """

    name: ClassVar[str] = "brute_force"
    label: ClassVar[int] = 1
    is_antagonist: ClassVar[bool] = True

    def sample_roi(
        self, rng: np.random.Generator, polygon: ConvexPolygon, start: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return uniform_in_polygon(rng, polygon)

    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: None
    ) -> NDArray[np.float64]:
        return context.rois[robots]
