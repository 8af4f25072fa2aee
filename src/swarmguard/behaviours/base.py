"""The one interface every robot behaviour implements, and the state they share.

A behaviour decides, once per deployment step, the target of each robot that has it, from what
the swarm broadcast; it may also decide what such a robot broadcasts (spoofing). Behaviours are
frozen dataclasses of parameters; all mutable per-robot state lives in :class:`BehaviourMemory`,
arrays with leading (R, N) dimensions, so one call plans every robot of the behaviour in every
run at once.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from swarmguard.geometry import Cells, ConvexPolygon

__all__ = ["Behaviour", "BehaviourMemory", "BroadcastContext", "PlanContext"]


@dataclass
class BehaviourMemory:
    """Per-robot state that behaviours keep across steps, for R runs of up to N robots.

    Attributes:
        rois: (R, N, 2) float64, metres: each antagonist's region of interest (NaN for none).
        targets: (R, T, N, 2) float64, metres: the target of every robot at every step so far
            (NaN beyond the current step), T the maximum number of steps.
        engaged: (R, N) bool: the antagonist has started acting as one (sneaky: it turned
            sneaky; spoofing: it stopped spoofing after reaching its ROI).
        roi_reached: (R, N) bool: the robot has been within the arrival radius of its ROI.
        spoofed_broadcast: (R, N, 2) float64, metres: the position a spoofing robot will claim.
    """

    rois: NDArray[np.float64]
    targets: NDArray[np.float64]
    engaged: NDArray[np.bool_]
    roi_reached: NDArray[np.bool_]
    spoofed_broadcast: NDArray[np.float64]


@dataclass(frozen=True)
class BroadcastContext:
    """What a behaviour may read to decide its broadcast at a step boundary.

    Attributes:
        targets_so_far: number of steps planned so far (0 before the first step).
        true_positions: (R, N, 2) float64, metres.
        memory: the shared behaviour memory.
    """

    targets_so_far: int
    true_positions: NDArray[np.float64]
    memory: BehaviourMemory


@dataclass(frozen=True)
class PlanContext:
    """What a behaviour may read to plan the targets of one deployment step.

    Attributes:
        step: index of the step being planned (0-based); ``memory.targets[:, :step]`` holds the
            earlier targets.
        broadcast_positions: (R, N, 2) float64, metres: what every robot broadcast.
        true_positions: (R, N, 2) float64, metres: where the robots really are.
        cells: every robot's Voronoi cell of the broadcast positions.
        centroids: (R, N, 2) float64, metres: the cells' centroids (the normal targets).
        participating: (R, N) bool: the robots in everyone's tessellation.
        polygons: one polygon per run.
        memory: the shared behaviour memory (behaviours may update their own robots' entries).
    """

    step: int
    broadcast_positions: NDArray[np.float64]
    true_positions: NDArray[np.float64]
    cells: Cells
    centroids: NDArray[np.float64]
    participating: NDArray[np.bool_]
    polygons: tuple[ConvexPolygon, ...]
    memory: BehaviourMemory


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

    def broadcast(
        self, context: BroadcastContext, robots: NDArray[np.bool_]
    ) -> NDArray[np.float64]:
        """(K, 2) float64, metres: what the K selected robots broadcast (default: the truth).

        Args:
            context: state at the step boundary.
            robots: (R, N) bool, the robots with this behaviour.
        """
        return context.true_positions[robots]

    @abstractmethod
    def plan(self, context: PlanContext, robots: NDArray[np.bool_]) -> NDArray[np.float64]:
        """(K, 2) float64, metres: the targets of the K selected robots for this step.

        Args:
            context: what the robots know at this step.
            robots: (R, N) bool, the robots with this behaviour in running runs.
        """

    def final_label(self, engaged: NDArray[np.bool_]) -> NDArray[np.int64]:
        """(K,) int: the label of each robot of this behaviour at the end of its run."""
        return np.full(engaged.shape, self.label, dtype=np.int64)
