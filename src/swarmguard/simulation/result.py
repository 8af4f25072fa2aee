"""What a batch of simulated runs produced, padded to common sizes, and one run trimmed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmguard.simulation.config import SimulationConfig
from swarmguard.simulation.scenario import Scenario

__all__ = ["RunRecord", "SimulationResult"]


@dataclass(frozen=True)
class RunRecord:
    """One run, trimmed to its own T steps and N robots.

    Attributes:
        scenario: the run's set-up (polygon, starts, behaviours, ROIs, seed).
        broadcast_positions: (T + 1, N, 2) float64, metres: what each robot broadcast at each
            step boundary (what the swarm and any detector see).
        true_positions: (T + 1, N, 2) float64, metres: where each robot really was.
        targets: (T, N, 2) float64, metres: the target each robot drove to in each step.
        behaviours: (N,) str, the behaviour names (the robots' classes).
        labels: (N,) int, labels as in the published data (a sneaky robot that never turned
            sneaky has label 0).
        success: (N,) bool: an antagonist's ROI lies in its own cell of the final true positions
            (False for robots that are not antagonists, and for antagonists that the
            countermeasure excludes at the end: the swarm no longer counts them).
        flagged_step: (N,) int: the first step after which the hook flagged the robot (-1: never).
        converged: whether the stop rule ended the run before ``max_steps``.
        config: the loop's settings.
    """

    scenario: Scenario
    broadcast_positions: NDArray[np.float64]
    true_positions: NDArray[np.float64]
    targets: NDArray[np.float64]
    behaviours: NDArray[np.str_]
    labels: NDArray[np.int64]
    success: NDArray[np.bool_]
    flagged_step: NDArray[np.int64]
    converged: bool
    config: SimulationConfig

    @property
    def n_steps(self) -> int:
        """Number of steps T the run took."""
        return len(self.targets)

    @property
    def actions(self) -> NDArray[np.float64]:
        """(T, N, 2) float64, metres: a_t = broadcast p_{t+1} − p_t (SPEC §2)."""
        return np.diff(self.broadcast_positions, axis=0)

    @property
    def is_antagonist(self) -> NDArray[np.bool_]:
        """(N,) bool."""
        return np.array([b.is_antagonist for b in self.scenario.behaviours])


@dataclass(frozen=True)
class SimulationResult:
    """R runs padded to N_max robots and T_max steps (NaN, "" or -1 where padded).

    Attributes:
        scenarios: the R scenarios, in order.
        n_steps: (R,) int, steps each run took.
        n_robots: (R,) int.
        converged: (R,) bool.
        broadcast_positions: (R, T_max + 1, N_max, 2) float64, metres.
        true_positions: (R, T_max + 1, N_max, 2) float64, metres.
        targets: (R, T_max, N_max, 2) float64, metres.
        behaviours: (R, N_max) str.
        labels: (R, N_max) int.
        success: (R, N_max) bool.
        flagged_step: (R, N_max) int.
        config: the loop's settings.
    """

    scenarios: tuple[Scenario, ...]
    n_steps: NDArray[np.int64]
    n_robots: NDArray[np.int64]
    converged: NDArray[np.bool_]
    broadcast_positions: NDArray[np.float64]
    true_positions: NDArray[np.float64]
    targets: NDArray[np.float64]
    behaviours: NDArray[np.str_]
    labels: NDArray[np.int64]
    success: NDArray[np.bool_]
    flagged_step: NDArray[np.int64]
    config: SimulationConfig

    def __len__(self) -> int:
        return len(self.scenarios)

    def run(self, index: int) -> RunRecord:
        """Run ``index``, trimmed to its own size."""
        steps, robots = int(self.n_steps[index]), int(self.n_robots[index])
        return RunRecord(
            scenario=self.scenarios[index],
            broadcast_positions=self.broadcast_positions[index, : steps + 1, :robots],
            true_positions=self.true_positions[index, : steps + 1, :robots],
            targets=self.targets[index, :steps, :robots],
            behaviours=self.behaviours[index, :robots],
            labels=self.labels[index, :robots],
            success=self.success[index, :robots],
            flagged_step=self.flagged_step[index, :robots],
            converged=bool(self.converged[index]),
            config=self.config,
        )

    def runs(self) -> list[RunRecord]:
        """Every run, trimmed."""
        return [self.run(index) for index in range(len(self))]
