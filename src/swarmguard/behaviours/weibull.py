"""The Weibull antagonists: they bias their centroid towards a nearby region of interest.

The target is the centroid of the robot's own cell weighted by φ(q) = F(−‖q − ROI‖) + floor,
F the CDF of a Weibull distribution shifted by −1.1·reach (SPEC §4). The aggressive variant
has a heavier shape, so it pulls harder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours.base import Behaviour, PlanContext
from swarmguard.behaviours.sampling import uniform_in_reach
from swarmguard.checks import check_non_negative, check_positive
from swarmguard.geometry import ConvexPolygon, WeibullDensity, weighted_centroids

__all__ = ["AggressiveWeibull", "Weibull"]


@dataclass(frozen=True)
class Weibull(Behaviour):
    """Weighted-centroid antagonist (label 2).

    Args:
        reach: metres; the ROI is drawn uniformly in the polygon within this distance of the
            start (10 s at 0.4 m/s = 4 m; the hardware runs stored 1.2 m).
        shape: Weibull shape.
        scale_fraction: Weibull scale as a fraction of ``reach``.
        shift_factor: the CDF is shifted by −shift_factor·reach.
        floor: density added everywhere.

    Example:
        >>> Weibull().density().scale, AggressiveWeibull().density().shape
        (1.0, 1.6)
    """

    name: ClassVar[str] = "weibull"
    label: ClassVar[int] = 2
    is_antagonist: ClassVar[bool] = True

    reach: float = 4.0
    shape: float = 0.7
    scale_fraction: float = 0.25
    shift_factor: float = 1.1
    floor: float = 0.1

    def __post_init__(self) -> None:
        for field_name in ("reach", "shape", "scale_fraction", "shift_factor"):
            check_positive(f"{self.name}.{field_name}", getattr(self, field_name))
        check_non_negative(f"{self.name}.floor", self.floor)

    def density(self) -> WeibullDensity:
        """The density that weights the robot's cell, centred on its ROI."""
        return WeibullDensity(
            shape=self.shape,
            scale=self.scale_fraction * self.reach,
            shift=self.shift_factor * self.reach,
            floor=self.floor,
        )

    def sample_roi(
        self, rng: np.random.Generator, polygon: ConvexPolygon, start: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return uniform_in_reach(rng, polygon, start, self.reach)

    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: None
    ) -> NDArray[np.float64]:
        weighted = weighted_centroids(
            context.cells.vertices[robots],
            context.cells.counts[robots],
            context.rois[robots],
            self.density(),
        )
        plain = context.centroids[robots]
        return np.where(np.isnan(weighted), plain, weighted)


@dataclass(frozen=True)
class AggressiveWeibull(Weibull):
    """The aggressive Weibull antagonist: shape 1.6, scale reach/2 (label 3)."""

    name: ClassVar[str] = "aggressive_weibull"
    label: ClassVar[int] = 3

    shape: float = 1.6
    scale_fraction: float = 0.5
