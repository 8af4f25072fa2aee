"""Random regions of interest: uniform in the polygon, within a reach, or near a vertex."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmguard.errors import GeometryError
from swarmguard.geometry import ConvexPolygon

__all__ = ["uniform_in_polygon", "uniform_in_reach"]

#: Rejection draws before giving up on a region that barely overlaps the polygon.
_MAX_TRIES = 100_000
#: Candidate points drawn and tested at once.
_BATCH = 64


def uniform_in_polygon(rng: np.random.Generator, polygon: ConvexPolygon) -> NDArray[np.float64]:
    """One point uniform in the polygon: (2,) float64, metres.

    Picks a fan triangle by area, then a uniform point in it (no rejection).

    Example:
        >>> square = ConvexPolygon([[0, 0], [1, 0], [1, 1], [0, 1]])
        >>> bool(square.contains(uniform_in_polygon(np.random.default_rng(0), square)))
        True
    """
    vertices = polygon.vertices
    a, b, c = vertices[0], vertices[1:-1], vertices[2:]
    areas = 0.5 * np.abs((b[:, 0] - a[0]) * (c[:, 1] - a[1]) - (b[:, 1] - a[1]) * (c[:, 0] - a[0]))
    triangle = rng.choice(len(areas), p=areas / areas.sum())
    u, v = rng.uniform(size=2)
    if u + v > 1.0:
        u, v = 1.0 - u, 1.0 - v
    return a + u * (b[triangle] - a) + v * (c[triangle] - a)


def uniform_in_reach(
    rng: np.random.Generator, polygon: ConvexPolygon, centre: NDArray[np.float64], reach: float
) -> NDArray[np.float64]:
    """One point uniform in the part of the polygon within ``reach`` of ``centre``.

    Candidates are drawn uniformly in the box where the polygon's and the disc's bounding boxes
    overlap, and the first inside both is taken.

    Args:
        rng: random generator.
        polygon: the deployment area.
        centre: (2,) float64, metres.
        reach: metres, > 0.

    Raises:
        GeometryError: no point of the polygon lies within reach.

    Example:
        >>> square = ConvexPolygon([[0, 0], [10, 0], [10, 10], [0, 10]])
        >>> point = uniform_in_reach(np.random.default_rng(0), square, np.array([1.0, 1.0]), 2.0)
        >>> bool(np.hypot(*(point - 1.0)) < 2.0)
        True
    """
    bounds = polygon.bounds
    low = np.maximum(bounds[0], centre - reach)
    high = np.minimum(bounds[1], centre + reach)
    if np.all(low < high):
        for _ in range(_MAX_TRIES // _BATCH):
            points = rng.uniform(low, high, size=(_BATCH, 2))
            inside = (np.hypot(*(points - centre).T) < reach) & polygon.contains(
                points, strict=True
            )
            if inside.any():
                return points[np.argmax(inside)]
    raise GeometryError(
        f"no point of the polygon lies within reach {reach} m of {centre.tolist()}; "
        "increase the reach"
    )
