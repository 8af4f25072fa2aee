"""The convex deployment area: a validated, counter-clockwise convex polygon."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, Delaunay, QhullError

from swarmguard.errors import GeometryError

__all__ = [
    "ConvexPolygon",
    "closest_points_on_segments",
    "convex_hull_polygon",
    "delaunay_triangles",
    "pad_polygons",
    "points_in_polygons",
    "polygon_area_centroid",
]

#: Relative tolerance (of the polygon's extent) below which a vertex counts as collinear.
_COLLINEAR_TOLERANCE = 1e-9


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


@dataclass(frozen=True, eq=False)
class ConvexPolygon:
    """A convex polygon with vertices in counter-clockwise order, validated on creation.

    Any vertex order is accepted (clockwise, rotated, or with the first vertex repeated at the
    end, as the published data stores it) and normalised to counter-clockwise order starting at
    the vertex with the smallest (x, y). Collinear vertices are rejected rather than silently
    dropped, because the detector's context has one row per vertex.

    Args:
        vertices: (V, 2) float64, metres; V >= 3.

    Raises:
        GeometryError: fewer than 3 vertices, NaN/inf, zero area, repeated or collinear vertices,
            or a non-convex vertex sequence.

    Example:
        >>> square = ConvexPolygon([[0, 0], [0, 2], [2, 2], [2, 0]])
        >>> square.area, square.centroid.tolist()
        (4.0, [1.0, 1.0])
        >>> square.vertices[1].tolist()  # counter-clockwise from the lowest-left vertex
        [2.0, 0.0]
    """

    vertices: NDArray[np.float64] = field(repr=False)

    def __init__(self, vertices: ArrayLike) -> None:
        object.__setattr__(self, "vertices", _normalise_vertices(vertices))

    @property
    def n_vertices(self) -> int:
        """Number of vertices V."""
        return int(self.vertices.shape[0])

    @property
    def edges(self) -> NDArray[np.float64]:
        """(V, 2, 2) float64: edge k runs from vertex k to vertex k+1 (cyclic)."""
        return np.stack([self.vertices, np.roll(self.vertices, -1, axis=0)], axis=1)

    @property
    def area(self) -> float:
        """Area in square metres."""
        return float(polygon_area_centroid(self.vertices)[0])

    @property
    def centroid(self) -> NDArray[np.float64]:
        """(2,) float64, metres: the centroid of the area."""
        return polygon_area_centroid(self.vertices)[1]

    @property
    def bounds(self) -> NDArray[np.float64]:
        """(2, 2) float64: [[x_min, y_min], [x_max, y_max]] in metres."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def contains(self, points: ArrayLike, *, strict: bool = False) -> NDArray[np.bool_]:
        """Whether points lie in the polygon.

        Args:
            points: (..., 2) float64, metres.
            strict: if True, points on the boundary count as outside (as shapely's
                ``contains``); otherwise as inside (shapely's ``covers``).

        Returns:
            (...,) bool.

        Example:
            >>> ConvexPolygon([[0, 0], [1, 0], [0, 1]]).contains([[0.2, 0.2], [1, 1], [0, 0]])
            array([ True, False,  True])
        """
        pts = np.asarray(points, dtype=np.float64)
        start = self.vertices
        direction = np.roll(self.vertices, -1, axis=0) - start
        side = _cross(direction, pts[..., None, :] - start)
        return np.all(side > 0, axis=-1) if strict else np.all(side >= 0, axis=-1)

    def delaunay_triangles(self) -> NDArray[np.float64]:
        """(T, 3, 2) float64: the Delaunay triangulation of the vertices (T = V - 2).

        Example:
            >>> ConvexPolygon([[0, 0], [1, 0], [1, 1], [0, 1]]).delaunay_triangles().shape
            (2, 3, 2)
        """
        return delaunay_triangles(self.vertices)

    def closest_boundary_points(self, points: ArrayLike) -> NDArray[np.float64]:
        """The point of every edge closest to each point.

        Args:
            points: (..., 2) float64, metres.

        Returns:
            (..., V, 2) float64, metres; entry k lies on edge k (vertex k to k+1).

        Example:
            >>> square = ConvexPolygon([[0, 0], [1, 0], [1, 1], [0, 1]])
            >>> square.closest_boundary_points([0.5, 0.25]).tolist()
            [[0.5, 0.0], [1.0, 0.25], [0.5, 1.0], [0.0, 0.25]]
        """
        return closest_points_on_segments(points, self.edges)

    def to_shapely(self) -> shapely.Polygon:
        """The same polygon as a ``shapely.Polygon``."""
        return shapely.Polygon(self.vertices)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ConvexPolygon) and np.array_equal(self.vertices, other.vertices)

    def __hash__(self) -> int:
        return hash(self.vertices.tobytes())

    def __repr__(self) -> str:
        return f"ConvexPolygon(n_vertices={self.n_vertices}, area={self.area:.3f})"


def _normalise_vertices(vertices: ArrayLike) -> NDArray[np.float64]:
    try:
        pts = np.array(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"polygon vertices must be numbers of shape (V, 2): {exc}") from exc
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise GeometryError(f"polygon vertices must have shape (V, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise GeometryError("polygon vertices contain NaN or inf; give finite coordinates")
    if len(pts) > 3 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    if len(pts) < 3:
        raise GeometryError(f"a polygon needs at least 3 vertices, got {len(pts)}")
    if len(np.unique(pts, axis=0)) != len(pts):
        raise GeometryError("polygon vertices contain a repeated point; give each vertex once")
    extent = float(np.max(pts.max(axis=0) - pts.min(axis=0)))
    turns = _cross(pts - np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0) - pts)
    tolerance = _COLLINEAR_TOLERANCE * extent**2
    if np.all(np.abs(turns) <= tolerance):
        raise GeometryError("polygon is degenerate: all vertices lie on one line (zero area)")
    if np.any(np.abs(turns) <= tolerance):
        index = int(np.argmin(np.abs(turns)))
        raise GeometryError(
            f"polygon vertex {index} {pts[index].tolist()} is collinear with its neighbours; "
            "remove it"
        )
    if not (np.all(turns > 0) or np.all(turns < 0)):
        raise GeometryError(
            "polygon is not convex (or its vertices are not in boundary order); "
            "give the vertices of a convex polygon in clockwise or counter-clockwise order"
        )
    winding = np.sum(_cross(pts, np.roll(pts, -1, axis=0)))
    if winding < 0:
        pts = pts[::-1]
    start = np.lexsort((pts[:, 1], pts[:, 0]))[0]
    return np.ascontiguousarray(np.roll(pts, -start, axis=0))


def polygon_area_centroid(
    vertices: NDArray[np.float64], counts: NDArray[np.int_] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Area and centroid of (batches of) simple polygons, counter-clockwise.

    Sums run in vertex order (not numpy's pairwise order), so a polygon's result does not depend
    on how much padding its batch carries.

    Args:
        vertices: (..., M, 2) float64, metres.
        counts: (...,) int, the number of valid leading vertices of each polygon; all M if None.

    Returns:
        area (...,) float64 in m² (0 for polygons with fewer than 3 vertices) and
        centroid (..., 2) float64 in metres (NaN where the area is 0).

    Example:
        >>> area, centroid = polygon_area_centroid(np.array([[0.0, 0], [2, 0], [2, 1], [0, 1]]))
        >>> float(area), centroid.tolist()
        (2.0, [1.0, 0.5])
    """
    verts = np.asarray(vertices, dtype=np.float64)
    n_slots = verts.shape[-2]
    if counts is None:
        counts = np.full(verts.shape[:-2], n_slots)
    slot = np.arange(n_slots)
    valid = slot < counts[..., None]
    origin = verts[..., :1, :]
    rel = verts - origin
    nxt_index = np.where(slot + 1 < counts[..., None], slot + 1, 0)
    rel_next = np.take_along_axis(rel, nxt_index[..., None], axis=-2)
    cross = np.where(valid, _cross(rel, rel_next), 0.0)
    twice_area = np.add.accumulate(cross, axis=-1)[..., -1]
    moment = np.add.accumulate(cross[..., None] * (rel + rel_next), axis=-2)[..., -1, :]
    area = 0.5 * twice_area
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.where(
            (twice_area > 0)[..., None],
            moment / (3.0 * np.where(twice_area > 0, twice_area, 1.0))[..., None]
            + origin[..., 0, :],
            np.nan,
        )
    return np.maximum(area, 0.0), centroid


def delaunay_triangles(points: ArrayLike) -> NDArray[np.float64]:
    """(T, 3, 2) float64: the Delaunay triangles of a set of points, each counter-clockwise.

    Args:
        points: (P, 2) float64, metres; P >= 3 and not all collinear.

    Raises:
        GeometryError: fewer than 3 points, or all on one line.

    Example:
        >>> delaunay_triangles([[0, 0], [1, 0], [0, 1]]).tolist()
        [[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]]
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
        raise GeometryError(f"Delaunay triangles need (P >= 3, 2) points, got {pts.shape}")
    try:
        triangulation = Delaunay(pts)
    except QhullError as exc:
        raise GeometryError("Delaunay triangles of collinear points do not exist") from exc
    triangles = pts[np.sort(triangulation.simplices, axis=1)]
    clockwise = _cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]) < 0
    triangles[clockwise] = triangles[clockwise][:, [0, 2, 1]]
    return triangles


def closest_points_on_segments(points: ArrayLike, segments: ArrayLike) -> NDArray[np.float64]:
    """The point of each segment closest to each point.

    Args:
        points: (..., 2) float64, metres.
        segments: (S, 2, 2) float64: segment s runs from segments[s, 0] to segments[s, 1].

    Returns:
        (..., S, 2) float64, metres.

    Example:
        >>> closest_points_on_segments([2.0, 1.0], [[[0, 0], [1, 0]]]).tolist()
        [[1.0, 0.0]]
    """
    pts = np.asarray(points, dtype=np.float64)[..., None, :]
    seg = np.asarray(segments, dtype=np.float64)
    start, direction = seg[:, 0], seg[:, 1] - seg[:, 0]
    length_sq = np.sum(direction**2, axis=-1)
    fraction = np.sum((pts - start) * direction, axis=-1) / np.where(length_sq > 0, length_sq, 1)
    return start + np.clip(fraction, 0.0, 1.0)[..., None] * direction


def pad_polygons(
    polygons: Sequence[ConvexPolygon],
) -> tuple[NDArray[np.float64], NDArray[np.int_]]:
    """Stack polygons of different vertex counts into one padded array.

    Args:
        polygons: R polygons.

    Returns:
        vertices (R, V_max, 2) float64 (padding repeats each polygon's last vertex, which adds
        zero-length edges and so changes no area, cell or containment) and counts (R,) int.

    Example:
        >>> verts, counts = pad_polygons([ConvexPolygon([[0, 0], [1, 0], [0, 1]]),
        ...                               ConvexPolygon([[0, 0], [1, 0], [1, 1], [0, 1]])])
        >>> verts.shape, counts.tolist()
        ((2, 4, 2), [3, 4])
    """
    if len(polygons) == 0:
        raise GeometryError("pad_polygons needs at least one polygon")
    counts = np.array([p.n_vertices for p in polygons])
    padded = np.empty((len(polygons), int(counts.max()), 2))
    for index, polygon in enumerate(polygons):
        padded[index, : polygon.n_vertices] = polygon.vertices
        padded[index, polygon.n_vertices :] = polygon.vertices[-1]
    return padded, counts


def convex_hull_polygon(points: ArrayLike) -> ConvexPolygon:
    """The convex hull of a set of points as a :class:`ConvexPolygon`.

    Example:
        >>> convex_hull_polygon([[0, 0], [1, 0], [0, 1], [0.2, 0.2]]).n_vertices
        3
    """
    pts = np.asarray(points, dtype=np.float64)
    try:
        hull = ConvexHull(pts)
    except QhullError as exc:
        raise GeometryError("the convex hull of collinear points has no area") from exc
    return ConvexPolygon(pts[hull.vertices])


def points_in_polygons(
    points: ArrayLike,
    vertices: ArrayLike,
    counts: ArrayLike,
    *,
    strict: bool = False,
) -> NDArray[np.bool_]:
    """Whether points lie in their run's convex polygon, for many runs at once.

    Args:
        points: (R, N, 2) float64, metres.
        vertices: (R, V, 2) float64, counter-clockwise convex polygons padded as by
            :func:`pad_polygons`.
        counts: (R,) int, valid vertices per polygon.
        strict: if True, the boundary counts as outside.

    Returns:
        (R, N) bool.

    Example:
        >>> verts, counts = pad_polygons([ConvexPolygon([[0, 0], [1, 0], [0, 1]])])
        >>> points_in_polygons([[[0.2, 0.2], [0.0, 0.5]]], verts, counts, strict=True).tolist()
        [[True, False]]
    """
    pts = np.asarray(points, dtype=np.float64)
    verts = np.ascontiguousarray(vertices, dtype=np.float64)
    n_valid = np.ascontiguousarray(counts, dtype=np.int64)
    if pts.ndim != 3 or pts.shape[0] != verts.shape[0] or n_valid.shape != (verts.shape[0],):
        raise GeometryError(
            f"points_in_polygons: expected points (R, N, 2), vertices (R, V, 2), counts (R,); "
            f"got {pts.shape}, {verts.shape}, {n_valid.shape}"
        )
    inside = np.empty(pts.shape[:2], dtype=bool)
    _points_in_polygons(np.ascontiguousarray(pts), verts, n_valid, strict, inside)
    return inside


@numba.njit(cache=True, nogil=True)
def _points_in_polygons(
    points: NDArray[np.float64],
    vertices: NDArray[np.float64],
    counts: NDArray[np.int64],
    strict: bool,
    inside: NDArray[np.bool_],
) -> None:
    for run in range(points.shape[0]):
        count = counts[run]
        for point in range(points.shape[1]):
            px, py = points[run, point, 0], points[run, point, 1]
            result = True
            for k in range(count):
                nxt = k + 1 if k + 1 < count else 0
                ax, ay = vertices[run, k, 0], vertices[run, k, 1]
                side = (vertices[run, nxt, 0] - ax) * (py - ay) - (vertices[run, nxt, 1] - ay) * (
                    px - ax
                )
                if side < 0.0 or (strict and side == 0.0):
                    result = False
                    break
            inside[run, point] = result
