"""Context encodings: what a robot sees of its swarm and polygon at one step, as a set of rows.

A *scene* is one swarm at one step: robot positions, which robots are present, and the polygon.
For each robot to encode, the entities of its context are every other present robot (or only
its k nearest, ``neighbours=k``, so that a robot of a large swarm costs what one of a small
swarm does), every polygon vertex and, for every polygon edge, the edge's point closest to the
robot. Their
positions relative to the robot (``d = entity − p_i``, metres) are the raw context
(:func:`relative_context`); :func:`paper_context` encodes them as the paper proposes (SPEC §5)
and :func:`baseline_context` as the earlier paper did (SPEC §6). :func:`lloyd_context` (ours)
adds one row: the robot's Lloyd target, the centroid of its Voronoi cell that a normal robot
drives to (:func:`lloyd_targets`).

A context is a true set of variable size (no cap on the swarm size, no padding to 20 robots):
samples are batched into a :class:`ContextSet` with a padding mask. Every step is vectorised over
all samples; the only loop is numpy's own (no Python loop over robots, samples or vertices).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from swarmguard.errors import InputError
from swarmguard.features.actions import A_MAX
from swarmguard.geometry import cell_centroids, voronoi_cells

__all__ = [
    "DISTANCE_COLUMN",
    "KIND_EDGE_POINT",
    "KIND_PADDING",
    "KIND_ROBOT",
    "KIND_TARGET",
    "KIND_VERTEX",
    "MAX_DISTANCE_M",
    "MIN_DISTANCE_M",
    "ContextSet",
    "baseline_context",
    "concatenate_contexts",
    "distance_scale",
    "lloyd_context",
    "lloyd_targets",
    "nearest_others",
    "paper_context",
    "relative_context",
]

#: Column of a :func:`paper_context` (and :func:`lloyd_context`) row that holds ``s(‖d‖)``.
DISTANCE_COLUMN = 2

#: Codes of :attr:`ContextSet.kinds`.
KIND_PADDING, KIND_ROBOT, KIND_VERTEX, KIND_EDGE_POINT, KIND_TARGET = 0, 1, 2, 3, 4

#: Metres: distances at or below this scale to 0 (SPEC §5).
MIN_DISTANCE_M = 0.145

#: Metres: distances at or beyond this scale to 1, √2 · 2 · √500 m (SPEC §5).
MAX_DISTANCE_M = math.sqrt(2.0) * 2.0 * math.sqrt(500.0)


@dataclass(frozen=True, eq=False)
class ContextSet:
    """B contexts of up to K rows each, padded at the end with zero rows.

    Attributes:
        rows: (B, K, F) float: one row per entity; rows beyond a sample's count are zero. The
            encodings give F = 5 float32 (:func:`paper_context`), F = 2 float32
            (:func:`baseline_context`) or F = 2 float64 metres (:func:`relative_context`).
        mask: (B, K) bool, True for real rows (each sample's real rows come first).
        kinds: (B, K) int8: :data:`KIND_PADDING` (0), :data:`KIND_ROBOT` (1),
            :data:`KIND_VERTEX` (2) or :data:`KIND_EDGE_POINT` (3).

    Raises:
        InputError: the three arrays do not have matching shapes.
    """

    rows: NDArray[np.floating]
    mask: NDArray[np.bool_]
    kinds: NDArray[np.int8]

    def __post_init__(self) -> None:
        if self.rows.ndim != 3 or self.mask.shape != self.rows.shape[:2]:
            raise InputError(
                f"ContextSet: expected rows (B, K, F) and mask (B, K), got {self.rows.shape} "
                f"and {self.mask.shape}"
            )
        if self.kinds.shape != self.mask.shape:
            raise InputError(f"ContextSet: kinds {self.kinds.shape} != mask {self.mask.shape}")

    def __len__(self) -> int:
        """Number of samples B."""
        return int(self.rows.shape[0])


def distance_scale(distances: ArrayLike) -> NDArray[np.float64]:
    """The paper's log distance scale ``s(‖d‖)``, from 0 at 0.145 m to 1 at √2 · 2 · √500 m.

    ``s = (log clip(‖d‖, MIN, MAX) − log MIN) / (log MAX − log MIN)``.

    Args:
        distances: (...) float64, metres, >= 0.

    Returns:
        (...) float64 in [0, 1].

    Example:
        >>> distance_scale([0.0, 0.145, MAX_DISTANCE_M, 100.0]).tolist()
        [0.0, 0.0, 1.0, 1.0]
    """
    low, high = math.log(MIN_DISTANCE_M), math.log(MAX_DISTANCE_M)
    clipped = np.clip(np.asarray(distances, dtype=np.float64), MIN_DISTANCE_M, MAX_DISTANCE_M)
    return np.clip((np.log(clipped) - low) / (high - low), 0.0, 1.0)


def _bool(name: str, value: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.bool_]:
    array = np.asarray(value)
    if array.dtype != np.bool_ or array.shape != shape:
        raise InputError(f"{name}: expected a {shape} bool array, got {array.dtype} {array.shape}")
    return array


def _check_scenes(
    positions: ArrayLike,
    present: ArrayLike,
    polygon_vertices: ArrayLike,
    polygon_counts: ArrayLike,
    include: ArrayLike | None,
    rng: np.random.Generator | None,
) -> tuple[
    NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64], NDArray[np.int_], NDArray[np.bool_]
]:
    """Validated (positions, present, vertices, counts, include); unused values are set to 0."""
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise InputError(f"rng: expected a numpy.random.Generator or None, got {type(rng)}")
    pos = np.asarray(positions, dtype=np.float64)
    verts = np.asarray(polygon_vertices, dtype=np.float64)
    counts = np.asarray(polygon_counts)
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise InputError(f"positions: expected shape (S, N, 2), got {pos.shape}")
    S, N = pos.shape[:2]
    if verts.shape[:1] != (S,) or verts.ndim != 3 or verts.shape[2] != 2:
        raise InputError(f"polygon_vertices: expected shape ({S}, V, 2), got {verts.shape}")
    if counts.shape != (S,) or (S and not np.issubdtype(counts.dtype, np.integer)):
        raise InputError(
            f"polygon_counts: expected ({S},) integers, got {counts.dtype} {counts.shape}"
        )
    if np.any((counts < 3) | (counts > verts.shape[1])):
        raise InputError(f"polygon_counts: expected values in 3..{verts.shape[1]}, got {counts}")
    counts = counts.astype(np.int64)
    present = _bool("present", present, (S, N))
    include = present if include is None else _bool("include", include, (S, N))
    used = present | include
    if not np.all(np.isfinite(pos[used])):
        scene, robot = np.argwhere(used & ~np.isfinite(pos).all(axis=-1))[0]
        raise InputError(f"positions: robot {robot} of scene {scene} is NaN or inf")
    valid = np.arange(verts.shape[1]) < counts[:, None]
    if not np.all(np.isfinite(verts[valid])):
        raise InputError("polygon_vertices: a vertex is NaN or inf")
    last = verts[np.arange(S), counts - 1]
    if np.any(np.all(last == verts[:, 0], axis=-1)):
        raise InputError(
            "polygon_vertices: a polygon repeats its first vertex at the end; give each vertex "
            "once (polygon_counts excludes the repeat)"
        )
    pos = np.where(used[..., None], pos, 0.0)
    verts = np.where(valid[..., None], verts, 0.0)
    return pos, present, verts, counts, include


def _check_neighbours(neighbours: int | None) -> int | None:
    if neighbours is not None and (
        isinstance(neighbours, bool)
        or not isinstance(neighbours, int | np.integer)
        or neighbours < 1
    ):
        raise InputError(f"neighbours: expected a positive integer or None, got {neighbours!r}")
    return None if neighbours is None else int(neighbours)


def _following_vertices(
    verts: NDArray[np.float64], counts: NDArray[np.int_]
) -> NDArray[np.float64]:
    """(S, V, 2): for each vertex slot k, vertex k + 1 of its polygon (the last wraps to 0)."""
    slot = np.arange(verts.shape[1])
    following = np.where(slot + 1 < counts[:, None], slot + 1, 0)
    return np.take_along_axis(verts, following[..., None], axis=1)


def nearest_others(
    positions: NDArray[np.float64],
    present: NDArray[np.bool_],
    include: NDArray[np.bool_],
    neighbours: int,
) -> NDArray[np.int64]:
    """Each included robot's ``neighbours`` nearest other present robots (a k-d tree per scene).

    Args:
        positions: (S, N, 2) float64, metres. present, include: (S, N) bool.
        neighbours: how many, >= 1.

    Returns:
        (B, k) int64 robot indices in index order, -1 padding where a scene has fewer others; B
        in row-major order of ``include``.

    Example:
        >>> positions = np.array([[[0.0, 0.0], [5.0, 0.0], [1.0, 0.0], [2.0, 0.0]]])
        >>> nearest_others(positions, np.ones((1, 4), bool), np.ones((1, 4), bool), 2).tolist()
        [[2, 3], [2, 3], [0, 3], [0, 2]]
    """
    scene, robot = np.nonzero(include)
    robots = present.shape[1]
    found = np.full((len(scene), neighbours + 1), robots, dtype=np.int64)  # robots: none found
    full = np.zeros(len(scene), dtype=bool)  # rows that found neighbours + 1 robots
    bounds = np.searchsorted(scene, np.arange(present.shape[0] + 1))
    for index in np.flatnonzero(np.diff(bounds)):  # one tree per scene
        members = np.flatnonzero(present[index])
        rows = slice(bounds[index], bounds[index + 1])
        wanted = min(neighbours + 1, len(members))  # the robot itself may be one of them
        if wanted == 0:
            continue
        _, nearest = cKDTree(positions[index, members]).query(positions[index, robot[rows]], wanted)
        found[rows, :wanted] = members[np.reshape(nearest, (-1, wanted))]  # nearest first
        full[rows] = wanted > neighbours
    keep = (found < robots) & (found != robot[:, None])
    keep[(keep | (found == robots)).all(axis=1) & full, -1] = False  # not itself: the farthest
    picked = np.sort(np.where(keep, found, robots), axis=1)[:, :neighbours]
    return np.where(picked < robots, picked, -1)


def _entities(
    pos: NDArray[np.float64],
    present: NDArray[np.bool_],
    verts: NDArray[np.float64],
    counts: NDArray[np.int_],
    include: NDArray[np.bool_],
    neighbours: int | None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.int8], NDArray[np.float64], int]:
    """Every entity slot of every sample: (B, R + 2V, 2) offsets, validity, kinds, extents, and
    R, the robot slots (N, or ``neighbours`` where fewer than every other robot are read)."""
    N, V = present.shape[1], verts.shape[1]
    scene, robot = np.nonzero(include)  # row-major order of include
    p = pos[scene, robot][:, None, :]  # (B, 1, 2)
    if neighbours is None or neighbours >= N - 1:
        others = present[scene] & (np.arange(N) != robot[:, None])  # (B, N)
        robot_offsets = pos[scene]
        robot_offsets -= p
    else:
        chosen = nearest_others(pos, present, include, neighbours)  # (B, k)
        others = chosen >= 0
        robot_offsets = pos[scene[:, None], np.maximum(chosen, 0)] - p
    R = others.shape[1]
    slot = np.arange(V)
    real = slot < counts[:, None]  # (S, V)
    # edge k runs from vertex k to vertex k + 1 (cyclic), the same arithmetic as
    # swarmguard.geometry.closest_points_on_segments, batched per scene
    direction = _following_vertices(verts, counts) - verts  # (S, V, 2)
    length_sq = np.sum(direction**2, axis=-1)
    length_sq = np.where(length_sq > 0, length_sq, 1.0)  # a zero-length edge: fraction 0
    start, direction = verts[scene], direction[scene]  # (B, V, 2)
    to_start = start - p
    fraction = np.clip(np.sum(-to_start * direction, axis=-1) / length_sq[scene], 0.0, 1.0)
    offsets = np.concatenate(
        [robot_offsets, to_start, to_start + fraction[..., None] * direction], axis=1
    )
    valid = np.concatenate([others, real[scene], real[scene]], axis=1)
    kinds = np.repeat(np.array([KIND_ROBOT, KIND_VERTEX, KIND_EDGE_POINT], np.int8), [R, V, V])
    span = np.where(real[..., None], verts, np.inf).min(axis=1)
    span = np.where(real[..., None], verts, -np.inf).max(axis=1) - span
    return offsets, valid, np.broadcast_to(kinds, valid.shape), span.max(axis=-1)[scene], R


def _records(array: NDArray[np.float64]) -> NDArray[np.void]:
    """A (..., F) array viewed as (...) records of its F values (a view where the last axis
    is contiguous): numpy moves records through a boolean mask several times as fast as it
    moves the rows of the (..., F) array, and the bytes are the same."""
    contiguous = np.ascontiguousarray(array)
    record = np.dtype((np.void, contiguous.shape[-1] * contiguous.itemsize))
    return contiguous.view(record)[..., 0]


def _compact(
    rows: NDArray[np.float64],
    valid: NDArray[np.bool_],
    kinds: NDArray[np.int8],
    rng: np.random.Generator | None,
) -> ContextSet:
    """Move each sample's valid rows to the front (shuffled if ``rng``), padding with zeros."""
    count = valid.sum(axis=1)
    mask = np.arange(count.max(initial=0)) < count[:, None]  # (B, K)
    compact = np.zeros((*mask.shape, rows.shape[2]), dtype=rows.dtype)
    _records(compact)[mask] = _records(rows)[valid]  # both row-major: entity order is kept
    compact_kinds = np.zeros(mask.shape, dtype=np.int8)
    compact_kinds[mask] = kinds[valid]
    context = ContextSet(rows=compact, mask=mask, kinds=compact_kinds)
    return context if rng is None else _shuffled(context, rng)


def _shuffled(context: ContextSet, rng: np.random.Generator) -> ContextSet:
    """Each sample's real rows in a random order, padding (sort key 2) still last."""
    order = np.argsort(np.where(context.mask, rng.random(context.mask.shape), 2.0), axis=1)
    return ContextSet(
        rows=np.take_along_axis(context.rows, order[..., None], axis=1),
        mask=context.mask,
        kinds=np.take_along_axis(context.kinds, order, axis=1),
    )


def relative_context(
    positions: ArrayLike,
    present: ArrayLike,
    polygon_vertices: ArrayLike,
    polygon_counts: ArrayLike,
    *,
    rng: np.random.Generator | None = None,
    include: ArrayLike | None = None,
    neighbours: int | None = None,
) -> ContextSet:
    """The raw context: each entity's position relative to the robot, ``d = entity − p_i``.

    Arguments as :func:`paper_context`. Without ``rng`` a sample's rows are its other robots in
    index order, then its vertices, then its edges' closest points in edge order (edge k runs
    from vertex k to vertex k + 1, the last back to vertex 0).

    Returns:
        rows (B, K, 2) float64 in metres, with mask and kinds.

    Example:
        >>> context = relative_context([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]],
        ...                            [[[0, 0], [4, 0], [4, 4], [0, 4]]], [4])
        >>> context.rows.shape, context.kinds[0].tolist()
        ((2, 9, 2), [1, 2, 2, 2, 2, 3, 3, 3, 3])
        >>> context.rows[0, [0, 5, 6]].tolist()  # robot 1, the closest points of edges 0 and 1
        [[2.0, 0.0], [0.0, -1.0], [3.0, 0.0]]
    """
    arrays = _check_scenes(positions, present, polygon_vertices, polygon_counts, include, rng)
    offsets, valid, kinds, _, _ = _entities(*arrays, _check_neighbours(neighbours))
    return _compact(offsets, valid, kinds, rng)


def paper_context(
    positions: ArrayLike,
    present: ArrayLike,
    polygon_vertices: ArrayLike,
    polygon_counts: ArrayLike,
    *,
    rng: np.random.Generator | None = None,
    include: ArrayLike | None = None,
    neighbours: int | None = None,
) -> ContextSet:
    """The paper's context (SPEC §5) of every included robot of S scenes, as one batch.

    Row = ``(d_x/‖d‖, d_y/‖d‖, s(‖d‖), border, robot)`` for every other present robot (the
    robot itself has no row), every vertex and every edge's point closest to the robot, with
    ``d = entity − p_i``, ``s`` = :func:`distance_scale` and the one-hot type border (1, 0) for
    vertices and edge points, robot (0, 1) for robots. Where ‖d‖ = 0 (a robot on an edge, two
    coincident robots) the direction is (0, 0). Computed in float64, returned as float32.

    Args:
        positions: (S, N, 2) float64, metres; S scenes of up to N robots (padded).
        present: (S, N) bool; robots that others see. Padding, and robots a countermeasure
            excludes, are False: they appear in nobody's context.
        polygon_vertices: (S, V, 2) float64, metres; each scene's polygon, padded as by
            :func:`swarmguard.geometry.pad_polygons` (slots past the count are ignored).
        polygon_counts: (S,) int >= 3, the number of real vertices of each polygon.
        rng: if given, each sample's real rows are shuffled independently (padding stays at
            the end), as the paper does in training; otherwise rows are in the order of
            :func:`relative_context`.
        include: (S, N) bool, the robots to encode (default: ``present``); a robot that is not
            present may be included (it sees the present robots and nobody sees it).
        neighbours: read only this many nearest other robots (:func:`nearest_others`), in
            index order; None: every other robot. A scene with no more others than that is
            encoded as with None, so the cost per robot stays bounded however large the swarm.

    Returns:
        B = ``include.sum()`` samples in row-major order of ``include`` (scene, then robot);
        rows (B, K, 5) float32 with K the largest number of rows of a sample (others + 2 V).

    Raises:
        InputError: wrong shapes or dtypes, NaN/inf in a used position or a real vertex,
            polygon counts outside 3..V, a polygon that repeats its first vertex, a bad ``rng``.

    Example:
        >>> context = paper_context([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]],
        ...                         [[[0, 0], [4, 0], [4, 4], [0, 4]]], [4])
        >>> context.rows.shape, context.mask.sum(axis=1).tolist()
        ((2, 9, 5), [9, 9])
        >>> context.rows.dtype, context.rows[0, 0].astype(float).round(4).tolist()  # 2 m east
        (dtype('float32'), [1.0, 0.0, 0.4317, 0.0, 1.0])
    """
    relative = relative_context(
        positions,
        present,
        polygon_vertices,
        polygon_counts,
        rng=rng,
        include=include,
        neighbours=neighbours,
    )
    return ContextSet(rows=_paper_rows(relative), mask=relative.mask, kinds=relative.kinds)


def _paper_rows(relative: ContextSet, extra_rows: int = 0, columns: int = 5) -> NDArray[np.float32]:
    """The paper's rows of a raw context: (B, K + ``extra_rows``, ``columns``) float32, the
    paper's five values first; every other slot zero (padding: d = 0 and kind 0 give zeros)."""
    d, kinds = relative.rows, relative.kinds
    samples, slots = kinds.shape
    distance = np.hypot(d[..., 0], d[..., 1])
    rows = np.zeros((samples, slots + extra_rows, columns), dtype=np.float32)
    paper = rows[:, :slots]
    safe_distance = np.where(distance > 0, distance, 1.0)  # (0, 0) at distance 0
    for axis in (0, 1):  # column by column: no (B, K, 2) temporary
        paper[..., axis] = d[..., axis] / safe_distance
    paper[..., 2] = distance_scale(distance)
    paper[..., 3] = kinds >= KIND_VERTEX
    paper[..., 4] = kinds == KIND_ROBOT
    return rows


def lloyd_targets(
    positions: ArrayLike,
    present: ArrayLike,
    polygon_vertices: ArrayLike,
    polygon_counts: ArrayLike,
    *,
    include: ArrayLike | None = None,
    weights: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Where a normal robot would drive: each included robot's Lloyd target relative to it.

    The target is the centroid of the robot's Voronoi cell among the present robots, clipped to
    the polygon (SPEC §1), computed from exactly what a detector sees; a robot that is not
    present gets the cell it would have among the present ones; a robot with an empty cell
    (outside the polygon, beyond the others) gets offset (0, 0). ``weights`` (S, N) square
    metres are the swarm's power weights where it cedes ground to trust (see
    :func:`swarmguard.geometry.voronoi_cells`; None: Voronoi cells). Other arguments as
    :func:`paper_context`.

    Returns:
        (B, 2) float64, metres, ``centroid − p_i``, in row-major order of ``include``.

    Example:
        >>> lloyd_targets([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]],
        ...               [[[0, 0], [4, 0], [4, 4], [0, 4]]], [4]).tolist()
        [[0.0, 1.0], [0.0, 1.0]]
    """
    pos, present, verts, counts, include = _check_scenes(
        positions, present, polygon_vertices, polygon_counts, include, None
    )
    slot = np.arange(verts.shape[1])
    real = slot < counts[:, None]
    ahead = _following_vertices(verts, counts)
    doubled_area = np.sum(verts[..., 0] * ahead[..., 1] - ahead[..., 0] * verts[..., 1], axis=1)
    # the cells need counter-clockwise polygons, padded by repeating the last vertex
    order = np.where(real & (doubled_area < 0)[:, None], counts[:, None] - 1 - slot, slot)
    verts = np.take_along_axis(verts, order[..., None], axis=1)
    last = verts[np.arange(len(counts)), counts - 1]
    cells = voronoi_cells(
        pos, np.where(real[..., None], verts, last[:, None, :]), present, weights=weights
    )
    offsets = cell_centroids(cells, pos) - pos
    return offsets[include]


def lloyd_context(
    positions: ArrayLike,
    present: ArrayLike,
    polygon_vertices: ArrayLike,
    polygon_counts: ArrayLike,
    *,
    rng: np.random.Generator | None = None,
    include: ArrayLike | None = None,
    neighbours: int | None = None,
    weights: ArrayLike | None = None,
) -> ContextSet:
    """The paper's context plus one row for the robot's Lloyd target (:func:`lloyd_targets`,
    of the cells with power ``weights``, None: Voronoi cells).

    Every row of :func:`paper_context` gets two more columns, zero; then a row of kind
    :data:`KIND_TARGET` is added for the target offset ``d``: ``(d_x/‖d‖, d_y/‖d‖, s(‖d‖), 0,
    0, d_x/A, d_y/A)`` with ``A`` = :data:`~swarmguard.features.A_MAX` and the last two
    clipped to ``[−2, 2]`` (they resolve the centimetres a settled robot moves, which
    ``s`` clips away below 0.145 m). With ``rng`` the target row is shuffled in with the others.
    Arguments as :func:`paper_context`.

    Returns:
        rows (B, K + 1, 7) float32, with mask and kinds.

    Example:
        >>> context = lloyd_context([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]],
        ...                         [[[0, 0], [4, 0], [4, 4], [0, 4]]], [4])
        >>> context.rows.shape, context.kinds[0, -1].item() == KIND_TARGET
        ((2, 10, 7), True)
        >>> context.rows[0, -1].astype(float).round(4).tolist()  # the centroid (1, 2): 1 m north
        [0.0, 1.0, 0.3177, 0.0, 0.0, 0.0, 0.5893]
    """
    relative = relative_context(
        positions, present, polygon_vertices, polygon_counts, include=include, neighbours=neighbours
    )
    targets = lloyd_targets(
        positions, present, polygon_vertices, polygon_counts, include=include, weights=weights
    )
    count = relative.mask.sum(axis=1)
    B, K = relative.mask.shape
    rows = _paper_rows(relative, extra_rows=1, columns=7)
    kinds = np.concatenate([relative.kinds, np.zeros((B, 1), np.int8)], axis=1)
    mask = np.arange(K + 1) <= count[:, None]
    distance = np.hypot(targets[:, 0], targets[:, 1])
    target_rows = np.zeros((B, 7))
    target_rows[:, :2] = targets / np.where(distance > 0, distance, 1.0)[:, None]
    target_rows[:, 2] = distance_scale(distance)
    target_rows[:, 5:] = np.clip(targets / A_MAX, -2.0, 2.0)
    rows[np.arange(B), count] = target_rows
    kinds[np.arange(B), count] = KIND_TARGET
    context = ContextSet(rows=rows, mask=mask, kinds=kinds)
    if rng is None:
        return context
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng: expected a numpy.random.Generator or None, got {type(rng)}")
    return _shuffled(context, rng)


def baseline_context(
    positions: ArrayLike,
    present: ArrayLike,
    polygon_vertices: ArrayLike,
    polygon_counts: ArrayLike,
    *,
    rng: np.random.Generator | None = None,
    include: ArrayLike | None = None,
    neighbours: int | None = None,
) -> tuple[ContextSet, ContextSet]:
    """The earlier paper's context (SPEC §6): separate sets of other robots and of vertices.

    Each row is ``d / extent`` with ``d = entity − p_i`` and ``extent`` the larger of the
    polygon's x and y extents (metres), so rows are unitless. The robots set holds every other
    present robot (never the robot itself; kinds all 1), the vertices set every polygon vertex
    (kinds all 2); edge points are not part of this context. Arguments as
    :func:`paper_context`; with ``rng`` each set of each sample is shuffled independently,
    otherwise rows are in robot resp. vertex order.

    Returns:
        robots: rows (B, K_r, 2) float32, K_r the largest number of other robots (0 for a
        lone robot); vertices: rows (B, V_max, 2) float32.

    Raises:
        InputError: as :func:`paper_context`.

    Example:
        >>> robots, vertices = baseline_context([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]],
        ...                                     [[[0, 0], [4, 0], [4, 4], [0, 4]]], [4])
        >>> robots.rows[0].tolist(), vertices.rows[0, :2].tolist()
        ([[0.5, 0.0]], [[-0.25, -0.25], [0.75, -0.25]])
    """
    arrays = _check_scenes(positions, present, polygon_vertices, polygon_counts, include, rng)
    offsets, valid, kinds, extent, N = _entities(*arrays, _check_neighbours(neighbours))
    # extent > 0: a polygon of equal vertices repeats its first vertex, which is refused
    V = arrays[2].shape[1]
    scaled = offsets / extent[:, None, None]
    sets = []
    for part in (slice(0, N), slice(N, N + V)):
        context = _compact(scaled[:, part], valid[:, part], kinds[:, part], rng)
        sets.append(
            ContextSet(context.rows.astype(np.float32), mask=context.mask, kinds=context.kinds)
        )
    return sets[0], sets[1]


def concatenate_contexts(contexts: Sequence[ContextSet]) -> ContextSet:
    """Stack batches of contexts along B, padding every batch's rows to the largest K.

    Args:
        contexts: one or more batches with the same number of features F and the same dtype.

    Returns:
        The samples of all batches in order (a single batch as it is).

    Raises:
        InputError: no batch, or batches with different F or dtypes.

    Example:
        >>> a = paper_context([[[1.0, 1.0], [3.0, 1.0]]], [[True, True]],
        ...                   [[[0, 0], [4, 0], [4, 4], [0, 4]]], [4])
        >>> b = paper_context([[[1.0, 1.0]]], [[True]], [[[0, 0], [4, 0], [0, 4]]], [3])
        >>> both = concatenate_contexts([a, b])
        >>> both.rows.shape, both.mask.sum(axis=1).tolist()
        ((3, 9, 5), [9, 9, 6])
    """
    if len(contexts) == 0:
        raise InputError("concatenate_contexts: expected at least one ContextSet, got none")
    features = {(c.rows.shape[2], c.rows.dtype) for c in contexts}
    if len(features) > 1:
        raise InputError(f"concatenate_contexts: batches differ in (F, dtype): {features}")
    if len(contexts) == 1:
        return contexts[0]
    K = max(c.rows.shape[1] for c in contexts)
    samples = sum(len(c.mask) for c in contexts)
    rows = np.zeros((samples, K, contexts[0].rows.shape[2]), dtype=contexts[0].rows.dtype)
    mask = np.zeros((samples, K), dtype=bool)
    kinds = np.full((samples, K), KIND_PADDING, np.result_type(*(c.kinds for c in contexts)))
    first = 0
    for context in contexts:  # each batch copied once, into its padded place
        last, width = first + len(context.mask), context.mask.shape[1]
        rows[first:last, :width], mask[first:last, :width] = context.rows, context.mask
        kinds[first:last, :width] = context.kinds
        first = last
    return ContextSet(rows=rows, mask=mask, kinds=kinds)
