"""The one interface every robot behaviour implements.

A behaviour decides, once per deployment step, the target of each robot that has it, from what
the swarm broadcast, and says explicitly what such a robot broadcasts (its position, or a claim:
spoofing). Behaviours are frozen dataclasses of parameters; a behaviour that remembers anything
across steps owns its state (:meth:`Behaviour.initial_state`): a dataclass of arrays with
leading (R, N) dimensions that the simulation keeps for it and hands back every step, so one
call plans every robot of the behaviour in every run at once and adding a behaviour touches
only its own file.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from swarmguard.geometry import Cells, ConvexPolygon

__all__ = ["Behaviour", "Broadcast", "BroadcastContext", "PlanContext", "PositionPredictor"]


@dataclass(frozen=True)
class Broadcast:
    """What K robots broadcast at a step boundary.

    Attributes:
        positions: (K, 2) float64, metres.
        claimed: (K,) bool: a position the robot claims rather than measures (a spoofer's
            lie): the channel sends it as claimed, never from the robot's motion.
    """

    positions: NDArray[np.float64]
    claimed: NDArray[np.bool_]

    @classmethod
    def measured(cls, positions: NDArray[np.float64]) -> Broadcast:
        """Honest broadcasts of measured positions (K, 2)."""
        return cls(positions, np.zeros(len(positions), dtype=bool))


@dataclass(frozen=True)
class BroadcastContext:
    """What a behaviour may read to decide its broadcast at a step boundary.

    Attributes:
        targets_so_far: number of steps planned so far (0 before the first step).
        true_positions: (R, N, 2) float64, metres.
        rois: (R, N, 2) float64, metres: each antagonist's region of interest (NaN for none).
    """

    targets_so_far: int
    true_positions: NDArray[np.float64]
    rois: NDArray[np.float64]


#: ``predict(robots, targets)``: see :attr:`PlanContext.predict_positions`.
PositionPredictor = Callable[[NDArray[np.bool_], NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class PlanContext:
    """What a behaviour may read to plan the targets of one deployment step.

    Attributes:
        step: index of the step being planned (0-based).
        broadcast_positions: (R, N, 2) float64, metres: what every robot broadcast.
        true_positions: (R, N, 2) float64, metres: where the robots really are.
        cells: every robot's Voronoi cell of the broadcast positions.
        centroids: (R, N, 2) float64, metres: the cells' centroids (the normal targets).
        participating: (R, N) bool: the robots in everyone's tessellation.
        polygons: one polygon per run.
        rois: (R, N, 2) float64, metres: each antagonist's region of interest (NaN for none).
        predict_positions: what a robot knows of its own drive: ``predict_positions(robots,
            targets)`` with ``robots`` (R, N) bool selecting K robots and ``targets`` (K, C, 2)
            metres gives (K, C, 2) metres, where each would end this step driving to each
            target from its state now, without the realism's perturbations (None: unknown).
        power_weights: (R, N) float64, square metres: the robots' power weights in the
            tessellation the cells come from (None or 0: Voronoi cells; see
            ``SimulationConfig.trust_weight``).
    """

    step: int
    broadcast_positions: NDArray[np.float64]
    true_positions: NDArray[np.float64]
    cells: Cells
    centroids: NDArray[np.float64]
    participating: NDArray[np.bool_]
    polygons: tuple[ConvexPolygon, ...]
    rois: NDArray[np.float64]
    predict_positions: (
        Callable[[NDArray[np.bool_], NDArray[np.float64]], NDArray[np.float64]] | None
    ) = None
    power_weights: NDArray[np.float64] | None = None


class Behaviour(ABC):
    """A robot behaviour: normal, an antagonist, or a fault.

    Subclasses are frozen dataclasses of parameters with class attributes ``name`` (the
    registry key), ``label`` (the label of the published data) and ``is_antagonist``.
    """

    name: ClassVar[str]
    label: ClassVar[int]
    is_antagonist: ClassVar[bool] = False
    #: False for a robot that never drives (its commands are zero).
    drives: ClassVar[bool] = True

    def sample_roi(
        self, rng: np.random.Generator, polygon: ConvexPolygon, start: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The region of interest of one robot: (2,) float64, metres; NaN for none.

        Args:
            rng: the run's random generator.
            polygon: the deployment area.
            start: (2,) float64, metres, the robot's start position.
        """
        del rng, polygon, start
        return np.full(2, np.nan)

    def sample_lagging_wheel(self, rng: np.random.Generator) -> int:
        """The index (0-3) of the robot's lagging wheel, or -1 for none."""
        del rng
        return -1

    def initial_state(self, robots: NDArray[np.bool_], start_positions: NDArray[np.float64]) -> Any:
        """The behaviour's own state before the first step, or None if it keeps none.

        Args:
            robots: (R, N) bool, the robots with this behaviour.
            start_positions: (R, N, 2) float64, metres.

        Returns:
            A dataclass of arrays whose leading dimensions are (R, N); the simulation hands the
            rows of the running runs to :meth:`broadcast` and :meth:`plan`, which update them
            in place, and keeps them between steps.
        """
        del robots, start_positions
        return None

    def broadcast(
        self, context: BroadcastContext, robots: NDArray[np.bool_], state: Any
    ) -> Broadcast:
        """What the K selected robots broadcast (default: their measured positions).

        Args:
            context: the step boundary.
            robots: (R, N) bool, the robots with this behaviour.
            state: this behaviour's state of the same R runs.
        """
        del state
        return Broadcast.measured(context.true_positions[robots])

    @abstractmethod
    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: Any
    ) -> NDArray[np.float64]:
        """(K, 2) float64, metres: the targets of the K selected robots for this step.

        Args:
            context: what the robots know at this step.
            robots: (R, N) bool, the robots with this behaviour in running runs.
            state: this behaviour's state of the same R runs.
        """

    def final_label(self, robots: NDArray[np.bool_], state: Any) -> NDArray[np.int64]:
        """(K,) int: the label of each selected robot at the end of its run."""
        del state
        return np.full(int(robots.sum()), self.label, dtype=np.int64)
