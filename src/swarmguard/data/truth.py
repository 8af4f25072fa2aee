"""What a dataset knows of its robots and a detector must not see: who each robot really is.

Scores and decisions carry only what a detector sees (run, robot, broadcast positions);
calibration (which robots are normal) and evaluation (which were antagonists, which succeeded)
join this ground truth to them by (run, robot).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.data.reader import Dataset
from swarmguard.errors import DatasetError, InputError

__all__ = ["RobotTruth", "robot_truth"]


@dataclass(frozen=True, eq=False)
class RobotTruth:
    """The ground truth of N robots, in the order they were asked for.

    Attributes:
        behaviour: (N,) str, e.g. ``"normal"``, ``"spoofing"``.
        label: (N,) int32, the class label (0: normal; also a sneaky robot that never turned
            sneaky).
        is_antagonist: (N,) bool. success: (N,) bool, the behaviour reached its goal.
    """

    behaviour: NDArray[np.str_]
    label: NDArray[np.int32]
    is_antagonist: NDArray[np.bool_]
    success: NDArray[np.bool_]

    @property
    def normal(self) -> NDArray[np.bool_]:
        """(N,) bool: robots of the normal behaviour (what calibration may use)."""
        return self.behaviour == "normal"

    @staticmethod
    def concatenate(parts: Sequence[RobotTruth]) -> RobotTruth:
        """The robots of several parts, one after another."""
        if not parts:
            raise InputError("parts: expected at least one RobotTruth")
        return RobotTruth(
            **{
                f.name: np.concatenate([getattr(p, f.name) for p in parts])
                for f in fields(RobotTruth)
            }
        )


def robot_truth(dataset: Dataset, run_id: ArrayLike, robot: ArrayLike) -> RobotTruth:
    """The truth of robots ``(run_id[i], robot[i])`` of ``dataset``, in that order.

    Raises:
        DatasetError: the robots table was not read.
        InputError: a robot the dataset does not hold, or run ids and robots of other lengths.

    Example:
        >>> import tempfile
        >>> from swarmguard.data import DatasetWriter, example_tables, read_dataset
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     writer = DatasetWriter(folder, {"command": "example"})
        ...     writer.write_shard(0, example_tables(n_runs=2, n_robots=3, n_steps=2))
        ...     truth = robot_truth(read_dataset(writer.finish()), [1, 0], [2, 0])
        >>> truth.behaviour.tolist(), truth.normal.tolist()
        (['normal', 'normal'], [True, True])
    """
    if dataset.robots is None:
        raise DatasetError(f"{dataset.path}: read the robots table to know its robots")
    runs, robots = np.asarray(run_id, dtype=np.int64), np.asarray(robot, dtype=np.int64)
    if runs.shape != robots.shape or runs.ndim != 1:
        raise InputError(f"run_id {runs.shape} and robot {robots.shape}: expected one length")
    table = dataset.robots
    keys = _keys(table["run_id"].to_numpy(), table["robot"].to_numpy())
    order = np.argsort(keys, kind="stable")
    wanted = _keys(runs, robots)
    at = np.minimum(np.searchsorted(keys, wanted, sorter=order), len(keys) - 1)
    rows = order[at] if len(keys) else np.zeros(0, dtype=np.int64)
    missing = np.flatnonzero(~np.isin(wanted, keys))
    if missing.size:
        first = missing[0]
        raise InputError(
            f"{dataset.path}: holds no robot {robots[first]} of run {runs[first]}; join only "
            "scores of this dataset to it"
        )
    return RobotTruth(
        behaviour=table["behaviour"].to_numpy()[rows].astype(np.str_),
        label=table["label"].to_numpy()[rows].astype(np.int32),
        is_antagonist=table["is_antagonist"].to_numpy()[rows].astype(bool),
        success=table["success"].to_numpy()[rows].astype(bool),
    )


def _keys(run_id: NDArray[np.integer], robot: NDArray[np.integer]) -> NDArray[np.int64]:
    """One int64 per (run, robot): robots of a run are fewer than 2^20."""
    return run_id.astype(np.int64) * (1 << 20) + robot.astype(np.int64)
