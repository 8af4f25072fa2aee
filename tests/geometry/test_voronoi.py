"""Bounded Voronoi cells: partition, ownership, agreement with shapely, degenerate swarms."""

from __future__ import annotations

from unittest import mock

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmguard.errors import InputError
from swarmguard.geometry import (
    ConvexPolygon,
    cell_centroids,
    cell_second_moments,
    convex_hull_polygon,
    coverage_cost,
    nearest_other_distances,
    nearest_site_owns,
    pad_polygons,
    voronoi,
    voronoi_cells,
)

SQUARE = ConvexPolygon([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])


@st.composite
def swarms(draw: st.DrawFn) -> tuple[ConvexPolygon, np.ndarray]:
    """A random convex polygon and 1-12 robots inside it, some possibly coincident."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    polygon = convex_hull_polygon(rng.uniform(-5, 5, size=(int(rng.integers(3, 9)), 2)))
    n_robots = draw(st.integers(1, 12))
    weights = rng.dirichlet(np.ones(polygon.n_vertices), size=n_robots)
    sites = weights @ polygon.vertices
    if draw(st.booleans()) and n_robots > 2:
        sites[1] = sites[0]
    if draw(st.booleans()) and n_robots > 3:
        sites[3] = 0.5 * (sites[0] + sites[2])  # three collinear robots
    return polygon, sites


@settings(max_examples=150, deadline=None)
@given(swarms())
def test_cells_partition_the_polygon_and_own_their_robot(swarm: tuple) -> None:
    polygon, sites = swarm
    cells = voronoi_cells(sites[None], polygon.vertices)
    assert cells.areas.sum() == pytest.approx(polygon.area, rel=1e-9)
    assert np.all(cells.areas >= 0)
    for robot, site in enumerate(sites):
        cell = shapely.Polygon(cells.polygon(0, robot))
        assert cell.distance(shapely.Point(site)) < 1e-9
    centroids = cell_centroids(cells, sites[None])
    assert np.all(np.isfinite(centroids))
    assert polygon.contains(centroids[0]).all()


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 20))
def test_cells_match_shapely(seed: int, n_robots: int) -> None:
    rng = np.random.default_rng(seed)
    polygon = convex_hull_polygon(rng.uniform(-10, 10, size=(8, 2)))
    sites = rng.dirichlet(np.ones(polygon.n_vertices), size=n_robots) @ polygon.vertices
    cells = voronoi_cells(sites[None], polygon.vertices)
    area = polygon.to_shapely()
    reference = shapely.voronoi_polygons(shapely.MultiPoint(sites), extend_to=area, ordered=True)
    for robot, region in enumerate(reference.geoms):
        expected = region.intersection(area)
        ours = shapely.Polygon(cells.polygon(0, robot))
        assert ours.area == pytest.approx(expected.area, rel=1e-9)
        assert ours.hausdorff_distance(expected) < 1e-9
        np.testing.assert_allclose(
            cell_centroids(cells, sites[None])[0, robot], expected.centroid.coords[0], atol=1e-9
        )


def test_one_robot_owns_the_whole_polygon() -> None:
    cells = voronoi_cells(np.array([[[1.0, 3.0]]]), SQUARE.vertices)
    assert cells.areas[0, 0] == pytest.approx(16.0)
    np.testing.assert_allclose(cell_centroids(cells, np.array([[[1.0, 3.0]]])), [[[2.0, 2.0]]])


def test_two_robots_split_along_their_bisector() -> None:
    sites = np.array([[[1.0, 2.0], [3.0, 2.0]]])
    centroids = cell_centroids(voronoi_cells(sites, SQUARE.vertices), sites)
    np.testing.assert_allclose(centroids, [[[1.0, 2.0], [3.0, 2.0]]])


def test_collinear_robots_get_strips() -> None:
    sites = np.array([[[0.5, 2.0], [1.5, 2.0], [2.5, 2.0], [3.5, 2.0]]])
    cells = voronoi_cells(sites, SQUARE.vertices)
    np.testing.assert_allclose(cells.areas, [[4.0, 4.0, 4.0, 4.0]])


def test_coincident_robots_split_their_cell_and_then_part() -> None:
    sites = np.array([[[2.0, 2.0], [2.0, 2.0], [2.0, 2.0]]])
    cells = voronoi_cells(sites, SQUARE.vertices)
    assert cells.areas.sum() == pytest.approx(16.0)
    assert np.all(cells.areas > 1.0)
    centroids = cell_centroids(cells, sites)
    assert len(np.unique(np.round(centroids[0], 9), axis=0)) == 3


def test_robot_far_outside_gets_an_empty_cell_and_keeps_its_position() -> None:
    sites = np.array([[[2.0, 2.0], [12.0, 2.0], [0.0, 7.0]]])
    cells = voronoi_cells(sites, SQUARE.vertices)
    assert cells.counts[0, 1] == 0
    assert cells.areas[0, 1] == 0.0
    np.testing.assert_array_equal(cell_centroids(cells, sites)[0, 1], [12.0, 2.0])
    assert cells.areas.sum() == pytest.approx(16.0)


def test_non_participating_robots_are_left_out_of_the_others_cells() -> None:
    sites = np.array([[[1.0, 2.0], [3.0, 2.0]]])
    cells = voronoi_cells(sites, SQUARE.vertices, participating=[[True, False]])
    assert cells.areas[0, 0] == pytest.approx(16.0)
    assert cells.areas[0, 1] == pytest.approx(8.0)  # it still sees the participating robot


def test_a_run_is_identical_whatever_batch_it_is_in() -> None:
    rng = np.random.default_rng(3)
    small = ConvexPolygon([[0, 0], [3, 0], [0, 3]])
    big = convex_hull_polygon(rng.uniform(0, 10, size=(30, 2)))
    verts, _ = pad_polygons([small, big])
    alone_sites = np.array([[[0.5, 0.5], [1.0, 1.5], [2.0, 0.5]]])
    batch_sites = np.zeros((2, 7, 2))
    batch_sites[0, :3] = alone_sites[0]
    batch_sites[1] = rng.uniform(2, 8, size=(7, 2))
    participating = np.ones((2, 7), dtype=bool)
    participating[0, 3:] = False
    alone = voronoi_cells(alone_sites, small.vertices)
    batched = voronoi_cells(batch_sites, verts, participating)
    np.testing.assert_array_equal(
        cell_centroids(alone, alone_sites)[0], cell_centroids(batched, batch_sites)[0, :3]
    )


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_relabelling_robots_relabels_their_cells(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sites = rng.uniform(0.1, 3.9, size=(1, 9, 2))
    order = rng.permutation(9)
    areas = voronoi_cells(sites, SQUARE.vertices).areas
    permuted = voronoi_cells(sites[:, order], SQUARE.vertices).areas
    np.testing.assert_allclose(permuted, areas[:, order], rtol=1e-12, atol=1e-12)


def test_nearest_site_owns_matches_the_cells() -> None:
    rng = np.random.default_rng(0)
    sites = rng.uniform(0, 4, size=(1, 6, 2))
    points = rng.uniform(0, 4, size=(1, 6, 2))
    cells = voronoi_cells(sites, SQUARE.vertices)
    owns = nearest_site_owns(points, sites)
    for robot in range(6):
        cell = shapely.Polygon(cells.polygon(0, robot))
        assert owns[0, robot] == cell.covers(shapely.Point(points[0, robot]))


def test_bad_sites_are_rejected() -> None:
    with pytest.raises(InputError, match="NaN"):
        voronoi_cells(np.array([[[np.nan, 1.0]]]), SQUARE.vertices)
    with pytest.raises(InputError, match="shape"):
        voronoi_cells(np.zeros((3, 2)), SQUARE.vertices)
    with pytest.raises(InputError, match="participating"):
        voronoi_cells(np.zeros((1, 2, 2)), SQUARE.vertices, participating=[True])


@settings(max_examples=25, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(voronoi.ALL_PAIRS_ROBOTS + 1, 400),
    st.sampled_from(["spread", "clustered", "coincident", "strip"]),
)
def test_large_swarms_clip_by_their_neighbours_and_get_the_same_cells(
    seed: int, n_robots: int, layout: str
) -> None:
    rng = np.random.default_rng(seed)
    polygon = convex_hull_polygon(rng.uniform(-30, 30, size=(8, 2)))
    weights = rng.dirichlet(np.ones(polygon.n_vertices), size=n_robots)
    sites = weights @ polygon.vertices
    if layout == "clustered":  # a start: every robot in one small patch, huge hull cells
        sites = sites[0] + 0.02 * (sites - sites.mean(axis=0))
    elif layout == "coincident":
        sites[1::3] = sites[::3][: len(sites[1::3])]
    elif layout == "strip":  # nearly collinear
        sites[:, 1] = sites[0, 1] + 1e-3 * rng.standard_normal(n_robots)
    participating = rng.random((1, n_robots)) > 0.1
    near = voronoi_cells(sites[None], polygon.vertices, participating)
    with mock.patch.object(voronoi, "ALL_PAIRS_ROBOTS", 10**9):
        every = voronoi_cells(sites[None], polygon.vertices, participating)
    assert near.vertices.shape[2] < every.vertices.shape[2]
    assert np.array_equal(near.counts > 0, every.counts > 0)  # counts may differ by repeats
    np.testing.assert_allclose(near.areas, every.areas, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(near.centroids, every.centroids, rtol=1e-9, atol=1e-9)
    assert near.areas[participating].sum() == pytest.approx(polygon.area, rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(swarms())
def test_a_lloyd_step_never_raises_the_coverage_cost(swarm: tuple) -> None:
    polygon, sites = swarm
    cells = voronoi_cells(sites[None], polygon.vertices)
    moments = cell_second_moments(cells, sites[None])
    assert np.all(moments >= -1e-12)
    before = coverage_cost(sites[None], polygon.vertices)
    after = coverage_cost(cell_centroids(cells, sites[None]), polygon.vertices)
    assert after[0] <= before[0] * (1 + 1e-9) + 1e-12
    assert before[0] == pytest.approx(moments.sum(), rel=1e-12)


def test_coverage_cost_of_a_square_and_of_the_robots_that_cover() -> None:
    side = 4.0
    assert coverage_cost([[[2.0, 2.0]]], SQUARE.vertices)[0] == pytest.approx(side**4 / 6)
    two = np.array([[[1.0, 2.0], [3.0, 2.0]]])
    assert coverage_cost(two, SQUARE.vertices)[0] == pytest.approx(2 * (8 / 12) * (4 + 16))
    alone = coverage_cost(two, SQUARE.vertices, [[True, False]])[0]
    assert alone == pytest.approx(16 / 12 * 32 + 16 * 1.0)  # 1 m off centre: + area · 1²


def _distinct(sites: np.ndarray) -> bool:
    return len(np.unique(sites.round(9), axis=0)) == len(sites)


@settings(max_examples=100, deadline=None)
@given(swarms(), st.integers(0, 2**32 - 1))
def test_power_cells_hold_the_points_of_least_power_distance(swarm: tuple, seed: int) -> None:
    polygon, sites = swarm
    if not _distinct(sites):
        return
    rng = np.random.default_rng(seed)
    weights = rng.uniform(-2.0, 2.0, size=len(sites))
    cells = voronoi_cells(sites[None], polygon.vertices, weights=weights[None])
    assert cells.areas.sum() == pytest.approx(polygon.area, rel=1e-9)
    probes = rng.dirichlet(np.ones(polygon.n_vertices), size=40) @ polygon.vertices
    power = np.sum((probes[:, None] - sites[None]) ** 2, axis=-1) - weights[None]
    nearest = np.argmin(power, axis=1)
    for probe, owner, row in zip(probes, nearest, power, strict=True):
        if len(row) > 1 and np.sort(row)[1] - row[owner] < 1e-6:
            continue  # on a boundary
        assert shapely.Polygon(cells.polygon(0, owner)).buffer(1e-9).contains(shapely.Point(probe))


@settings(max_examples=60, deadline=None)
@given(swarms(), st.floats(-3.0, 3.0))
def test_equal_power_weights_give_the_voronoi_cells(swarm: tuple, weight: float) -> None:
    polygon, sites = swarm
    plain = voronoi_cells(sites[None], polygon.vertices)
    constant = np.full((1, len(sites)), weight)
    weighted = voronoi_cells(sites[None], polygon.vertices, weights=constant)
    assert np.allclose(weighted.areas, plain.areas, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(swarms(), st.floats(0.01, 3.0))
def test_a_robot_of_lower_weight_cedes_ground_to_every_other(swarm: tuple, drop: float) -> None:
    polygon, sites = swarm
    if not _distinct(sites):
        return
    lowered = np.zeros((1, len(sites)))
    lowered[0, 0] = -drop
    plain = voronoi_cells(sites[None], polygon.vertices).areas[0]
    weighted = voronoi_cells(sites[None], polygon.vertices, weights=lowered).areas[0]
    assert weighted[0] <= plain[0] + 1e-12
    assert np.all(weighted[1:] >= plain[1:] - 1e-12)


def test_power_weights_are_checked_and_taken_by_large_swarms_too() -> None:
    rng = np.random.default_rng(5)
    sites = rng.uniform(0.1, 3.9, size=(1, 80, 2))
    weights = np.zeros((1, 80))
    same = voronoi_cells(sites, SQUARE.vertices, weights=weights)
    assert np.allclose(same.areas, voronoi_cells(sites, SQUARE.vertices).areas, atol=1e-12)
    weights[0, 7] = -0.05
    assert voronoi_cells(sites, SQUARE.vertices, weights=weights).areas[0, 7] < same.areas[0, 7]
    with pytest.raises(InputError, match="weights must have shape"):
        voronoi_cells(sites, SQUARE.vertices, weights=np.zeros(80))
    with pytest.raises(InputError, match="finite weight"):
        voronoi_cells(sites, SQUARE.vertices, weights=np.full((1, 80), np.nan))


@pytest.mark.parametrize("seed", range(6))
def test_large_swarms_find_their_nearest_neighbours_by_tree_to_the_bit(seed: int) -> None:
    """Beyond NEAREST_BY_TREE_ROBOTS robots the k-d tree gives every pairwise minimum exactly,
    coincident robots, ties and absent robots included."""
    rng = np.random.default_rng(seed)
    runs, robots = 2, voronoi.NEAREST_BY_TREE_ROBOTS + 40
    positions = np.round(rng.uniform(0.0, 6.0, (runs, robots, 2)), 1)  # ties and coincidences
    positions[:, :10] = positions[:, 10:20]
    present = rng.random((runs, robots)) < 0.7
    present[1] = False
    present[1, 3] = True  # one robot alone: inf for it, its distance for the others
    others = present[:, None, :] & ~np.eye(robots, dtype=bool)
    gaps = np.linalg.norm(positions[:, :, None] - positions[:, None], axis=-1)
    pairwise = np.min(np.where(others, gaps, np.inf), axis=-1)
    np.testing.assert_array_equal(nearest_other_distances(positions, present), pairwise)
