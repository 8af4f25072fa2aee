"""Dataset tables of a run observed on a lab's bus: broadcasts only, nobody's truth known."""

from __future__ import annotations

import json

import numpy as np
from numpy.typing import ArrayLike

from swarmguard.data.schema import DatasetTables
from swarmguard.errors import InputError

__all__ = ["UNKNOWN_BEHAVIOUR", "observed_run_tables"]

#: The behaviour of a robot whose truth the recording does not know.
UNKNOWN_BEHAVIOUR = "unknown"


def observed_run_tables(
    *,
    run_id: int,
    polygon: ArrayLike,
    broadcast: ArrayLike,
    robot_ids: ArrayLike,
    times_s: ArrayLike,
    interval_s: float,
    countermeasure: bool = False,
    flagged_step: ArrayLike | None = None,
    source: str = "lcm",
) -> DatasetTables:
    """One observed run as dataset tables.

    Args:
        run_id: the run's id.
        polygon: (V, 2) float64, metres, each vertex once.
        broadcast: (T + 1, N, 2) float64, metres; NaN where a robot's broadcast of a boundary
            did not arrive (``samples_from_dataset`` then reads the robot as absent there).
        robot_ids: (N,) int, each robot's id on the bus (``hardware_id``).
        times_s: (T + 1,) float64, seconds since the first boundary (NaN for a boundary lost
            whole).
        interval_s: seconds between the robots' broadcasts.
        countermeasure: the swarm excluded the robots flagged.
        flagged_step: (N,) int, the step after which a detector watching first flagged each
            robot (-1: never; default: none flagged).
        source: where it came from, recorded in ``preset``.

    Raises:
        InputError: arrays of disagreeing shapes, or no boundary.

    Example:
        >>> tables = observed_run_tables(
        ...     run_id=0, polygon=[[0, 0], [4, 0], [4, 4], [0, 4]],
        ...     broadcast=[[[1, 1], [3, 3]], [[1.2, 1], [np.nan, np.nan]]], robot_ids=[4, 7],
        ...     times_s=[0.0, 3.0], interval_s=3.0)
        >>> tables.steps.num_rows, tables.robots.column("behaviour").to_pylist()
        (4, ['unknown', 'unknown'])
    """
    positions = np.asarray(broadcast, dtype=np.float64)
    vertices = np.asarray(polygon, dtype=np.float64)
    ids = np.asarray(robot_ids, dtype=np.int64)
    times = np.asarray(times_s, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 2 or positions.shape[0] < 1:
        raise InputError(f"broadcast: expected (T + 1 >= 1, N, 2) metres, got {positions.shape}")
    boundaries, n_robots = positions.shape[:2]
    if ids.shape != (n_robots,) or times.shape != (boundaries,):
        raise InputError(
            f"robot_ids {ids.shape} and times_s {times.shape} must match broadcast "
            f"{positions.shape}"
        )
    following = np.roll(vertices, -1, axis=0)
    area = 0.5 * abs(np.sum(vertices[:, 0] * following[:, 1] - vertices[:, 1] * following[:, 0]))
    runs = {
        "run_id": [run_id],
        "seed": [-1],
        "split": [""],
        "preset": [f"observed-{source}"],
        "n_robots": [n_robots],
        "n_steps": [boundaries - 1],
        "converged": [False],
        "n_vertices": [len(vertices)],
        "polygon_x": [vertices[:, 0]],
        "polygon_y": [vertices[:, 1]],
        "area_m2": [area],
        "communication_interval_s": [interval_s],
        "control_intervals_per_step": [-1],
        "control_interval_s": [np.nan],
        "max_speed_mps": [np.nan],
        "convergence_threshold_m": [np.nan],
        "max_steps": [-1],
        "dynamics": ["hardware"],
        "countermeasure": [countermeasure],
        "parameters_json": [json.dumps({"source": source})],
    }
    robots = {
        "run_id": np.full(n_robots, run_id),
        "robot": np.arange(n_robots),
        "behaviour": [UNKNOWN_BEHAVIOUR] * n_robots,
        "label": np.full(n_robots, -1),
        "is_antagonist": np.zeros(n_robots, dtype=bool),
        "roi_x": np.full(n_robots, np.nan),
        "roi_y": np.full(n_robots, np.nan),
        "success": np.zeros(n_robots, dtype=bool),
        "lagging_wheel": np.full(n_robots, -1),
        "speed_limit_mps": np.full(n_robots, np.nan),
        "gain_scale": np.full(n_robots, np.nan),
        "flagged_step": (
            np.full(n_robots, -1) if flagged_step is None else np.asarray(flagged_step, np.int64)
        ),
        "behaviour_parameters_json": ["{}"] * n_robots,
        "hardware_id": ids,
    }
    cells = boundaries * n_robots
    steps = {
        "run_id": np.full(cells, run_id),
        "step": np.repeat(np.arange(boundaries), n_robots),
        "robot": np.tile(np.arange(n_robots), boundaries),
        "time_s": np.repeat(times, n_robots),
        "broadcast_x": positions[..., 0].ravel(),
        "broadcast_y": positions[..., 1].ravel(),
        "true_x": np.full(cells, np.nan),
        "true_y": np.full(cells, np.nan),
        "target_x": np.full(cells, np.nan),
        "target_y": np.full(cells, np.nan),
        "intermediate_x": [np.zeros(0)] * cells,
        "intermediate_y": [np.zeros(0)] * cells,
    }
    return DatasetTables.from_columns(runs=runs, robots=robots, steps=steps)
