"""A tiny made-up dataset for examples, doctests and tests of code that reads datasets."""

from __future__ import annotations

import numpy as np

from swarmguard.checks import check_count
from swarmguard.data.schema import DatasetTables

__all__ = ["example_tables"]


def example_tables(
    n_runs: int = 1, n_robots: int = 2, n_steps: int = 1, *, first_run_id: int = 0
) -> DatasetTables:
    """Valid tables of ``n_runs`` runs whose robots drift towards the centre of a 10 m square.

    The numbers follow no dynamics: robot ``i`` starts at (1 + i, 1) m and halves its distance to
    (5, 5) m every step; it broadcasts its true position and its target is the next position.

    Args:
        n_runs: R >= 1 runs, with run ids ``first_run_id .. first_run_id + R - 1``.
        n_robots: N >= 1 robots per run, all normal (label 0).
        n_steps: T >= 0 steps per run, one second each.
        first_run_id: run id of the first run.

    Returns:
        The tables: R runs, R·N robots, R·(T+1)·N step rows.

    Raises:
        ConfigurationError: a count is out of range.

    Example:
        >>> tables = example_tables(n_runs=1, n_robots=2, n_steps=1)
        >>> steps = tables.steps.to_pydict()
        >>> steps["step"], steps["robot"], steps["true_x"], steps["target_x"]
        ([0, 0, 1, 1], [0, 1, 0, 1], [1.0, 2.0, 3.0, 3.5], [3.0, 3.5, nan, nan])
    """
    check_count("n_runs", n_runs)
    check_count("n_robots", n_robots)
    check_count("n_steps", n_steps, minimum=0)
    check_count("first_run_id", first_run_id, minimum=0)
    R, N, T = n_runs, n_robots, n_steps
    run_ids = first_run_id + np.arange(R, dtype=np.int64)
    start = np.stack([1.0 + np.arange(N), np.ones(N)], axis=-1)  # (N, 2) metres
    shrink = 0.5 ** np.arange(T + 2, dtype=np.float64)  # (T+2,)
    true = 5.0 + (start - 5.0) * shrink[:, None, None]  # (T+2, N, 2)
    targets = true[1:].copy()
    targets[-1] = np.nan  # no target at the last boundary t = T
    grid = (R, T + 1, N)

    def per_step(values: np.ndarray) -> np.ndarray:  # (T+1, N) -> (R·(T+1)·N,)
        return np.broadcast_to(values, grid).ravel()

    runs = {
        "run_id": run_ids,
        "seed": run_ids,
        "split": ["train"] * R,
        "preset": ["example"] * R,
        "n_robots": [N] * R,
        "n_steps": [T] * R,
        "converged": [True] * R,
        "n_vertices": [4] * R,
        "polygon_x": [np.array([0.0, 10.0, 10.0, 0.0])] * R,
        "polygon_y": [np.array([0.0, 0.0, 10.0, 10.0])] * R,
        "area_m2": [100.0] * R,
        "communication_interval_s": [1.0] * R,
        "control_intervals_per_step": [10] * R,
        "control_interval_s": [0.1] * R,
        "max_speed_mps": [0.5] * R,
        "convergence_threshold_m": [0.01] * R,
        "max_steps": [max(T, 1)] * R,
        "dynamics": ["kinematic"] * R,
        "countermeasure": [False] * R,
        "parameters_json": ['{"example": true}'] * R,
    }
    robots = {
        "run_id": np.repeat(run_ids, N),
        "robot": np.tile(np.arange(N), R),
        "behaviour": ["normal"] * (R * N),
        "label": np.zeros(R * N, dtype=np.int32),
        "is_antagonist": np.zeros(R * N, dtype=bool),
        "roi_x": np.full(R * N, np.nan),
        "roi_y": np.full(R * N, np.nan),
        "success": np.ones(R * N, dtype=bool),
        "lagging_wheel": np.full(R * N, -1, dtype=np.int8),
        "speed_limit_mps": np.full(R * N, 0.5),
        "gain_scale": np.ones(R * N),
        "flagged_step": np.full(R * N, -1, dtype=np.int32),
        "behaviour_parameters_json": ["{}"] * (R * N),
        "hardware_id": np.full(R * N, -1, dtype=np.int32),
    }
    steps = {
        "run_id": np.repeat(run_ids, (T + 1) * N),
        "step": per_step(np.arange(T + 1)[:, None]),
        "robot": per_step(np.arange(N)[None, :]),
        "time_s": per_step(np.arange(T + 1, dtype=np.float64)[:, None]),
        "broadcast_x": per_step(true[:-1, :, 0]),
        "broadcast_y": per_step(true[:-1, :, 1]),
        "true_x": per_step(true[:-1, :, 0]),
        "true_y": per_step(true[:-1, :, 1]),
        "target_x": per_step(targets[:, :, 0]),
        "target_y": per_step(targets[:, :, 1]),
        "intermediate_x": [[] for _ in range(R * (T + 1) * N)],
        "intermediate_y": [[] for _ in range(R * (T + 1) * N)],
    }
    return DatasetTables.from_columns(runs, robots, steps)
