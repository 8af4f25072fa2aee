"""Per-action log-likelihoods of every robot of a dataset under a motion model.

The scores are what every criterion reads: ``log p(action | context)`` of robot r's action at
step t (:meth:`swarmguard.models.MotionModel.log_score`: a density of the 2-D action in m⁻²,
or for the paper model of its 3-D encoding, as the paper scores; floored at
:data:`swarmguard.models.LOG_DENSITY_FLOOR` with an out-of-support flag), laid out as
(robots, steps) with the robots of all runs one after another. They carry only what a detector
sees (which run and robot); who a robot really is lives in the dataset
(:func:`swarmguard.data.robot_truth`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from swarmguard.data import Dataset
from swarmguard.errors import InputError
from swarmguard.features import samples_from_arrays, samples_from_dataset
from swarmguard.models import ModelInput, MotionModel, ResidualModel

__all__ = ["RobotScores", "concatenate_scores", "sample_actions", "score_dataset", "score_run"]

#: Runs encoded and scored together, one chunk per thread at a time (bounds the memory of
#: their contexts, and gives the threads enough chunks to share).
_RUNS_PER_CHUNK = 16

#: Samples per forward pass of the model.
_SAMPLES_PER_PASS = 8192


@dataclass(frozen=True, eq=False)
class RobotScores:
    """The log-likelihood of each robot's action at each step, and which robot it is.

    Attributes:
        dataset: (robots,) str, the name of the dataset each robot comes from.
        run_id: (robots,) int64. robot: (robots,) int32, the robot's index in its run.
        log_likelihood: (robots, steps) float64, the model's :meth:`~swarmguard.models.
            MotionModel.log_score`; NaN where ``valid`` is False.
        out_of_support: (robots, steps) bool, the action lay outside the model's support.
        valid: (robots, steps) bool, the robot made an action at that step (a prefix of steps).
        swarm_size: (robots,) int64, robots in the robot's swarm (its run's ``n_robots``); −1
            where not known (None: all unknown). Thresholds by swarm size read it.
    """

    dataset: NDArray[np.str_]
    run_id: NDArray[np.int64]
    robot: NDArray[np.int32]
    log_likelihood: NDArray[np.float64]
    out_of_support: NDArray[np.bool_]
    valid: NDArray[np.bool_]
    swarm_size: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        robots = len(self.run_id)
        sizes = np.full(robots, -1) if self.swarm_size is None else self.swarm_size
        object.__setattr__(self, "swarm_size", np.asarray(sizes, dtype=np.int64))
        for field in fields(self):
            value = getattr(self, field.name)
            if len(value) != robots:
                raise InputError(f"RobotScores.{field.name}: {len(value)} rows, expected {robots}")
        shape = self.valid.shape
        if self.log_likelihood.shape != shape or self.out_of_support.shape != shape:
            raise InputError(
                f"RobotScores: log_likelihood {self.log_likelihood.shape}, out_of_support "
                f"{self.out_of_support.shape} and valid {shape} must have one shape"
            )

    def __len__(self) -> int:
        """Number of robots."""
        return len(self.run_id)

    def select(self, rows: NDArray[np.bool_] | NDArray[np.int64]) -> RobotScores:
        """The robots at ``rows``: a bool mask (``scores.run_id < 40``) or indices."""
        return RobotScores(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})


def concatenate_scores(parts: Sequence[RobotScores]) -> RobotScores:
    """The robots of several score sets, steps padded to the longest (invalid, NaN).

    Example:
        >>> part = RobotScores(np.array(["a"]), np.array([0]), np.array([0], np.int32),
        ...     np.zeros((1, 2)), np.zeros((1, 2), bool), np.ones((1, 2), bool))
        >>> concatenate_scores([part, part.select(np.array([0]))]).valid.shape
        (2, 2)
    """
    if not parts:
        raise InputError("parts: expected at least one RobotScores")
    steps = max(part.valid.shape[1] for part in parts)

    def padded(array: NDArray, fill: object) -> NDArray:
        width = steps - array.shape[1]
        return np.pad(array, ((0, 0), (0, width)), constant_values=fill)

    return RobotScores(
        **{
            f.name: np.concatenate([getattr(p, f.name) for p in parts])
            for f in fields(RobotScores)
            if f.name not in ("log_likelihood", "out_of_support", "valid")
        },
        log_likelihood=np.concatenate([padded(p.log_likelihood, np.nan) for p in parts]),
        out_of_support=np.concatenate([padded(p.out_of_support, False) for p in parts]),
        valid=np.concatenate([padded(p.valid, False) for p in parts]),
    )


@dataclass(frozen=True, eq=False)
class ScoreLayout:
    """Where each robot of some runs of a dataset goes in :class:`RobotScores`: one row per
    robot, in (run id, robot) order, one column per step.

    Attributes:
        runs: (R,) int64, the run ids scored, sorted. run_id: (M,) int64 and robot: (M,)
            int32, each row's robot. swarm_size: (M,) int64, robots in its run.
        steps: columns, the longest run's steps. first_row: (R,) int64, each run's first row.
    """

    runs: NDArray[np.int64]
    run_id: NDArray[np.int64]
    robot: NDArray[np.int32]
    swarm_size: NDArray[np.int64]
    steps: int
    first_row: NDArray[np.int64]

    @classmethod
    def of(cls, dataset: Dataset, runs: Sequence[int] | None) -> ScoreLayout:
        """The layout of ``runs`` (None: every run) of ``dataset``.

        Raises:
            InputError: an id that is not a run of the dataset.
        """
        run_table = dataset.runs.set_index("run_id")
        known = run_table.index.to_numpy()
        wanted = np.sort(known if runs is None else np.asarray(runs, np.int64)).astype(np.int64)
        unknown = np.setdiff1d(wanted, known)
        if unknown.size:
            raise InputError(f"runs: {unknown[:5].tolist()} are not runs of {dataset.path}")
        robots = dataset.robots
        keep = np.isin(robots["run_id"].to_numpy(), wanted)
        run_id = robots["run_id"].to_numpy()[keep].astype(np.int64)
        first_row = np.cumsum(np.bincount(np.searchsorted(wanted, run_id), minlength=len(wanted)))
        return cls(
            runs=wanted,
            run_id=run_id,
            robot=robots["robot"].to_numpy()[keep].astype(np.int32),
            swarm_size=run_table.loc[run_id, "n_robots"].to_numpy().astype(np.int64),
            steps=int(run_table.loc[wanted, "n_steps"].to_numpy().max(initial=0)),
            first_row=np.concatenate([[0], first_row[:-1]]).astype(np.int64),
        )

    def rows(self, run_ids: NDArray[np.int64], robots: NDArray[np.int32]) -> NDArray[np.int64]:
        """The row of each (run id, robot)."""
        return self.first_row[np.searchsorted(self.runs, run_ids)] + robots


@contextlib.contextmanager
def _chunk_mapper(threads: int) -> Iterator[Callable[..., Iterator]]:
    """``map`` over chunks, on ``threads`` threads: the calling thread alone for one; else a
    pool, with torch's intra-op threads at 1 until it closes (each chunk's work then runs on
    the thread that scores it)."""
    if threads == 1:
        yield map
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with ThreadPoolExecutor(threads, thread_name_prefix="swarmguard-score") as pool:
            yield pool.map
    finally:
        torch.set_num_threads(before)


def score_dataset(
    model: MotionModel | ResidualModel,
    dataset: Dataset,
    *,
    runs: Sequence[int] | None = None,
    name: str | None = None,
    on_runs: Callable[[int], None] | None = None,
    threads: int | None = None,
) -> RobotScores:
    """Score every robot's every action of a dataset's runs, in chunks of runs.

    With several threads, each thread encodes and scores chunks of its own with one torch
    thread (torch's intra-op threads are set to 1 meanwhile, then restored): the encoding
    runs beside the model, and the small matrix products of a chunk waste no time waiting
    for each other. The scores are the same whatever the threads.

    A :class:`~swarmguard.models.ResidualModel` scores the robots' one-step residuals instead
    (:func:`~swarmguard.detection.score_residuals`), on the calling thread.

    Args:
        model: a trained model (its encoder encodes the contexts), or a residual model.
        dataset: a dataset read with all three tables.
        runs: the run ids to score; None: all.
        name: the dataset name to record for each robot; None: the folder's name.
        on_runs: called with the number of runs after each chunk of runs is scored
            (progress), in the calling thread.
        threads: how many chunks to score at once (>= 1); None: ``torch.get_num_threads()``,
            so a process that gave torch one thread scores in one.

    Returns:
        One row per robot of the runs, in (run id, robot) order.

    Raises:
        InputError: an unknown run id (see :func:`swarmguard.features.samples_from_dataset`),
            ``threads`` below 1, or a run that the trust defence weighed (``swarmguard watch
            --trust-weight``): its robots' power weights are not in the dataset.
    """
    trust = dataset.manifest.get("job", {}).get("trust")
    if trust is not None:
        raise InputError(
            f"dataset: {dataset.path} was recorded with the trust defence ({trust}), whose power "
            "weights reshaped the robots' cells and are not in the dataset, so offline scores "
            "would judge the robots in cells they did not have; the watcher's decisions are in "
            "its robots table (flagged_step)"
        )
    if threads is None:
        threads = torch.get_num_threads()
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise InputError(f"threads: expected a whole number >= 1, got {threads!r}")
    if isinstance(model, ResidualModel):
        from swarmguard.detection.residual import score_residuals  # it builds on this module

        scores = score_residuals(model, dataset, runs=runs, name=name)
        if on_runs is not None:
            on_runs(len(np.unique(scores.run_id)))
        return scores
    layout = ScoreLayout.of(dataset, runs)
    wanted, shape = layout.runs, (len(layout.run_id), layout.steps)
    log_likelihood = np.full(shape, np.nan)
    out_of_support = np.zeros(shape, dtype=bool)
    valid = np.zeros(shape, dtype=bool)  # an action is valid once it is scored
    model.eval()

    def score_chunk(chunk: NDArray[np.int64]) -> tuple[tuple[NDArray, NDArray], NDArray, NDArray]:
        samples = samples_from_dataset(dataset, runs=chunk.tolist(), encoder=model.encoder)
        inputs = ModelInput.from_context(samples.context)
        actions = torch.as_tensor(samples.actions, dtype=torch.float32)
        parts = []
        with torch.no_grad():
            for first in range(0, len(samples), _SAMPLES_PER_PASS):
                part = slice(first, first + _SAMPLES_PER_PASS)
                parts.append(model.log_score(inputs[part], actions[part]))
        density = torch.cat([d for d, _ in parts]) if parts else torch.zeros(0)
        outside = torch.cat([o for _, o in parts]) if parts else torch.zeros(0, dtype=torch.bool)
        rows = layout.rows(samples.run_ids, samples.robots)
        return (rows, samples.steps), density.double().numpy(), outside.numpy()

    chunks = [wanted[s : s + _RUNS_PER_CHUNK] for s in range(0, len(wanted), _RUNS_PER_CHUNK)]
    with _chunk_mapper(threads) as map_chunks:
        for chunk, (at, density, outside) in zip(
            chunks, map_chunks(score_chunk, chunks), strict=True
        ):
            log_likelihood[at] = density
            out_of_support[at] = outside
            valid[at] = True
            if on_runs is not None:
                on_runs(len(chunk))
    return RobotScores(
        dataset=np.full(len(layout.run_id), name or dataset.path.name).astype(np.str_),
        run_id=layout.run_id,
        robot=layout.robot,
        log_likelihood=log_likelihood,
        out_of_support=out_of_support,
        valid=valid,
        swarm_size=layout.swarm_size,
    )


def score_run(
    model: MotionModel | ResidualModel,
    polygon: ArrayLike,
    broadcast: ArrayLike,
    *,
    run_id: int = 0,
    name: str = "run",
) -> RobotScores:
    """Score one run given as arrays: what a detector sees of it, e.g. a
    :class:`swarmguard.simulation.RunRecord`'s polygon and broadcast positions. Each step is
    one forward pass of the model, as :class:`~swarmguard.detection.OnlineDetector` scores it,
    so the two agree bit for bit.

    Args:
        model: a trained model, or a residual model
            (:func:`~swarmguard.detection.residual.score_run_residuals`).
        polygon: (V, 2) float64, metres. broadcast: (T + 1, N, 2) float64, metres.
        run_id, name: what the scores record as the run and the dataset.

    Raises:
        InputError: wrong shapes, NaN or inf positions.

    Example:
        >>> from swarmguard.models import build_model
        >>> broadcast = [[[1.0, 1.0], [3.0, 1.0]], [[1.5, 1.0], [3.0, 2.0]]]
        >>> scores = score_run(build_model("set"), [[0, 0], [4, 0], [4, 4], [0, 4]], broadcast)
        >>> scores.log_likelihood.shape, bool(scores.valid.all())
        ((2, 1), True)
    """
    if isinstance(model, ResidualModel):
        from swarmguard.detection.residual import score_run_residuals

        return score_run_residuals(model, polygon, broadcast, run_id=run_id, name=name)
    samples = samples_from_arrays(polygon, broadcast, run_id, encoder=model.encoder)
    n_robots = np.asarray(broadcast).shape[1]
    steps = len(samples) // max(n_robots, 1)
    inputs = ModelInput.from_context(samples.context)
    actions = torch.as_tensor(samples.actions, dtype=torch.float32)
    model.eval()
    parts = []
    with torch.no_grad():  # one pass per step, as an online detector scores (bit for bit)
        for step in range(steps):
            rows = slice(step * n_robots, (step + 1) * n_robots)
            parts.append(model.log_score(inputs[rows], actions[rows]))
    density = torch.cat([d for d, _ in parts]) if parts else torch.zeros(0)
    outside = torch.cat([o for _, o in parts]) if parts else torch.zeros(0, dtype=torch.bool)
    return RobotScores(
        dataset=np.full(n_robots, name).astype(np.str_),
        run_id=np.full(n_robots, run_id, dtype=np.int64),
        robot=np.arange(n_robots, dtype=np.int32),
        log_likelihood=density.double().numpy().reshape(steps, n_robots).T.copy(),
        out_of_support=outside.numpy().reshape(steps, n_robots).T.copy(),
        valid=np.ones((n_robots, steps), dtype=bool),
        swarm_size=np.full(n_robots, n_robots, dtype=np.int64),
    )


def sample_actions(
    model: MotionModel | ResidualModel,
    polygon: ArrayLike,
    positions: ArrayLike,
    n: int,
    seed: int = 0,
) -> NDArray[np.float64]:
    """``n`` actions per robot from the model's p(action | context), for pictures (a residual
    model's: :func:`~swarmguard.detection.residual.sample_residual_actions`).

    Args:
        model: a trained model. polygon: (V, 2) float64, metres.
        positions: (N, 2) float64, metres, the broadcast positions the contexts come from.
        n: samples per robot. seed: of the draw.

    Returns:
        (n, N, 2) float64, metres.

    Example:
        >>> from swarmguard.models import build_model
        >>> sample_actions(build_model("set"), [[0, 0], [4, 0], [4, 4], [0, 4]],
        ...                [[1.0, 1.0], [3.0, 1.0]], n=5).shape
        (5, 2, 2)
    """
    if isinstance(model, ResidualModel):
        from swarmguard.detection.residual import sample_residual_actions

        return sample_residual_actions(model, polygon, positions, n, seed)
    here = np.asarray(positions, dtype=np.float64)
    if here.ndim != 2 or here.shape[1] != 2:
        raise InputError(f"positions: expected (N, 2) metres, got shape {here.shape}")
    samples = samples_from_arrays(polygon, np.stack([here, here]), encoder=model.encoder)
    model.eval()
    with torch.no_grad():
        drawn = model.sample(
            ModelInput.from_context(samples.context), n, torch.Generator().manual_seed(seed)
        )
    return drawn.double().numpy()


def expected_actions(
    model: MotionModel | ResidualModel,
    polygon: ArrayLike,
    positions: ArrayLike,
    n: int = 16,
    seed: int = 0,
) -> NDArray[np.float64]:
    """The action the model expects of each robot: the mean of ``n`` it draws at the robot's
    context (see :func:`sample_actions`).

    Returns:
        (N, 2) float64, metres, displacements from ``positions``.

    Example:
        >>> from swarmguard.models import build_model
        >>> expected_actions(build_model("set"), [[0, 0], [4, 0], [4, 4], [0, 4]],
        ...                  [[1.0, 1.0], [3.0, 1.0]]).shape
        (2, 2)
    """
    return sample_actions(model, polygon, positions, n, seed).mean(axis=0)
