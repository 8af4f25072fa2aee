"""The spoofing antagonist: it lies about its position while it drives to a corner.

Each step it broadcasts, as its position, the centroid target a normal robot at its claimed
position would have computed, so its broadcast jumps exactly to that target; meanwhile it really
drives to its ROI. Once it has been within ``arrival_radius`` of the ROI and more than
``min_steps`` steps have passed, it broadcasts its true position again (one large jump) and
behaves normally.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours.base import Behaviour, Broadcast, BroadcastContext, PlanContext
from swarmguard.checks import check_count, check_positive
from swarmguard.errors import GeometryError
from swarmguard.geometry import ConvexPolygon

__all__ = ["Spoofing", "SpoofingState"]

_MAX_TRIES = 100_000


@dataclass
class SpoofingState:
    """What a spoofing robot remembers, for R runs of up to N robots.

    Attributes:
        roi_reached: (R, N) bool: it has been within the arrival radius of its ROI.
        engaged: (R, N) bool: it has stopped spoofing (reached its ROI, enough steps passed).
        claim: (R, N, 2) float64, metres: the position it will claim at the next boundary.
    """

    roi_reached: NDArray[np.bool_]
    engaged: NDArray[np.bool_]
    claim: NDArray[np.float64]


@dataclass(frozen=True)
class Spoofing(Behaviour):
    """Position-spoofing antagonist (label 5).

    Args:
        reach: metres; the ROI is near a polygon vertex within this distance of the start
            (30 s at 0.4 m/s = 12 m), or near vertex 0 if none is that close.
        offset: metres; the ROI is the vertex plus a uniform offset in [−offset, offset]²,
            redrawn until it lies inside the polygon.
        arrival_radius: metres; closer than this to the ROI counts as arrived.
        min_steps: it keeps spoofing for more than this many steps.

    Example:
        >>> Spoofing().reach
        12.0
    """

    name: ClassVar[str] = "spoofing"
    label: ClassVar[int] = 5
    is_antagonist: ClassVar[bool] = True

    reach: float = 12.0
    offset: float = 1.0
    arrival_radius: float = 0.1
    min_steps: int = 3

    def __post_init__(self) -> None:
        for field_name in ("reach", "offset", "arrival_radius"):
            check_positive(f"spoofing.{field_name}", getattr(self, field_name))
        check_count("spoofing.min_steps", self.min_steps, minimum=0)

    def sample_roi(
        self, rng: np.random.Generator, polygon: ConvexPolygon, start: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        corners = polygon.vertices
        reachable = np.flatnonzero(np.hypot(*(corners - start).T) < self.reach)
        corner = corners[rng.choice(reachable)] if len(reachable) else corners[0]
        for _ in range(_MAX_TRIES):
            roi = corner + rng.uniform(-self.offset, self.offset, size=2)
            if polygon.contains(roi, strict=True):
                return roi
        raise GeometryError(f"no point within {self.offset} m of vertex {corner.tolist()}")

    def initial_state(
        self, robots: NDArray[np.bool_], start_positions: NDArray[np.float64]
    ) -> SpoofingState:
        return SpoofingState(
            roi_reached=np.zeros(robots.shape, dtype=bool),
            engaged=np.zeros(robots.shape, dtype=bool),
            claim=start_positions.copy(),
        )

    def broadcast(
        self, context: BroadcastContext, robots: NDArray[np.bool_], state: SpoofingState
    ) -> Broadcast:
        """Its true position once done (or before the first step), else its claim; arriving
        at the ROI is noted here, at the boundary where the robot stands."""
        distance = np.hypot(*(context.rois[robots] - context.true_positions[robots]).T)
        state.roi_reached[robots] |= distance < self.arrival_radius
        state.engaged[robots] = state.roi_reached[robots] & (
            context.targets_so_far > self.min_steps
        )
        honest = state.engaged[robots] | (context.targets_so_far == 0)
        positions = np.where(honest[:, None], context.true_positions[robots], state.claim[robots])
        return Broadcast(positions, ~honest)

    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: SpoofingState
    ) -> NDArray[np.float64]:
        normal_target = context.centroids[robots]
        state.claim[robots] = normal_target
        completed = state.engaged[robots]
        return np.where(completed[:, None], normal_target, context.rois[robots])
