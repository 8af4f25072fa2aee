"""Simulation results as dataset tables (the schema of :mod:`swarmguard.data`)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence

import numpy as np

from swarmguard.data import DatasetTables
from swarmguard.simulation.result import SimulationResult

__all__ = ["result_tables"]


def result_tables(
    result: SimulationResult,
    first_run_id: int = 0,
    preset: str = "",
    split: str | Sequence[str] = "",
) -> DatasetTables:
    """The runs, robots and steps tables of a batch of simulated runs.

    Args:
        result: the batch.
        first_run_id: run_id of the first run; the others follow in order.
        preset: the preset's name, recorded with every run.
        split: the runs' role ("train", "validation", "tuning", "test" or ""), one for all
            or one per run.

    Returns:
        Tables in the dataset schema, one row per run, per robot, per robot and step boundary.

    Example:
        >>> from swarmguard.simulation import PRESETS, simulate
        >>> scenario = PRESETS["sim"].sample(seed=0, antagonists=["sneaky"])
        >>> tables = result_tables(simulate([scenario], PRESETS["sim"].simulation_config()))
        >>> tables.runs.num_rows, tables.robots.num_rows == scenario.n_robots
        (1, True)
    """
    config = result.config
    n_runs = len(result)
    run_ids = first_run_id + np.arange(n_runs, dtype=np.int64)
    polygons = [s.polygon for s in result.scenarios]
    settings = json.dumps(
        {"preset": preset, "simulation": dataclasses.asdict(config)}, sort_keys=True
    )
    runs = {
        "run_id": run_ids,
        "seed": np.array([-1 if s.seed is None else s.seed for s in result.scenarios]),
        "split": [split] * n_runs if isinstance(split, str) else list(split),
        "preset": [preset] * n_runs,
        "n_robots": result.n_robots,
        "n_steps": result.n_steps,
        "converged": result.converged,
        "n_vertices": np.array([p.n_vertices for p in polygons]),
        "polygon_x": [p.vertices[:, 0] for p in polygons],
        "polygon_y": [p.vertices[:, 1] for p in polygons],
        "area_m2": np.array([p.area for p in polygons]),
        "communication_interval_s": np.full(n_runs, config.communication_interval),
        "control_intervals_per_step": np.full(n_runs, config.control_intervals_per_step),
        "control_interval_s": np.full(n_runs, config.control_interval),
        "max_speed_mps": np.full(n_runs, config.max_speed_per_axis),
        "convergence_threshold_m": np.full(n_runs, config.convergence_threshold),
        "max_steps": np.full(n_runs, config.max_steps),
        "dynamics": [config.dynamics] * n_runs,
        "countermeasure": np.full(n_runs, config.countermeasure),
        "parameters_json": [settings] * n_runs,
    }

    width = result.behaviours.shape[1]
    present = np.arange(width) < result.n_robots[:, None]
    run_of_robot, robot_index = np.nonzero(present)
    variations = [s.variation for s in result.scenarios]
    rois = np.concatenate([s.rois for s in result.scenarios])
    robots = {
        "run_id": run_ids[run_of_robot],
        "robot": robot_index,
        "behaviour": result.behaviours[present].tolist(),
        "label": result.labels[present],
        "is_antagonist": np.array(
            [b.is_antagonist for s in result.scenarios for b in s.behaviours]
        ),
        "roi_x": rois[:, 0],
        "roi_y": rois[:, 1],
        "success": result.success[present],
        "lagging_wheel": np.concatenate(
            [
                np.where(s.lagging_wheels >= 0, s.lagging_wheels, v.weak_wheels)
                for s, v in zip(result.scenarios, variations, strict=True)
            ]
        ),
        "speed_limit_mps": config.max_speed_per_axis
        * np.concatenate([v.speed_limit_factors for v in variations]),
        "gain_scale": np.concatenate([v.gain_scales for v in variations]),
        "flagged_step": result.flagged_step[present],
        "behaviour_parameters_json": [
            json.dumps(dataclasses.asdict(b), sort_keys=True)
            for s in result.scenarios
            for b in s.behaviours
        ],
        "hardware_id": np.full(len(run_of_robot), -1),
    }

    horizon = result.broadcast_positions.shape[1]
    boundary = np.arange(horizon)
    cells = (boundary[None, :, None] <= result.n_steps[:, None, None]) & present[:, None, :]
    run_of_row, step_of_row, robot_of_row = np.nonzero(cells)
    padded_targets = np.concatenate(
        [result.targets, np.full((n_runs, 1, width, 2), np.nan)], axis=1
    )
    targets = padded_targets[run_of_row, step_of_row, robot_of_row]
    targets[step_of_row == result.n_steps[run_of_row]] = np.nan
    broadcast = result.broadcast_positions[cells]
    true = result.true_positions[cells]
    steps = {
        "run_id": run_ids[run_of_row],
        "step": step_of_row,
        "robot": robot_of_row,
        "time_s": step_of_row * config.communication_interval,
        "broadcast_x": broadcast[:, 0],
        "broadcast_y": broadcast[:, 1],
        "true_x": true[:, 0],
        "true_y": true[:, 1],
        "target_x": targets[:, 0],
        "target_y": targets[:, 1],
        "intermediate_x": [[]] * len(run_of_row),
        "intermediate_y": [[]] * len(run_of_row),
    }
    return DatasetTables.from_columns(runs=runs, robots=robots, steps=steps)
