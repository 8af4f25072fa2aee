"""(context, action) samples of runs: what a detector learns from and scores.

One sample per robot per step ``t = 0..T−1``: the context is encoded from the broadcast positions
at ``t`` and the action is ``broadcast[t + 1] − broadcast[t]`` in metres. Every robot of a run is
present in every context: a dataset stores only the first step a robot was flagged, not which
robots a countermeasure excluded at each step, so no robot is left out here. A broadcast that did
not arrive (NaN in a dataset observed on a bus) gives its robot no action that starts or ends at
that boundary; the others see it where it last broadcast, for up to
:data:`HELD_BROADCAST_STEPS` boundaries, as robots keep the last message they received.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.data import Dataset
from swarmguard.errors import DatasetError, InputError
from swarmguard.features.context import lloyd_targets
from swarmguard.features.encoders import PAPER_ENCODER, ContextBatch, ContextEncoder

__all__ = [
    "HELD_BROADCAST_STEPS",
    "SETTLE_STEPS",
    "SETTLE_TARGET_SHIFT_M",
    "Samples",
    "displaced_by_exclusion",
    "held_broadcasts",
    "samples_from_arrays",
    "samples_from_dataset",
]

#: Boundaries for which a robot whose broadcasts stopped arriving stays in the others' contexts
#: at its last broadcast position.
HELD_BROADCAST_STEPS = 3

#: Actions left unscored of a robot whose cell an exclusion just changed: the models learned
#: from swarms that never lose a robot, and a robot swerving to its new target is what they
#: find improbable (docs/detection.md measures it).
SETTLE_STEPS = 2

#: Metres: the shift of a robot's Lloyd target by an exclusion that makes it settle.
SETTLE_TARGET_SHIFT_M = 0.01

#: Samples per encoder call of :func:`samples_from_dataset` (bounds its temporary memory).
_CHUNK_SAMPLES = 1 << 16

_COUNTS = ("n_robots", "n_steps", "n_vertices")


@dataclass(frozen=True, eq=False)
class Samples:
    """B (context, action) samples with where each came from.

    Attributes:
        context: the contexts, as the encoder made them.
        actions: (B, 2) float64, metres: ``broadcast[t + 1] − broadcast[t]``.
        run_ids: (B,) int64, the run of each sample.
        steps: (B,) int32, the step t of each sample.
        robots: (B,) int32, the robot of each sample within its run.
    """

    context: ContextBatch
    actions: NDArray[np.float64]
    run_ids: NDArray[np.int64]
    steps: NDArray[np.int32]
    robots: NDArray[np.int32]

    def __len__(self) -> int:
        """Number of samples B."""
        return int(self.actions.shape[0])


def _check_names(name: str, values: object, shape: tuple[int, ...]) -> NDArray[np.str_]:
    array = np.asarray(values)
    if array.shape != shape or not (
        array.dtype.kind == "U"
        or (array.dtype.kind == "O" and all(isinstance(value, str) for value in array.flat))
    ):
        raise InputError(f"{name}: expected {shape} strings, got {array.dtype} {array.shape}")
    return array.astype(np.str_)


def samples_from_arrays(
    polygon: ArrayLike,
    broadcast: ArrayLike,
    run_id: int = 0,
    *,
    rng: np.random.Generator | None = None,
    encoder: ContextEncoder = PAPER_ENCODER,
) -> Samples:
    """The samples of one run: B = T · N, ordered by step, then robot.

    Args:
        polygon: (V, 2) float64, metres; the deployment area, each vertex once.
        broadcast: (T+1, N, 2) float64, metres; broadcast positions at t = 0..T.
        run_id: the run id the samples carry.
        rng: if given, shuffles the rows of each context (see :func:`paper_context`).
        encoder: the context encoding (a model's ``encoder``).

    Returns:
        The run's samples.

    Raises:
        InputError: wrong shapes, NaN or inf positions.

    Example:
        >>> broadcast = [[[1.0, 1.0], [3.0, 1.0]], [[1.5, 1.0], [3.0, 2.0]]]
        >>> samples = samples_from_arrays([[0, 0], [4, 0], [4, 4], [0, 4]], broadcast)
        >>> len(samples), samples.context.sets[0].rows.shape, samples.actions.tolist()
        (2, (2, 9, 5), [[0.5, 0.0], [0.0, 1.0]])
    """
    positions = np.asarray(broadcast, dtype=np.float64)
    vertices = np.asarray(polygon, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[0] < 1 or positions.shape[2] != 2:
        raise InputError(f"broadcast: expected shape (T+1, N, 2), got {positions.shape}")
    if vertices.ndim != 2 or vertices.shape[0] < 3 or vertices.shape[1] != 2:
        raise InputError(f"polygon: expected shape (V >= 3, 2), got {vertices.shape}")
    T, N = positions.shape[0] - 1, positions.shape[1]
    if not np.all(np.isfinite(positions)):
        step, robot = np.argwhere(~np.isfinite(positions).all(axis=-1))[0]
        raise InputError(f"broadcast: robot {robot} at step {step} is NaN or inf")
    encoded = encoder.encode(
        positions[:T],
        np.ones((T, N), dtype=bool),
        np.broadcast_to(vertices, (T, *vertices.shape)),
        np.full(T, vertices.shape[0]),
        rng=rng,
    )
    return Samples(
        context=encoded,
        actions=np.diff(positions, axis=0).reshape(T * N, 2),
        run_ids=np.full(T * N, run_id, dtype=np.int64),
        steps=np.repeat(np.arange(T, dtype=np.int32), N),
        robots=np.tile(np.arange(N, dtype=np.int32), T),
    )


def _selected_runs(dataset: Dataset, runs: Sequence[int] | None) -> NDArray[np.bool_]:
    """Which rows of the runs table to use."""
    if dataset.runs is None or dataset.robots is None or dataset.steps is None:
        raise DatasetError(
            "samples_from_dataset needs the runs, robots and steps tables: read them all with "
            f"read_dataset({str(dataset.path)!r})"
        )
    run_ids = dataset.runs["run_id"].to_numpy()
    if runs is None:
        return np.ones(len(run_ids), dtype=bool)
    wanted = np.asarray(list(runs))
    if wanted.ndim != 1 or (wanted.size and not np.issubdtype(wanted.dtype, np.integer)):
        raise InputError(f"runs: expected a sequence of run ids, got {runs!r}")
    missing = np.setdiff1d(wanted, run_ids)
    if missing.size:
        raise InputError(f"runs: run ids {missing.tolist()} are not in the dataset")
    return np.isin(run_ids, wanted)


def _polygons(
    xs: NDArray[np.object_], ys: NDArray[np.object_], counts: NDArray[np.int64]
) -> NDArray[np.float64]:
    """(R, V_max, 2) vertices from per-run coordinate arrays, padded with the last vertex."""
    flat = np.stack([np.concatenate([*xs, np.empty(0)]), np.concatenate([*ys, np.empty(0)])], -1)
    run = np.repeat(np.arange(len(counts)), counts)
    first = np.cumsum(counts) - counts
    vertices = np.repeat(flat[first + counts - 1][:, None], int(counts.max(initial=3)), axis=1)
    vertices[run, np.arange(len(run)) - first[run]] = flat
    return vertices


def _grid(
    run_ids: NDArray[np.int64], frame_run_ids: NDArray[np.int64]
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Rows of a table whose run is in ``run_ids`` (sorted), and each row's index in it."""
    rows = np.flatnonzero(np.isin(frame_run_ids, run_ids))
    return rows, np.searchsorted(run_ids, frame_run_ids[rows])


@dataclass(frozen=True, eq=False)
class _Scenes:
    """Every step boundary t = 0..T of the R runs used, in (run, step) order, N_max robots."""

    run_ids: NDArray[np.int64]  # (R,)
    n_steps: NDArray[np.int64]  # (R,)
    n_vertices: NDArray[np.int64]  # (R,)
    vertices: NDArray[np.float64]  # (R, V_max, 2) metres
    names: NDArray[np.str_]  # (R, N_max) behaviour names, "" for padding
    run: NDArray[np.int64]  # (S,) index into the runs used
    step: NDArray[np.int64]  # (S,)
    positions: NDArray[np.float64]  # (S, N_max, 2) metres, NaN for padding or no broadcast
    present: NDArray[np.bool_]  # (S, N_max)
    excluded_from: NDArray[np.float64]  # (R, N_max): boundary the countermeasure excluded from


def _scenes(dataset: Dataset, keep: NDArray[np.bool_]) -> _Scenes:
    """The scenes of the kept runs, built with numpy indexing from the tables' columns."""
    table, robots, steps = dataset.runs, dataset.robots, dataset.steps
    run_ids = table["run_id"].to_numpy()[keep]
    N_r, T_r, V_r = (table[c].to_numpy()[keep].astype(np.int64) for c in _COUNTS)
    R, N = len(run_ids), int(N_r.max(initial=1))
    first_scene = np.cumsum(T_r + 1) - (T_r + 1)
    scene_run = np.repeat(np.arange(R), T_r + 1)

    rows, row_run = _grid(run_ids, steps["run_id"].to_numpy())
    xy = np.stack([steps[c].to_numpy()[rows] for c in ("broadcast_x", "broadcast_y")], axis=-1)
    if np.any(np.isinf(xy)):
        bad = rows[np.flatnonzero(np.isinf(xy).any(axis=-1))[0]]
        where = ", ".join(f"{c} {steps[c].iat[bad]}" for c in ("run_id", "step", "robot"))
        raise InputError(f"dataset broadcasts: {where} is infinite")
    positions = np.full((len(scene_run), N, 2), np.nan)
    scene = first_scene[row_run] + steps["step"].to_numpy()[rows]
    positions[scene, steps["robot"].to_numpy()[rows]] = xy

    rows, row_run = _grid(run_ids, robots["run_id"].to_numpy())
    names = np.full((R, N), "", dtype=object)
    names[row_run, robots["robot"].to_numpy()[rows]] = robots["behaviour"].to_numpy()[rows]
    # with the countermeasure on, a robot flagged after step f was left out from boundary f + 1
    flagged = robots["flagged_step"].to_numpy()[rows]
    guarded = table["countermeasure"].to_numpy()[keep].astype(bool)[row_run]
    excluded_from = np.full((R, N), np.inf)
    excluded_from[row_run, robots["robot"].to_numpy()[rows]] = np.where(
        guarded & (flagged >= 0), flagged + 1.0, np.inf
    )
    return _Scenes(
        run_ids=run_ids,
        n_steps=T_r,
        n_vertices=V_r,
        vertices=_polygons(
            table["polygon_x"].to_numpy()[keep], table["polygon_y"].to_numpy()[keep], V_r
        ),
        names=names.astype(np.str_),
        run=scene_run,
        step=np.arange(len(scene_run)) - first_scene[scene_run],
        positions=positions,
        present=np.isfinite(positions).all(axis=-1),  # NaN: no broadcast arrived, or padding
        excluded_from=excluded_from,
    )


def displaced_by_exclusion(
    positions: NDArray[np.float64],
    before: NDArray[np.bool_],
    after: NDArray[np.bool_],
    polygon_vertices: NDArray[np.float64],
    polygon_counts: NDArray[np.int_],
) -> NDArray[np.bool_]:
    """(S, N) bool: the robots present both ``before`` and ``after`` an exclusion whose Lloyd
    target it moved by more than :data:`SETTLE_TARGET_SHIFT_M` (they settle); arguments as
    :func:`swarmguard.features.lloyd_targets`, ``before`` and ``after`` the present robots.

    Example:
        >>> square = np.array([[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]])
        >>> positions = np.array([[[1.0, 2.0], [3.0, 2.0], [3.0, 3.9]]])
        >>> displaced_by_exclusion(positions, np.ones((1, 3), bool),
        ...                        np.array([[True, False, True]]), square, [4]).tolist()
        [[True, False, True]]
    """
    kept = before & after
    shift = np.zeros(kept.shape)
    shift[kept] = np.linalg.norm(
        lloyd_targets(positions, after, polygon_vertices, polygon_counts, include=kept)
        - lloyd_targets(positions, before, polygon_vertices, polygon_counts, include=kept),
        axis=-1,
    )
    return shift > SETTLE_TARGET_SHIFT_M


def settling_actions(
    scenes: _Scenes, seen: NDArray[np.float64], seen_present: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """(S, N) bool: the actions that go unscored because an exclusion just moved the robot's
    cell: at the boundary where robots are first left out, those whose Lloyd target moved by
    more than :data:`SETTLE_TARGET_SHIFT_M` settle for :data:`SETTLE_STEPS` actions."""
    settling = np.zeros(seen_present.shape, dtype=bool)
    step = scenes.step[:, None]
    new = np.flatnonzero((step == scenes.excluded_from[scenes.run]).any(axis=1))
    if len(new) == 0:
        return settling
    before = seen_present[new] & ~(step[new] > scenes.excluded_from[scenes.run[new]])
    after = before & ~(step[new] == scenes.excluded_from[scenes.run[new]])
    run = scenes.run[new]
    moved = displaced_by_exclusion(seen[new], before, after, scenes.vertices[run],
                                   scenes.n_vertices[run])  # fmt: skip
    for later in range(SETTLE_STEPS):
        rows = np.minimum(new + later, len(scenes.run) - 1)
        same_run = (new + later < len(scenes.run)) & (scenes.run[rows] == scenes.run[new])
        settling[rows[same_run]] |= moved[same_run]
    return settling


def held_broadcasts(
    positions: NDArray[np.float64], steps: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """What the swarm sees at each boundary: a robot whose broadcast did not arrive (NaN) at its
    last broadcast position for up to :data:`HELD_BROADCAST_STEPS` boundaries.

    Args:
        positions: (S, N, 2) float64, metres, scenes in (run, step) order, NaN where missing.
        steps: (S,) int, each scene's step (0 starts a run).

    Returns:
        The positions with the held ones filled in, and (S, N) bool which are there.

    Example:
        >>> p = np.array([[[0.0, 0.0]], [[np.nan, np.nan]], [[2.0, 0.0]], [[np.nan, np.nan]]])
        >>> held, there = held_broadcasts(p, np.array([0, 1, 0, 1]))
        >>> held[:, 0, 0].tolist(), there[:, 0].tolist()
        ([0.0, 0.0, 2.0, 2.0], [True, True, True, True])
    """
    held = positions.copy()
    for back in range(1, HELD_BROADCAST_STEPS + 1):
        missing = np.isnan(held[back:]).any(axis=-1) & (steps[back:] >= back)[:, None]
        earlier = positions[:-back]
        known = missing & np.isfinite(earlier).all(axis=-1)
        held[back:][known] = earlier[known]
    return held, np.isfinite(held).all(axis=-1)


def samples_from_dataset(
    dataset: Dataset,
    *,
    runs: Sequence[int] | None = None,
    behaviours: Sequence[str] | None = None,
    rng: np.random.Generator | None = None,
    encoder: ContextEncoder = PAPER_ENCODER,
) -> Samples:
    """The samples of many runs of a dataset, encoded together.

    All scenes (run, step) are padded to the largest N and V of the runs used and encoded in
    chunks of about 65,536 samples, not run by run. Samples are ordered by run id, step, robot:
    the same as :func:`samples_from_arrays` run by run, concatenated (contexts padded to the
    largest K; with ``rng`` the shuffles differ).

    Args:
        dataset: a dataset read with all three tables.
        runs: the run ids to use (in any order; output stays in run id order); None: all.
        behaviours: keep only samples of robots with these behaviours, e.g. ``("normal",)``
            for training; None: all robots. Every robot stays in the others' contexts.
        rng: if given, shuffles the rows of each context (see :func:`paper_context`).
        encoder: the context encoding (a model's ``encoder``).

    Returns:
        The samples.

    Raises:
        InputError: an unknown run id or behaviour name, or NaN/inf broadcasts.
        DatasetError: a table of the dataset was not read.

    Example:
        >>> import tempfile
        >>> from swarmguard.data import DatasetWriter, example_tables, read_dataset
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     writer = DatasetWriter(folder, {"command": "example"})
        ...     writer.write_shard(0, example_tables(n_runs=3, n_robots=2, n_steps=4))
        ...     samples = samples_from_dataset(read_dataset(writer.finish()), runs=[0, 2])
        >>> len(samples), samples.run_ids[[0, -1]].tolist(), samples.context.sets[0].rows.shape[1:]
        (16, [0, 2], (9, 5))
    """
    if isinstance(behaviours, str):
        raise InputError(f"behaviours: expected a sequence of names such as ({behaviours!r},)")
    scenes = _scenes(dataset, _selected_runs(dataset, runs))
    include = scenes.present
    if behaviours is not None:
        wanted = _check_names("behaviours", list(behaviours), (len(behaviours),))
        unknown = np.setdiff1d(wanted, dataset.robots["behaviour"].to_numpy().astype(np.str_))
        if unknown.size:
            raise InputError(f"behaviours: {unknown.tolist()} appear in no run of the dataset")
        include = include & np.isin(scenes.names, wanted)[scenes.run]

    starts = np.flatnonzero(scenes.step < scenes.n_steps[scenes.run])  # boundaries t < T
    # an action needs a broadcast at both of its boundaries (t + 1 is in the same run for t < T)
    include = include & np.concatenate([scenes.present[1:], np.zeros_like(scenes.present[:1])])
    size = max(1, _CHUNK_SAMPLES // scenes.present.shape[1])
    chunks = [starts[i : i + size] for i in range(0, max(len(starts), 1), size)]  # >= 1 chunk
    seen, seen_present = held_broadcasts(scenes.positions, scenes.step)
    excluded = scenes.step[:, None] >= scenes.excluded_from[scenes.run]  # (S, N)
    include = include & ~excluded & ~settling_actions(scenes, seen, seen_present)
    seen_present = seen_present & ~excluded
    parts = [
        encoder.encode(
            seen[chunk],
            seen_present[chunk],
            scenes.vertices[scenes.run[chunk]],
            scenes.n_vertices[scenes.run[chunk]],
            rng=rng,
            include=include[chunk],
        )
        for chunk in chunks
    ]
    encoded = ContextBatch.concatenate(parts)
    scene, robot = np.nonzero(include[starts])
    scene = starts[scene]
    run = scenes.run[scene]
    return Samples(
        context=encoded,
        actions=scenes.positions[scene + 1, robot] - scenes.positions[scene, robot],
        run_ids=scenes.run_ids[run].astype(np.int64),
        steps=scenes.step[scene].astype(np.int32),
        robots=robot.astype(np.int32),
    )
