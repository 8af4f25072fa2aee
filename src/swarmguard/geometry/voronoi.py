"""Bounded Voronoi cells of whole swarms, clipped to their polygons, for many runs at once.

A robot's cell is its polygon intersected with the half-planes closer to it than to each other
participating robot. Cells are built by clipping the polygon with the bisector of every robot
pair (Sutherland-Hodgman), in one compiled kernel over all runs and robots: exact, and tens of
times faster than shapely's per-swarm ``voronoi_polygons`` (``python -m benchmarks.simulation``).
A swarm of more than :data:`ALL_PAIRS_ROBOTS` robots clips each cell by its
:data:`NEAR_CANDIDATES` nearest robots only (a k-d tree finds them) and checks the result: a cell
that reaches beyond half the distance to the farthest of them could be cut by another robot, so
it is clipped again by every robot near enough to cut it. The cells are the same (to rounding),
the cost linear in the swarm.

Degenerate swarms follow three rules, never a crash or a NaN:

* one robot: its cell is the whole polygon; two robots or collinear robots: plain bisectors;
* coincident robots (identical positions) are separated as if robot k were displaced by an
  infinitesimal amount in the direction of the angle ``k × golden angle``: each gets a wedge of
  the cell they would share, so the cells still partition the polygon and the robots still part;
* a robot whose cell is empty (it lies outside the polygon, beyond other robots) gets count 0,
  area 0 and, from :func:`cell_centroids`, its own position as centroid.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from swarmguard.errors import InputError

__all__ = [
    "ALL_PAIRS_ROBOTS",
    "NEAR_CANDIDATES",
    "Cells",
    "cell_centroids",
    "cell_second_moments",
    "coverage_cost",
    "nearest_other_distances",
    "nearest_site_owns",
    "voronoi_cells",
]

_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))

#: Swarms up to this size clip every cell by every other robot (the simulated swarms' path).
ALL_PAIRS_ROBOTS = 64

#: Larger swarms clip each cell by this many nearest robots first.
NEAR_CANDIDATES = 24

#: Relative margin of the check that no robot beyond the candidates can cut a cell.
_REACH_MARGIN = 1e-9


@dataclass(frozen=True)
class Cells:
    """Convex cells, one per robot, padded to a common vertex count.

    Attributes:
        vertices: (R, N, M, 2) float64, metres, counter-clockwise, M at least the largest
            count; slots at and beyond ``counts`` repeat the last valid vertex (zeros for empty
            cells).
        counts: (R, N) int64, the number of valid vertices (0 for an empty or absent cell).
        areas: (R, N) float64, square metres.
        centroids: (R, N, 2) float64, metres; NaN where the area is 0.
    """

    vertices: NDArray[np.float64]
    counts: NDArray[np.int64]
    areas: NDArray[np.float64]
    centroids: NDArray[np.float64]

    def polygon(self, run: int, robot: int) -> NDArray[np.float64]:
        """(count, 2) float64: the valid vertices of one cell."""
        return self.vertices[run, robot, : self.counts[run, robot]]


def voronoi_cells(
    sites: ArrayLike,
    polygon_vertices: ArrayLike,
    participating: ArrayLike | None = None,
    weights: ArrayLike | None = None,
) -> Cells:
    """The Voronoi cells of every robot of every run, clipped to the run's convex polygon.

    Args:
        sites: (R, N, 2) float64, metres: the positions the tessellation is built from (the
            broadcast positions). Padded robots may hold any finite value.
        polygon_vertices: (R, V, 2) float64, metres, counter-clockwise convex polygons, padded
            by repeating the last vertex (see :func:`~swarmguard.geometry.polygon.pad_polygons`);
            (V, 2) is broadcast to every run.
        participating: (R, N) bool, which robots take part in everyone's tessellation (False for
            padding and for robots that the countermeasure excludes). A robot that does not
            participate still gets the cell it would have among the participating others.
            All True if None.
        weights: (R, N) float64, square metres, power weights (None: all 0, the Voronoi
            cells): robot i's cell holds the points q with ``‖q − p_i‖² − w_i`` least, so a
            robot of lower weight cedes ground to its neighbours (a cell may then be empty).
            With any weight not 0, every cell is clipped by every robot, whatever the swarm's
            size.

    Returns:
        Cells with vertices (R, N, M, 2) and counts (R, N): M = V + 2N up to
        :data:`ALL_PAIRS_ROBOTS` robots, V + 2 (:data:`NEAR_CANDIDATES` + 1) beyond.

    Raises:
        InputError: wrong shapes, NaN/inf sites or weights.

    Example:
        >>> square = np.array([[0.0, 0], [2, 0], [2, 2], [0, 2]])
        >>> cells = voronoi_cells(np.array([[[0.5, 1.0], [1.5, 1.0]]]), square)
        >>> cells.areas.tolist()
        [[2.0, 2.0]]
        >>> cell_centroids(cells, np.array([[[0.5, 1.0], [1.5, 1.0]]])).tolist()
        [[[0.5, 1.0], [1.5, 1.0]]]
    """
    points = np.asarray(sites, dtype=np.float64)
    if points.ndim != 3 or points.shape[-1] != 2:
        raise InputError(f"sites must have shape (R, N, 2), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise InputError("sites contain NaN or inf; every robot position must be finite")
    n_runs, n_robots, _ = points.shape
    polygon = np.asarray(polygon_vertices, dtype=np.float64)
    if polygon.ndim == 2:
        polygon = np.broadcast_to(polygon, (n_runs, *polygon.shape))
    if polygon.ndim != 3 or polygon.shape[0] != n_runs or polygon.shape[-1] != 2:
        raise InputError(
            f"polygon_vertices must have shape (R={n_runs}, V, 2) or (V, 2), got {polygon.shape}"
        )
    active = (
        np.ones((n_runs, n_robots), dtype=bool)
        if participating is None
        else np.asarray(participating, dtype=bool)
    )
    if active.shape != (n_runs, n_robots):
        raise InputError(f"participating must have shape {(n_runs, n_robots)}, got {active.shape}")

    power = np.zeros((n_runs, n_robots)) if weights is None else np.asarray(weights, np.float64)
    if power.shape != (n_runs, n_robots):
        raise InputError(f"weights must have shape {(n_runs, n_robots)}, got {power.shape}")
    if not np.all(np.isfinite(power)):
        raise InputError("weights contain NaN or inf; give every robot a finite weight (0: none)")

    virtual_offset = np.stack(
        [np.cos(np.arange(n_robots) * _GOLDEN_ANGLE), np.sin(np.arange(n_robots) * _GOLDEN_ANGLE)],
        axis=-1,
    )
    points, active, polygon, power = (
        np.ascontiguousarray(a) for a in (points, active, polygon, power)
    )
    if n_robots > ALL_PAIRS_ROBOTS and not power.any():
        cells = _cells_near(points, active, polygon, virtual_offset)
        if cells is not None:
            return cells
    everyone = np.broadcast_to(np.arange(n_robots), (n_runs, n_robots, n_robots))
    cells = _Clipping(points, active, polygon, virtual_offset, width=n_robots, weights=power)
    if not cells.clip(everyone, np.ones((n_runs, n_robots), dtype=bool)):
        raise RuntimeError("Voronoi clipping overflowed its vertex buffer; please report this")
    return cells.result()


class _Clipping:
    """The output buffers of one tessellation, filled by :func:`_clip_cells` a subset at a time."""

    def __init__(
        self,
        points: NDArray[np.float64],
        active: NDArray[np.bool_],
        polygon: NDArray[np.float64],
        virtual_offset: NDArray[np.float64],
        width: int,
        weights: NDArray[np.float64] | None = None,
    ) -> None:
        n_runs, n_robots, _ = points.shape
        power = np.zeros((n_runs, n_robots)) if weights is None else weights
        self.inputs = (points, active, polygon, virtual_offset, power)
        self.vertices = np.zeros((n_runs, n_robots, polygon.shape[1] + 2 * width, 2))
        self.counts = np.zeros((n_runs, n_robots), dtype=np.int64)
        self.areas = np.zeros((n_runs, n_robots))
        self.centroids = np.full((n_runs, n_robots, 2), np.nan)
        self.extents = np.zeros((n_runs, n_robots))

    def clip(self, candidates: NDArray[np.int64], todo: NDArray[np.bool_]) -> bool:
        """Clip the ``todo`` cells by their candidates; False if a cell outgrew the buffer."""
        buffers = (self.vertices, self.counts, self.areas, self.centroids, self.extents)
        return not _clip_cells(*self.inputs, candidates, todo, *buffers)

    def result(self) -> Cells:
        return Cells(self.vertices, self.counts, self.areas, self.centroids)


def _cells_near(
    points: NDArray[np.float64],
    active: NDArray[np.bool_],
    polygon: NDArray[np.float64],
    virtual_offset: NDArray[np.float64],
) -> Cells | None:
    """The cells of large swarms, clipped by each robot's nearest participating others.

    Every robot strictly closer than the farthest of a robot's :data:`NEAR_CANDIDATES` nearest
    is one of them. A robot beyond can cut the cell only if it lies within twice the distance
    from the robot to its cell's farthest vertex; where that reaches past the candidates, the
    cell is clipped again by every robot closer to one of its vertices than the robot is (the
    only robots that can cut it; k-d tree ball queries). None if a cell outgrew the buffer.
    """
    n_runs, n_robots, _ = points.shape
    wanted = NEAR_CANDIDATES + 1  # the robot itself may be among them
    candidates = np.full((n_runs, n_robots, wanted), -1, dtype=np.int64)
    reach = np.full((n_runs, n_robots), np.inf)
    trees: dict[int, tuple[cKDTree, NDArray[np.int64]]] = {}
    for run in range(n_runs):
        members = np.flatnonzero(active[run])
        if len(members) <= wanted:
            candidates[run, :, : len(members)] = members
            continue
        trees[run] = (cKDTree(points[run, members]), members)
        distances, found = trees[run][0].query(points[run], k=wanted)
        candidates[run] = np.sort(members[found], axis=1)
        reach[run] = distances[:, -1]
    cells = _Clipping(points, active, polygon, virtual_offset, width=wanted)
    if not cells.clip(candidates, np.ones((n_runs, n_robots), dtype=bool)):
        return None
    unsure = 2.0 * np.sqrt(cells.extents) * (1.0 + _REACH_MARGIN) >= reach
    if not unsure.any():
        return cells.result()
    pairs: list[tuple[int, NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]] = []
    for run, robots in ((r, np.flatnonzero(unsure[r])) for r in np.flatnonzero(unsure.any(1))):
        tree, members = trees[run]
        counts = cells.counts[run, robots]
        corners = cells.vertices[run, robots][np.arange(cells.vertices.shape[2]) < counts[:, None]]
        owner = np.repeat(robots, counts)
        radius = np.linalg.norm(corners - points[run, owner], axis=-1) * (1.0 + _REACH_MARGIN)
        found = tree.query_ball_point(corners, radius)
        lengths = np.fromiter(map(len, found), np.int64, len(found))
        near = np.fromiter(itertools.chain.from_iterable(found), np.int64, int(lengths.sum()))
        # each (robot, nearby member) once, by robot, then member: the robot's candidates
        robot, member = np.divmod(
            np.unique(np.repeat(owner, lengths) * len(members) + near), len(members)
        )
        first = np.searchsorted(robot, robot)  # where each robot's candidates start
        pairs.append((run, robot, np.arange(len(robot)) - first, members[member]))
    width = max((int(rank.max(initial=-1)) + 1 for *_, rank, _ in pairs), default=0)
    wider = np.full((n_runs, n_robots, width), -1, np.int64)
    for run, robot, rank, member in pairs:
        wider[run, robot, rank] = member
    return cells.result() if cells.clip(wider, unsure) else None


@numba.njit(cache=True)
def _clip_by(
    points: NDArray[np.float64],
    active: NDArray[np.bool_],
    polygon: NDArray[np.float64],
    virtual_offset: NDArray[np.float64],
    weights: NDArray[np.float64],
    run: int,
    robot: int,
    others: NDArray[np.int64],
    current: NDArray[np.float64],
    clipped: NDArray[np.float64],
) -> int:
    """Clip run ``run``'s polygon by the (power) bisectors of ``robot`` and each of ``others``
    (in their order; -1, the robot itself and non-participants are skipped); the cell ends in
    ``current``. Returns its vertex count, or -1 on buffer overflow."""
    n_polygon = polygon.shape[1]
    n_slots = current.shape[0]
    count = 0
    for k in range(n_polygon):
        if count == 0 or (
            polygon[run, k, 0] != current[count - 1, 0]
            or polygon[run, k, 1] != current[count - 1, 1]
        ):
            current[count, 0] = polygon[run, k, 0]
            current[count, 1] = polygon[run, k, 1]
            count += 1
    if (
        count > 1
        and current[0, 0] == current[count - 1, 0]
        and current[0, 1] == current[count - 1, 1]
    ):
        count -= 1
    px, py = points[run, robot, 0], points[run, robot, 1]
    for other in others:
        if other < 0 or other == robot or not active[run, other] or count == 0:
            continue
        nx = points[run, other, 0] - px
        ny = points[run, other, 1] - py
        if nx == 0.0 and ny == 0.0:
            nx = virtual_offset[other, 0] - virtual_offset[robot, 0]
            ny = virtual_offset[other, 1] - virtual_offset[robot, 1]
        mx = 0.5 * (points[run, other, 0] + px)
        my = 0.5 * (points[run, other, 1] + py)
        shift = 0.5 * (weights[run, robot] - weights[run, other])
        new_count = 0
        for k in range(count):
            nxt = k + 1 if k + 1 < count else 0
            side = (current[k, 0] - mx) * nx + (current[k, 1] - my) * ny - shift
            next_side = (current[nxt, 0] - mx) * nx + (current[nxt, 1] - my) * ny - shift
            if side <= 0.0:
                if new_count >= n_slots:
                    return -1
                clipped[new_count, 0] = current[k, 0]
                clipped[new_count, 1] = current[k, 1]
                new_count += 1
            if (side <= 0.0) != (next_side <= 0.0):
                if new_count >= n_slots:
                    return -1
                fraction = side / (side - next_side)
                clipped[new_count, 0] = current[k, 0] + fraction * (current[nxt, 0] - current[k, 0])
                clipped[new_count, 1] = current[k, 1] + fraction * (current[nxt, 1] - current[k, 1])
                new_count += 1
        for k in range(new_count):
            current[k, 0] = clipped[k, 0]
            current[k, 1] = clipped[k, 1]
        count = new_count
    return count


@numba.njit(cache=True, nogil=True)
def _clip_cells(
    points: NDArray[np.float64],
    active: NDArray[np.bool_],
    polygon: NDArray[np.float64],
    virtual_offset: NDArray[np.float64],
    weights: NDArray[np.float64],
    candidates: NDArray[np.int64],
    todo: NDArray[np.bool_],
    out_vertices: NDArray[np.float64],
    out_counts: NDArray[np.int64],
    out_areas: NDArray[np.float64],
    out_centroids: NDArray[np.float64],
    out_extents: NDArray[np.float64],
) -> bool:
    """Sutherland-Hodgman clipping of each ``todo`` cell of each run by the bisectors of its
    candidates (R, N, C), in their order.

    Keeps, for cell i and site j, the points q with
    dot(q - (p_i + p_j)/2, p_j - p_i) <= (w_i - w_j)/2 (the power bisector; w = 0: Voronoi).
    Writes out_vertices (R, N, M, 2), out_counts (R, N), the cells' areas and centroids (summed
    in vertex order about the first vertex, as polygon_area_centroid does) and extents (the
    squared distance from the site to the farthest vertex); returns True when a cell has more
    than M vertices.
    """
    n_runs, n_robots = points.shape[0], points.shape[1]
    n_out = out_vertices.shape[2]
    n_work = polygon.shape[1] + 2 * n_robots
    current = np.empty((n_work, 2))
    clipped = np.empty((n_work, 2))
    for run in range(n_runs):
        for robot in range(n_robots):
            if not todo[run, robot]:
                continue
            count = _clip_by(
                points,
                active,
                polygon,
                virtual_offset,
                weights,
                run,
                robot,
                candidates[run, robot],
                current,
                clipped,
            )
            if count < 0 or count > n_out:
                return True
            out_counts[run, robot] = count
            twice_area, moment_x, moment_y, extent = 0.0, 0.0, 0.0, 0.0
            px, py = points[run, robot, 0], points[run, robot, 1]
            for k in range(count):
                nxt = k + 1 if k + 1 < count else 0
                ax, ay = current[k, 0] - current[0, 0], current[k, 1] - current[0, 1]
                bx, by = current[nxt, 0] - current[0, 0], current[nxt, 1] - current[0, 1]
                cross = ax * by - ay * bx
                twice_area += cross
                moment_x += cross * (ax + bx)
                moment_y += cross * (ay + by)
                extent = max(extent, (current[k, 0] - px) ** 2 + (current[k, 1] - py) ** 2)
            out_extents[run, robot] = extent
            if twice_area > 0.0:
                out_areas[run, robot] = 0.5 * twice_area
                out_centroids[run, robot, 0] = moment_x / (3.0 * twice_area) + current[0, 0]
                out_centroids[run, robot, 1] = moment_y / (3.0 * twice_area) + current[0, 1]
            else:
                out_areas[run, robot] = 0.0
                out_centroids[run, robot, 0] = np.nan
                out_centroids[run, robot, 1] = np.nan
            for k in range(n_out):
                source = k if k < count else count - 1
                out_vertices[run, robot, k, 0] = current[source, 0] if count > 0 else 0.0
                out_vertices[run, robot, k, 1] = current[source, 1] if count > 0 else 0.0
    return False


def cell_centroids(cells: Cells, sites: ArrayLike) -> NDArray[np.float64]:
    """The centroid of each cell; a robot with an empty or zero-area cell keeps its own position.

    Args:
        cells: from :func:`voronoi_cells`.
        sites: (R, N, 2) float64, metres, the positions the cells were built from.

    Returns:
        (R, N, 2) float64, metres.
    """
    return np.where(np.isnan(cells.centroids), np.asarray(sites, dtype=np.float64), cells.centroids)


def cell_second_moments(cells: Cells, sites: ArrayLike) -> NDArray[np.float64]:
    """Each cell's second moment about its robot, ``∫_cell ‖q − p_i‖² dq``.

    Args:
        cells: from :func:`voronoi_cells`.
        sites: (R, N, 2) float64, metres, the positions the cells were built from.

    Returns:
        (R, N) float64, m⁴; 0 for an empty cell.

    Example:
        >>> square = np.array([[0.0, 0], [2, 0], [2, 2], [0, 2]])
        >>> sites = np.array([[[1.0, 1.0]]])
        >>> cell_second_moments(voronoi_cells(sites, square), sites).round(4).tolist()  # 2⁴/6
        [[2.6667]]
    """
    here = np.asarray(sites, dtype=np.float64)[:, :, None, :]
    start = cells.vertices - here  # (R, N, M, 2), slots past the count repeat the last vertex
    slot = np.arange(cells.vertices.shape[2])
    following = np.where(slot + 1 < cells.counts[..., None], slot + 1, 0)
    end = np.take_along_axis(start, following[..., None], axis=2)
    cross = start[..., 0] * end[..., 1] - start[..., 1] * end[..., 0]
    spread = np.sum(start * start + start * end + end * end, axis=-1)
    real = slot < cells.counts[..., None]
    return np.sum(np.where(real, cross * spread, 0.0), axis=-1) / 12.0


def coverage_cost(
    sites: ArrayLike, polygon_vertices: ArrayLike, participating: ArrayLike | None = None
) -> NDArray[np.float64]:
    """The Lloyd (coverage) cost of each run: ``Σ_i ∫_{V_i} ‖q − p_i‖² dq`` over the Voronoi
    cells V_i of the participating robots alone, clipped to the polygon; what Lloyd's
    algorithm lowers, and lower is better covered.

    Args:
        sites: (R, N, 2) float64, metres. polygon_vertices: as :func:`voronoi_cells`.
        participating: (R, N) bool, the robots that cover (all if None).

    Returns:
        (R,) float64, m⁴.

    Example:
        >>> square = np.array([[0.0, 0], [2, 0], [2, 2], [0, 2]])
        >>> coverage_cost(np.array([[[0.5, 1.0], [1.5, 1.0]]]), square).round(4).tolist()
        [1.6667]
    """
    points = np.asarray(sites, dtype=np.float64)
    active = (
        np.ones(points.shape[:2], dtype=bool)
        if participating is None
        else np.asarray(participating, dtype=bool)
    )
    moments = cell_second_moments(voronoi_cells(points, polygon_vertices, active), points)
    return np.sum(np.where(active, moments, 0.0), axis=1)


def nearest_site_owns(
    points: ArrayLike, sites: ArrayLike, participating: ArrayLike | None = None
) -> NDArray[np.bool_]:
    """Whether each robot's point lies in that robot's own Voronoi cell.

    The test is "no participating robot is strictly closer to the point", which is exactly
    membership of the (closed) Voronoi cell for a point inside the polygon.

    Args:
        points: (R, N, 2) float64, metres: one point per robot (e.g. its region of interest).
        sites: (R, N, 2) float64, metres: robot positions.
        participating: (R, N) bool, the robots that compete for the point; all if None.
            A robot always competes for its own point.

    Returns:
        (R, N) bool.

    Example:
        >>> sites = np.array([[[0.0, 0.0], [2.0, 0.0]]])
        >>> nearest_site_owns(np.array([[[0.9, 0.0], [0.9, 0.0]]]), sites).tolist()
        [[True, False]]
    """
    pts = np.asarray(points, dtype=np.float64)
    robots = np.asarray(sites, dtype=np.float64)
    n_robots = robots.shape[1]
    active = (
        np.ones(robots.shape[:2], dtype=bool)
        if participating is None
        else np.asarray(participating, dtype=bool)
    )
    distance_sq = np.sum((pts[:, :, None, :] - robots[:, None, :, :]) ** 2, axis=-1)
    own = np.einsum("rii->ri", distance_sq)
    rivals = active[:, None, :] & ~np.eye(n_robots, dtype=bool)[None]
    closer = rivals & (distance_sq < own[..., None])
    return ~np.any(closer, axis=-1)


#: Robots per swarm beyond which :func:`nearest_other_distances` searches a k-d tree rather than
#: every pair.
NEAREST_BY_TREE_ROBOTS = 256


def nearest_other_distances(positions: ArrayLike, present: ArrayLike) -> NDArray[np.float64]:
    """Each robot's distance to the nearest other present robot of its run.

    Args:
        positions: (R, N, 2) float64, metres.
        present: (R, N) bool: the robots that count as neighbours.

    Returns:
        (R, N) float64, metres; inf for a robot with no other present robot.

    Example:
        >>> positions = np.array([[[0.0, 0.0], [3.0, 4.0], [9.0, 9.0]]])
        >>> nearest_other_distances(positions, [[True, True, False]]).round(2).tolist()
        [[5.0, 5.0, 7.81]]
    """
    pts = np.asarray(positions, dtype=np.float64)
    mask = np.asarray(present, dtype=bool)
    if pts.shape[1] > NEAREST_BY_TREE_ROBOTS:
        return _nearest_by_tree(pts, mask)
    others = mask[:, None, :] & ~np.eye(pts.shape[1], dtype=bool)
    gaps = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=-1)
    return np.min(np.where(others, gaps, np.inf), axis=-1)


def _nearest_by_tree(pts: NDArray[np.float64], present: NDArray[np.bool_]) -> NDArray[np.float64]:
    """:func:`nearest_other_distances` by a k-d tree per run, for large swarms (the pairwise
    distances of 10,000 robots take seconds): each robot's nearest other present robot is found
    by the tree, and its distance computed as the pairwise one is, so the two agree to the bit."""
    nearest = np.full(present.shape, np.inf)
    for run in range(pts.shape[0]):
        members = np.flatnonzero(present[run])
        if members.size == 0:
            continue
        _, found = cKDTree(pts[run, members]).query(pts[run], k=min(2, members.size))
        found = members[np.asarray(found).reshape(pts.shape[1], -1)]
        robots = np.arange(pts.shape[1])
        pick = np.where(found[:, 0] == robots, found[:, -1], found[:, 0])
        other = pick != robots
        gap = np.linalg.norm(pts[run, robots[other]] - pts[run, pick[other]], axis=-1)
        nearest[run, robots[other]] = gap
    return nearest
