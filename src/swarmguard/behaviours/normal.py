"""The normal Lloyd robot: it drives to the centroid of its Voronoi cell."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours.base import Behaviour, PlanContext

__all__ = ["Normal"]


@dataclass(frozen=True)
class Normal(Behaviour):
    """Target = centroid of the robot's cell of the broadcast positions (label 0).

    Example:
        >>> Normal().name, Normal().label
        ('normal', 0)
    """

    name: ClassVar[str] = "normal"
    label: ClassVar[int] = 0

    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: None
    ) -> NDArray[np.float64]:
        return context.centroids[robots]
