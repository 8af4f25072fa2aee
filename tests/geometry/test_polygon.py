"""ConvexPolygon validation and the batched polygon helpers."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmguard.errors import GeometryError
from swarmguard.geometry import (
    ConvexPolygon,
    closest_points_on_segments,
    convex_hull_polygon,
    delaunay_triangles,
    pad_polygons,
    points_in_polygons,
    polygon_area_centroid,
)

SQUARE = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]


def random_convex(seed: int) -> ConvexPolygon:
    rng = np.random.default_rng(seed)
    return convex_hull_polygon(rng.uniform(-5, 5, size=(int(rng.integers(3, 12)), 2)))


@pytest.mark.parametrize(
    "vertices",
    [SQUARE, SQUARE[::-1], SQUARE[2:] + SQUARE[:2], [*SQUARE, SQUARE[0]]],
    ids=["ccw", "cw", "rotated", "closed"],
)
def test_any_vertex_order_is_normalised(vertices: list[list[float]]) -> None:
    polygon = ConvexPolygon(vertices)
    np.testing.assert_array_equal(polygon.vertices, [[0, 0], [2, 0], [2, 2], [0, 2]])
    assert polygon.area == 4.0


@pytest.mark.parametrize(
    ("vertices", "message"),
    [
        ([[0, 0], [1, 0]], "at least 3 vertices"),
        ([[0, 0], [1, 0], [np.nan, 1]], "NaN"),
        ([[0, 0], [1, 1], [2, 2]], "degenerate"),
        ([[0, 0], [1, 0], [2, 0], [1, 1]], "collinear"),
        ([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]], "not convex"),
        ([[0, 0], [2, 2], [2, 0], [0, 2]], "not convex"),
        ([[0, 0], [1, 0], [1, 0], [0, 1]], "repeated"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "shape"),
        ("abc", "numbers"),
    ],
)
def test_bad_polygons_are_rejected_with_a_reason(vertices: object, message: str) -> None:
    with pytest.raises(GeometryError, match=message):
        ConvexPolygon(vertices)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_area_and_centroid_match_shapely(seed: int) -> None:
    polygon = random_convex(seed)
    reference = shapely.Polygon(polygon.vertices)
    assert polygon.area == pytest.approx(reference.area, rel=1e-12)
    np.testing.assert_allclose(polygon.centroid, reference.centroid.coords[0], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_delaunay_triangles_tile_the_polygon(seed: int) -> None:
    polygon = random_convex(seed)
    triangles = polygon.delaunay_triangles()
    areas, _ = polygon_area_centroid(triangles)
    assert triangles.shape == (polygon.n_vertices - 2, 3, 2)
    assert np.all(areas > 0)  # counter-clockwise
    assert areas.sum() == pytest.approx(polygon.area, rel=1e-12)


def test_delaunay_of_collinear_points_is_an_error() -> None:
    with pytest.raises(GeometryError, match="collinear"):
        delaunay_triangles([[0, 0], [1, 1], [2, 2]])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_containment_agrees_with_shapely(seed: int) -> None:
    polygon = random_convex(seed)
    points = np.random.default_rng(seed).uniform(-6, 6, size=(200, 2))
    reference = shapely.contains_xy(polygon.to_shapely(), points[:, 0], points[:, 1])
    np.testing.assert_array_equal(polygon.contains(points, strict=True), reference)
    verts, counts = pad_polygons([polygon, ConvexPolygon(SQUARE)])
    batched = points_in_polygons(np.stack([points, points]), verts, counts, strict=True)
    np.testing.assert_array_equal(batched[0], reference)


def test_boundary_points_count_as_inside_unless_strict() -> None:
    polygon = ConvexPolygon(SQUARE)
    on_edge = [[1.0, 0.0], [0.0, 0.0]]
    assert polygon.contains(on_edge).all()
    assert not polygon.contains(on_edge, strict=True).any()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_closest_boundary_points_are_the_nearest_points_of_each_edge(seed: int) -> None:
    polygon = random_convex(seed)
    points = np.random.default_rng(seed).uniform(-6, 6, size=(20, 2))
    closest = polygon.closest_boundary_points(points)
    assert closest.shape == (20, polygon.n_vertices, 2)
    for k, (start, end) in enumerate(polygon.edges):
        edge = shapely.LineString([start, end])
        expected = np.array(
            [
                shapely.line_interpolate_point(edge, edge.project(shapely.Point(p))).coords[0]
                for p in points
            ]
        )
        np.testing.assert_allclose(closest[:, k], expected, atol=1e-9)


def test_closest_point_on_a_degenerate_segment_is_its_point() -> None:
    np.testing.assert_array_equal(
        closest_points_on_segments([3.0, 4.0], [[[1.0, 1.0], [1.0, 1.0]]]), [[1.0, 1.0]]
    )


def test_padding_changes_no_area_or_centroid() -> None:
    triangle = ConvexPolygon([[0, 0], [3, 0], [0, 3]])
    verts, _ = pad_polygons([triangle, ConvexPolygon([[0, 0], [1, 0], [1, 1], [0.5, 2], [0, 1]])])
    area, centroid = polygon_area_centroid(verts)
    assert area[0] == triangle.area
    np.testing.assert_array_equal(centroid[0], triangle.centroid)
