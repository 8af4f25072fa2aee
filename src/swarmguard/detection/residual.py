"""Scores of the one-step residual: each robot's recorded step against the step our HERA
simulator predicts from the broadcasts (:func:`swarmguard.identification.one_step_residuals`),
scored by a learned :class:`~swarmguard.models.residual.ResidualModel`, laid out as every
detector's scores are (:class:`~swarmguard.detection.RobotScores`), so that the criteria and
their calibration read them unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from swarmguard.data import Dataset
from swarmguard.detection.scores import RobotScores, chosen_runs
from swarmguard.errors import InputError
from swarmguard.identification import one_step_residuals
from swarmguard.models.residual import ResidualModel, residual_inputs
from swarmguard.simulation import SimulationConfig

__all__ = ["score_residuals"]


def score_residuals(
    model: ResidualModel,
    dataset: Dataset,
    *,
    runs: Sequence[int] | None = None,
    name: str | None = None,
    config: SimulationConfig | None = None,
) -> RobotScores:
    """The log density (m⁻²) of every robot's one-step residual at every step.

    Args:
        model: a trained residual model.
        dataset: a dataset read with all three tables, of runs without the countermeasure
            (the prediction assumes that every robot stays in the tessellation).
        runs: the run ids to score; None: all.
        name: the dataset name to record for each robot; None: the folder's name.
        config: the model that predicts; None: the dynamics the dataset recorded (HERA for
            real runs).

    Returns:
        One row per robot of the runs, in (run id, robot) order; an action is valid up to the
        robot's first step without a finite residual (a lost broadcast ends what is scored).

    Raises:
        InputError: runs recorded with the countermeasure, or an unknown run id.

    Example:
        >>> import tempfile
        >>> from swarmguard.data import read_dataset
        >>> from swarmguard.simulation import load_preset
        >>> from swarmguard.simulation.generate import DatasetJob, generate_dataset
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     job = DatasetJob(runs=2, preset=load_preset("hera-lab"))
        ...     dataset = read_dataset(generate_dataset(folder, job, 1))
        ...     scores = score_residuals(ResidualModel(), dataset)
        >>> scores.valid.shape[0] == len(dataset.robots), bool(scores.valid[:, 0].all())
        (True, True)
    """
    table = dataset.runs.set_index("run_id")
    wanted = chosen_runs(dataset, runs)
    guarded = wanted[table.loc[wanted, "countermeasure"].to_numpy().astype(bool)]
    if guarded.size:
        raise InputError(
            f"runs: {guarded[:5].tolist()} were recorded with the countermeasure, and the "
            "residual's prediction keeps every robot in the tessellation; score runs without it"
        )
    residuals = one_step_residuals(dataset, config, runs=wanted.tolist(), behaviours=None)
    features, target = residual_inputs(
        residuals.predicted_action,
        residuals.residual,
        residuals.nearest_neighbour_m,
        residuals.step,
    )
    model.eval()
    with torch.no_grad():
        density = model.log_prob(features, target).double().numpy()
    density[~(np.isfinite(residuals.residual).all(axis=1))] = np.nan
    robots = dataset.robots
    keep = np.isin(robots["run_id"].to_numpy(), wanted)
    run_id = robots["run_id"].to_numpy()[keep].astype(np.int64)
    robot = robots["robot"].to_numpy()[keep].astype(np.int32)
    order = np.lexsort((robot, run_id))
    run_id, robot = run_id[order], robot[order]
    steps = int(table.loc[wanted, "n_steps"].max())
    row = np.searchsorted(
        run_id * (robot.max(initial=0) + 1) + robot,
        residuals.run_id * (robot.max(initial=0) + 1) + residuals.robot,
    )
    log_likelihood = np.full((len(run_id), steps), np.nan)
    log_likelihood[row, residuals.step] = density
    valid = np.cumprod(np.isfinite(log_likelihood), axis=1).astype(bool)
    return RobotScores(
        dataset=np.full(len(run_id), name or dataset.path.name).astype(np.str_),
        run_id=run_id,
        robot=robot,
        log_likelihood=np.where(valid, log_likelihood, np.nan),
        out_of_support=np.zeros(valid.shape, dtype=bool),
        valid=valid,
        swarm_size=table.loc[run_id, "n_robots"].to_numpy().astype(np.int64),
    )
