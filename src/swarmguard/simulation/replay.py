"""Replays of imported published runs in our simulator, and how far ours deviate from theirs.

Each simulated run of a dataset is re-simulated from its polygon, start positions, behaviours
(with their stored parameters) and ROIs, with the run's timing, for exactly its published
number of steps (the old training layout's stop rule is not the one its config states, SPEC
§4), and the broadcast positions are compared robot by robot and step by step.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours import Behaviour, behaviour_from_name
from swarmguard.data import Dataset
from swarmguard.errors import DatasetError
from swarmguard.geometry import ConvexPolygon
from swarmguard.simulation.config import SimulationConfig
from swarmguard.simulation.deployment import simulate
from swarmguard.simulation.scenario import Scenario

__all__ = ["ReplayResult", "replay_dataset"]

#: Stored antagonist parameters and the behaviour parameter each one sets.
_STORED_PARAMETERS = {"sneaky_step_size": "step_size", "max_dist_target": "reach"}


@dataclass(frozen=True)
class ReplayResult:
    """Deviations |ours − published| of the broadcast positions, one entry per robot-step.

    Attributes:
        run_ids: (K,) int, the run of each robot-step.
        groups: (K,) str: the robot's behaviour, or ``normal (in <type> runs)`` for a normal
            robot in a run with an antagonist of that type.
        deviations: (K,) float64, metres, at every step boundary t >= 1.
        published: run id → (T + 1, N, 2) published broadcast positions.
        replayed: run id → (T + 1, N, 2) our broadcast positions.
        skipped: run ids not replayed (real-robot runs).
    """

    run_ids: NDArray[np.int64]
    groups: NDArray[np.str_]
    deviations: NDArray[np.float64]
    published: dict[int, NDArray[np.float64]]
    replayed: dict[int, NDArray[np.float64]]
    skipped: tuple[int, ...]

    def summary(self) -> dict[str, dict[str, float]]:
        """Per group: robot-steps and the median, 95th and 99th percentile and max deviation
        in metres."""
        table = {}
        for group in sorted(set(self.groups.tolist())):
            values = self.deviations[self.groups == group]
            table[group] = {
                "robot_steps": float(len(values)),
                "median": float(np.median(values)),
                "p95": float(np.percentile(values, 95)),
                "p99": float(np.percentile(values, 99)),
                "max": float(values.max()),
            }
        return table

    @property
    def worst_run(self) -> int:
        """The run with the largest deviation."""
        return int(self.run_ids[np.argmax(self.deviations)])


def replay_dataset(dataset: Dataset, progress: Callable[[int], None] | None = None) -> ReplayResult:
    """Replay every simulated run of an imported dataset with the HERA model.

    Args:
        dataset: a dataset read with all three tables (e.g. from ``import-reference``).
        progress: called with the number of runs replayed each time some are.

    Raises:
        DatasetError: the dataset holds no simulated run.
    """
    runs = dataset.runs
    simulated = runs[runs.dynamics != "hardware"]
    skipped = tuple(int(r) for r in runs.run_id[runs.dynamics == "hardware"])
    if simulated.empty:
        raise DatasetError(f"{dataset.path} holds no simulated run to replay")
    published: dict[int, NDArray[np.float64]] = {}
    replayed: dict[int, NDArray[np.float64]] = {}
    ids, groups, deviations = [], [], []
    batches = simulated.groupby(["n_steps", "control_intervals_per_step"], sort=True)
    for (n_steps, intervals), members in batches:
        scenarios, labels = [], []
        for run_id in members.run_id:
            arrays = dataset.arrays(int(run_id))
            robots = dataset.robots[dataset.robots.run_id == run_id].sort_values("robot")
            behaviours = [
                _behaviour(name, text)
                for name, text in zip(
                    robots.behaviour, robots.behaviour_parameters_json, strict=True
                )
            ]
            scenarios.append(
                Scenario(ConvexPolygon(arrays.polygon), arrays.true[0], behaviours, arrays.rois)
            )
            published[int(run_id)] = arrays.broadcast
            kinds = sorted({b.name for b in behaviours if b.is_antagonist})
            labels.append(
                [
                    b.name if b.is_antagonist or not kinds else f"normal (in {kinds[0]} runs)"
                    for b in behaviours
                ]
            )
        first = members.iloc[0]
        config = SimulationConfig(
            communication_interval=float(first.communication_interval_s),
            control_intervals_per_step=int(intervals),
            control_interval=float(first.control_interval_s),
            max_speed_per_axis=float(first.max_speed_mps),
            convergence_threshold=1e-300,
            max_steps=max(int(n_steps), 1),
        )
        result = simulate(scenarios, config)
        for index, run_id in enumerate(members.run_id):
            ours = result.run(index).broadcast_positions
            theirs = published[int(run_id)]
            replayed[int(run_id)] = ours
            error = np.hypot(*(ours[1:] - theirs[1 : len(ours)]).transpose(2, 0, 1))
            ids.append(np.full(error.size, int(run_id)))
            groups.append(np.tile(labels[index], error.shape[0]))
            deviations.append(error.ravel())
        if progress is not None:
            progress(len(members))
    return ReplayResult(
        run_ids=np.concatenate(ids),
        groups=np.concatenate(groups),
        deviations=np.concatenate(deviations),
        published=published,
        replayed=replayed,
        skipped=skipped,
    )


def _behaviour(name: str, stored: str) -> Behaviour:
    values = json.loads(stored) if stored else {}
    parameters = {
        ours: float(values[theirs])
        for theirs, ours in _STORED_PARAMETERS.items()
        if theirs in values
    }
    if name != "sneaky":
        parameters.pop("step_size", None)
    if name not in ("weibull", "aggressive_weibull"):
        parameters.pop("reach", None)
    return behaviour_from_name(name, **parameters)
