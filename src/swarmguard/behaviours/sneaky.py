"""The sneaky antagonist: normal until the swarm settles, then it creeps to its ROI.

It behaves normally until it has at least ``min_targets`` targets and its last target moved
less than ``step_size``; from then on it is sneaky: each step it targets its position plus
``step_size`` towards the ROI, and once the ROI lies in its own cell it stays where it is. One
that never turns sneaky ends with label 0, as a normal robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours.base import Behaviour, PlanContext
from swarmguard.behaviours.sampling import uniform_in_reach
from swarmguard.checks import check_count, check_positive
from swarmguard.geometry import ConvexPolygon, nearest_site_owns

__all__ = ["Sneaky"]


@dataclass(frozen=True)
class Sneaky(Behaviour):
    """Creeping antagonist (label 6).

    Args:
        step_size: metres per step once sneaky (0.15 in simulation, 0.1 on hardware); also
            the settling threshold on its own target's motion.
        reach: metres; the ROI is uniform in the polygon within this distance of the start.
        min_targets: targets it computes normally before it may turn sneaky.

    Example:
        >>> Sneaky().step_size
        0.15
    """

    name: ClassVar[str] = "sneaky"
    label: ClassVar[int] = 6
    is_antagonist: ClassVar[bool] = True

    step_size: float = 0.15
    reach: float = 12.0
    min_targets: int = 3

    def __post_init__(self) -> None:
        for field_name in ("step_size", "reach"):
            check_positive(f"sneaky.{field_name}", getattr(self, field_name))
        check_count("sneaky.min_targets", self.min_targets, minimum=2)

    def sample_roi(
        self, rng: np.random.Generator, polygon: ConvexPolygon, start: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return uniform_in_reach(rng, polygon, start, self.reach)

    def plan(self, context: PlanContext, robots: NDArray[np.bool_]) -> NDArray[np.float64]:
        memory, step = context.memory, context.step
        position = context.true_positions[robots]
        if step < self.min_targets:
            settling = np.ones(len(position), dtype=bool)
        else:
            last_move = memory.targets[:, step - 1][robots] - memory.targets[:, step - 2][robots]
            settling = np.hypot(*last_move.T) > self.step_size
        normal = ~memory.engaged[robots] & settling
        owns_roi = nearest_site_owns(
            memory.rois, context.broadcast_positions, context.participating
        )[robots]
        creeping = ~normal & ~owns_roi
        memory.engaged[robots] |= creeping
        to_roi = memory.rois[robots] - position
        distance = np.hypot(*to_roi.T)
        safe_distance = np.where(distance > 0, distance, 1.0)
        creep = position + self.step_size * to_roi / safe_distance[:, None]
        target = np.where(creeping[:, None], creep, position)
        return np.where(normal[:, None], context.centroids[robots], target)

    def final_label(self, engaged: NDArray[np.bool_]) -> NDArray[np.int64]:
        return np.where(engaged, self.label, 0).astype(np.int64)
