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
from numpy.typing import ArrayLike, NDArray

from swarmguard.data import Dataset
from swarmguard.detection.scores import RobotScores, ScoreLayout
from swarmguard.errors import InputError
from swarmguard.geometry import ConvexPolygon, nearest_other_distances, pad_polygons
from swarmguard.identification import OneStepPredictor, one_step_residuals
from swarmguard.models.residual import (
    PREDICTION_SETTINGS,
    ResidualModel,
    residual_from_frame,
    residual_inputs,
)
from swarmguard.simulation import SimulationConfig

__all__ = [
    "predicted_step_inputs",
    "prediction_config",
    "prediction_settings",
    "sample_residual_actions",
    "score_residuals",
    "score_run_residuals",
]


def prediction_settings(config: SimulationConfig) -> dict[str, float | int | str]:
    """The loop settings a :class:`ResidualModel` keeps of how its steps are predicted.

    Example:
        >>> prediction_settings(SimulationConfig())["dynamics"]
        'hera'
    """
    return {name: getattr(config, name) for name in PREDICTION_SETTINGS}


def prediction_config(model: ResidualModel) -> SimulationConfig | None:
    """The loop settings the model predicts with; None where it keeps none (then a dataset's
    own are used)."""
    settings = model.hyperparameters.get("prediction")
    return None if settings is None else SimulationConfig(**settings)


def predicted_step_inputs(
    predictor: OneStepPredictor,
    before: NDArray[np.float64],
    after: NDArray[np.float64] | None,
    polygon: ArrayLike,
    step: int,
    *,
    participating: NDArray[np.bool_] | None = None,
    weights: NDArray[np.float64] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, NDArray[np.float64]]:
    """Drive one swarm (the predictor's only one) one predicted step from ``before`` and give
    a residual model's inputs for every robot: features, residual target and the predicted
    step.

    Args:
        predictor: of one swarm of N robots. before: (N, 2) float64, metres, where every robot
            starts the step (each drives). after: (N, 2) float64, metres, where each landed
            (None: a zero residual, for drawing).
        polygon: (V, 2) float64, metres, convex. step: the step's index (0 = first).
        participating: (N,) bool, the robots in the tessellation (None: all). weights: (N,)
            float64, square metres, their power weights (None: all 0).

    Returns:
        :func:`~swarmguard.models.residual_inputs`' features and target, and the (N, 2)
        predicted steps in metres.
    """
    vertices, counts = pad_polygons([ConvexPolygon(np.asarray(polygon, dtype=np.float64))])
    taking_part = np.ones(len(before), dtype=bool) if participating is None else participating
    predicted = predictor.predict(
        before[None],
        np.ones((1, len(before)), dtype=bool),
        vertices,
        counts,
        participating=taking_part[None],
        weights=None if weights is None else weights[None],
    )[0]
    predicted_step = predicted - before
    residual = np.zeros_like(predicted_step) if after is None else after - predicted
    features, target = residual_inputs(
        predicted_step,
        residual,
        nearest_other_distances(before[None], taking_part[None])[0],
        np.full(len(before), step),
    )
    return features, target, predicted_step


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
            (the prediction assumes that every robot stays in the tessellation). A lost
            broadcast (NaN, as a watcher records it) is held as the online detector holds it,
            so a watched run scores here as it scored live; an action is scored where a
            broadcast arrived at both of its ends.
        runs: the run ids to score; None: all.
        name: the dataset name to record for each robot; None: the folder's name.
        config: the model that predicts; None: the model's own (:func:`prediction_config`),
            else the dynamics the dataset recorded (HERA for real runs).

    Returns:
        One row per robot of the runs, in (run id, robot) order, each action with a broadcast
        at both ends valid.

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
    layout = ScoreLayout.of(dataset, runs)
    wanted = layout.runs
    recorded = dataset.runs.set_index("run_id").loc[wanted, "countermeasure"]
    guarded = wanted[recorded.to_numpy().astype(bool)]
    if guarded.size:
        raise InputError(
            f"runs: {guarded[:5].tolist()} were recorded with the countermeasure, and the "
            "residual's prediction keeps every robot in the tessellation; score runs without it"
        )
    config = config or prediction_config(model)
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
    at = (layout.rows(residuals.run_id, residuals.robot), residuals.step)
    log_likelihood = np.full((len(layout.run_id), layout.steps), np.nan)
    log_likelihood[at] = density
    valid = np.zeros(log_likelihood.shape, dtype=bool)  # each run's steps: shorter runs end early
    valid[at] = True
    return RobotScores(
        dataset=np.full(len(layout.run_id), name or dataset.path.name).astype(np.str_),
        run_id=layout.run_id,
        robot=layout.robot,
        log_likelihood=log_likelihood,
        out_of_support=np.zeros(valid.shape, dtype=bool),
        valid=valid,
        swarm_size=layout.swarm_size,
    )


def sample_residual_actions(
    model: ResidualModel, polygon: ArrayLike, positions: ArrayLike, n: int, seed: int = 0
) -> NDArray[np.float64]:
    """``n`` actions per robot from a residual model, for pictures: the step our simulator
    predicts from ``positions`` with the wheels at rest (one snapshot does not carry the
    wheels' state a moving robot has), plus residuals the model draws.

    Args:
        model: a residual model. polygon: (V, 2) float64, metres, convex.
        positions: (N, 2) float64, metres. n: samples per robot. seed: of the draw.

    Returns:
        (n, N, 2) float64, metres.
    """
    here = np.asarray(positions, dtype=np.float64)
    if here.ndim != 2 or here.shape[1] != 2:
        raise InputError(f"positions: expected (N, 2) metres, got shape {here.shape}")
    config = prediction_config(model) or SimulationConfig()
    features, _, step = predicted_step_inputs(
        OneStepPredictor(config, here[None]), here, None, polygon, step=1
    )
    model.eval()
    with torch.no_grad():
        drawn = model.sample(features, n, torch.Generator().manual_seed(seed)).double().numpy()
    return step + residual_from_frame(step, drawn)


def score_run_residuals(
    model: ResidualModel,
    polygon: ArrayLike,
    broadcast: ArrayLike,
    *,
    run_id: int = 0,
    name: str = "run",
) -> RobotScores:
    """A residual model's scores of one run given as arrays, step by step as
    :class:`~swarmguard.detection.OnlineDetector` scores it (so the two agree bit for bit).

    Args:
        model: a residual model that keeps its prediction settings.
        polygon: (V, 2) float64, metres, convex. broadcast: (T + 1, N, 2) float64, metres.
        run_id, name: what the scores record as the run and the dataset.

    Raises:
        InputError: wrong shapes, NaN or inf positions, or a model without prediction settings.
    """
    positions = np.asarray(broadcast, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[0] < 1 or positions.shape[2] != 2:
        raise InputError(f"broadcast: expected shape (T+1, N, 2), got {positions.shape}")
    if not np.all(np.isfinite(positions)):
        raise InputError("broadcast: NaN or inf positions")
    config = prediction_config(model)
    if config is None:
        raise InputError(
            "model: keeps no prediction settings; fit it with prediction=... or score a dataset "
            "(score_residuals), which records its own"
        )
    steps, n_robots = positions.shape[0] - 1, positions.shape[1]
    predictor = OneStepPredictor(config, positions[:1])
    log_likelihood = np.zeros((n_robots, steps))
    model.eval()
    for step in range(steps):
        features, target, _ = predicted_step_inputs(
            predictor, positions[step], positions[step + 1], polygon, step
        )
        with torch.no_grad():
            log_likelihood[:, step] = model.log_prob(features, target).double().numpy()
    return RobotScores(
        dataset=np.full(n_robots, name).astype(np.str_),
        run_id=np.full(n_robots, run_id, dtype=np.int64),
        robot=np.arange(n_robots, dtype=np.int32),
        log_likelihood=log_likelihood,
        out_of_support=np.zeros((n_robots, steps), dtype=bool),
        valid=np.ones((n_robots, steps), dtype=bool),
        swarm_size=np.full(n_robots, n_robots, dtype=np.int64),
    )
