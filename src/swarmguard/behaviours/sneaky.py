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

__all__ = ["Sneaky", "SneakyState"]


@dataclass
class SneakyState:
    """What a sneaky robot remembers, for R runs of up to N robots.

    Attributes:
        engaged: (R, N) bool: it has turned sneaky.
        recent_targets: (R, 2, N, 2) float64, metres: its targets of the two steps before
            (older first; NaN before there were any).
    """

    engaged: NDArray[np.bool_]
    recent_targets: NDArray[np.float64]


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

    def initial_state(
        self, robots: NDArray[np.bool_], start_positions: NDArray[np.float64]
    ) -> SneakyState:
        runs, width = robots.shape
        return SneakyState(
            engaged=np.zeros((runs, width), dtype=bool),
            recent_targets=np.full((runs, 2, width, 2), np.nan),
        )

    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: SneakyState
    ) -> NDArray[np.float64]:
        step = context.step
        position = context.true_positions[robots]
        if step < self.min_targets:
            settling = np.ones(len(position), dtype=bool)
        else:
            older, newer = state.recent_targets[:, 0][robots], state.recent_targets[:, 1][robots]
            settling = np.hypot(*(newer - older).T) > self.step_size
        normal = ~state.engaged[robots] & settling
        owns_roi = nearest_site_owns(
            context.rois, context.broadcast_positions, context.participating
        )[robots]
        creeping = ~normal & ~owns_roi
        state.engaged[robots] |= creeping
        to_roi = context.rois[robots] - position
        distance = np.hypot(*to_roi.T)
        safe_distance = np.where(distance > 0, distance, 1.0)
        creep = position + self.step_size * to_roi / safe_distance[:, None]
        target = np.where(creeping[:, None], creep, position)
        planned = np.where(normal[:, None], context.centroids[robots], target)
        state.recent_targets[:, 0] = state.recent_targets[:, 1]
        state.recent_targets[:, 1][robots] = planned
        return planned

    def final_label(self, robots: NDArray[np.bool_], state: SneakyState) -> NDArray[np.int64]:
        return np.where(state.engaged[robots], self.label, 0).astype(np.int64)
