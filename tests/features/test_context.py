"""Context encodings: rigid-motion and permutation laws, counts, masking, scale and shuffling."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import linear_sum_assignment

from swarmguard.errors import InputError
from swarmguard.features import (
    A_MAX,
    KIND_EDGE_POINT,
    KIND_ROBOT,
    KIND_TARGET,
    KIND_VERTEX,
    MAX_DISTANCE_M,
    MIN_DISTANCE_M,
    ContextSet,
    baseline_context,
    concatenate_contexts,
    distance_scale,
    lloyd_context,
    lloyd_targets,
    paper_context,
    relative_context,
)
from swarmguard.geometry import ConvexPolygon, closest_points_on_segments, pad_polygons

Scene = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
SQUARE = np.array([[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]])


@st.composite
def polygons(draw: st.DrawFn) -> ConvexPolygon:
    """A convex polygon of 3..8 vertices on a circle, at least half a sector apart."""
    V = draw(st.integers(3, 8))
    jitter = np.array(draw(st.lists(st.floats(0, 0.5), min_size=V, max_size=V)))
    angles = 2 * np.pi * (np.arange(V) + jitter) / V + draw(st.floats(0, 2 * np.pi))
    radius = draw(st.floats(1, 8))
    centre = np.array(draw(st.tuples(st.floats(0, 10), st.floats(0, 10))))
    return ConvexPolygon(centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1))


@st.composite
def scenes(draw: st.DrawFn, max_robots: int = 6) -> Scene:
    """S scenes of N robots on a 1 cm grid (separations are 0 or >= 1 cm), some absent."""
    S, N = draw(st.integers(1, 3)), draw(st.integers(1, max_robots))
    vertices, counts = pad_polygons([draw(polygons()) for _ in range(S)])
    grid = draw(arrays(np.int64, (S, N, 2), elements=st.integers(-300, 1300)))
    present = draw(arrays(np.bool_, (S, N)))
    return grid * 0.01, present, vertices, counts


def border_distances_exceed(scene: Scene, least: float) -> bool:
    """Whether every robot is farther than ``least`` from every vertex and edge."""
    context = relative_context(*scene, include=np.ones_like(scene[1]))
    border = context.kinds >= KIND_VERTEX
    return bool(np.all(np.hypot(*np.moveaxis(context.rows[border], -1, 0)) > least))


def assert_same_multisets(a: ContextSet, b: ContextSet, atol: float) -> None:
    """Each sample of ``a`` has the same rows as in ``b`` up to order (and ``atol``)."""
    assert a.mask.shape[0] == b.mask.shape[0]
    np.testing.assert_array_equal(a.mask.sum(axis=1), b.mask.sum(axis=1))
    for rows_a, mask_a, rows_b, mask_b in zip(a.rows, a.mask, b.rows, b.mask, strict=True):
        x, y = rows_a[mask_a].astype(float), rows_b[mask_b].astype(float)
        cost = np.abs(x[:, None] - y[None]).max(axis=-1, initial=0.0)
        matched = linear_sum_assignment(cost)
        assert cost[matched].max(initial=0.0) <= atol


def rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return points @ np.array([[c, s], [-s, c]])


# --- laws ---------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(scenes(), st.floats(-500, 500), st.floats(-500, 500))
def test_rows_are_invariant_under_translation(scene: Scene, dx: float, dy: float) -> None:
    assume(border_distances_exceed(scene, 1e-3))
    positions, present, vertices, counts = scene
    shift = np.array([dx, dy])
    moved = paper_context(positions + shift, present, vertices + shift, counts)
    original = paper_context(*scene)
    np.testing.assert_array_equal(moved.mask, original.mask)
    np.testing.assert_array_equal(moved.kinds, original.kinds)
    np.testing.assert_allclose(moved.rows, original.rows, rtol=0, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(scenes(), st.floats(0, 2 * np.pi))
def test_directions_rotate_with_the_scene(scene: Scene, angle: float) -> None:
    assume(border_distances_exceed(scene, 1e-3))
    positions, present, vertices, counts = scene
    turned = paper_context(rotate(positions, angle), present, rotate(vertices, angle), counts)
    expected = paper_context(*scene)
    rows = expected.rows.astype(float)
    rows[..., :2] = rotate(rows[..., :2], angle)
    expected = ContextSet(rows=rows, mask=expected.mask, kinds=expected.kinds)
    assert_same_multisets(turned, expected, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(scenes(), st.randoms(use_true_random=False))
def test_permuting_robots_permutes_samples(scene: Scene, random: object) -> None:
    positions, present, vertices, counts = scene
    permutation = np.arange(positions.shape[1])
    random.shuffle(permutation)  # type: ignore[attr-defined]
    permuted = paper_context(positions[:, permutation], present[:, permutation], vertices, counts)
    original = paper_context(*scene)
    sample_of = np.full(present.shape, -1)
    sample_of[present] = np.arange(present.sum())  # the original sample of each (scene, robot)
    order = sample_of[:, permutation][present[:, permutation]]
    reordered = ContextSet(original.rows[order], original.mask[order], original.kinds[order])
    assert_same_multisets(permuted, reordered, atol=0.0)


@settings(max_examples=40, deadline=None)
@given(scenes(), st.data())
def test_each_sample_sees_the_other_present_robots_and_the_polygon(
    scene: Scene, data: st.DataObject
) -> None:
    positions, present, vertices, counts = scene
    include = data.draw(arrays(np.bool_, present.shape))  # absent robots may be encoded too
    context = relative_context(*scene, include=include)
    scene_of, robot_of = np.nonzero(include)
    assert len(context) == include.sum()
    for d, kinds, mask, s, i in zip(
        context.rows, context.kinds, context.mask, scene_of, robot_of, strict=True
    ):
        others = present[s] & (np.arange(present.shape[1]) != i)
        assert mask.tolist() == sorted(mask.tolist(), reverse=True)  # real rows first
        assert np.sum(kinds == KIND_ROBOT) == others.sum()
        assert np.sum(kinds == KIND_VERTEX) == np.sum(kinds == KIND_EDGE_POINT) == counts[s]
        assert np.array_equal(kinds != 0, mask) and not d[~mask].any()
        np.testing.assert_array_equal(
            d[kinds == KIND_ROBOT], positions[s, others] - positions[s, i]
        )
        np.testing.assert_allclose(
            d[kinds == KIND_VERTEX], vertices[s, : counts[s]] - positions[s, i], atol=1e-12
        )
    rows = present[scene_of].sum(axis=1) - present[scene_of, robot_of] + 2 * counts[scene_of]
    assert context.rows.shape[1] == rows.max(initial=0)


@settings(max_examples=40, deadline=None)
@given(scenes())
def test_edge_points_are_the_closest_points_of_each_edge(scene: Scene) -> None:
    positions, present, vertices, counts = scene
    context = relative_context(*scene)
    for b, (s, i) in enumerate(zip(*np.nonzero(present), strict=True)):
        polygon = ConvexPolygon(vertices[s, : counts[s]])
        expected = closest_points_on_segments(positions[s, i], polygon.edges)
        edge_points = context.rows[b][context.kinds[b] == KIND_EDGE_POINT] + positions[s, i]
        np.testing.assert_allclose(edge_points, expected, rtol=0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(scenes())
def test_paper_rows_encode_the_relative_positions(scene: Scene) -> None:
    relative, paper = relative_context(*scene), paper_context(*scene)
    np.testing.assert_array_equal(paper.mask, relative.mask)
    np.testing.assert_array_equal(paper.kinds, relative.kinds)
    assert paper.rows.dtype == np.float32 and np.all(np.isfinite(paper.rows))
    d = relative.rows[relative.mask]
    distance = np.hypot(d[:, 0], d[:, 1])
    rows = paper.rows[paper.mask].astype(float)
    moved = distance > 0
    np.testing.assert_allclose(rows[moved, :2], d[moved] / distance[moved, None], atol=1e-6)
    assert not rows[~moved, :2].any()
    np.testing.assert_allclose(rows[:, 2], distance_scale(distance), atol=1e-6)
    kinds = relative.kinds[relative.mask]
    np.testing.assert_array_equal(rows[:, 3], kinds != KIND_ROBOT)
    np.testing.assert_array_equal(rows[:, 4], kinds == KIND_ROBOT)
    assert not paper.rows[~paper.mask].any()


@settings(max_examples=40, deadline=None)
@given(scenes())
def test_baseline_sets_are_relative_positions_over_the_extent(scene: Scene) -> None:
    _, present, vertices, counts = scene
    robots, corners = baseline_context(*scene)
    relative = relative_context(*scene)
    real = np.arange(vertices.shape[1]) < counts[:, None]
    low = np.where(real[..., None], vertices, np.inf).min(axis=1)
    high = np.where(real[..., None], vertices, -np.inf).max(axis=1)
    extent = (high - low).max(axis=-1)[np.nonzero(present)[0]]
    for part, kind in ((robots, KIND_ROBOT), (corners, KIND_VERTEX)):
        assert part.rows.dtype == np.float32 and np.all(part.kinds[part.mask] == kind)
        for b in range(len(part)):
            expected = relative.rows[b][relative.kinds[b] == kind] / extent[b]
            np.testing.assert_allclose(part.rows[b][part.mask[b]], expected, atol=1e-6)


@given(st.lists(st.floats(0, 1e4), min_size=1, max_size=50))
def test_distance_scale_is_a_clipped_monotone_map_onto_0_1(distances: list[float]) -> None:
    ordered = np.sort(distances)
    s = distance_scale(ordered)
    assert np.all((s >= 0) & (s <= 1)) and np.all(np.diff(s) >= 0)
    assert np.all(s[ordered <= MIN_DISTANCE_M] == 0)
    assert np.all(s[ordered >= MAX_DISTANCE_M] == 1)


def test_distance_scale_end_points() -> None:
    assert distance_scale([0.0, MIN_DISTANCE_M, MAX_DISTANCE_M, 1e9]).tolist() == [0, 0, 1, 1]
    assert math.isclose(MAX_DISTANCE_M, math.sqrt(2) * 2 * math.sqrt(500))
    mid = math.sqrt(MIN_DISTANCE_M * MAX_DISTANCE_M)  # halfway on the log scale
    assert math.isclose(float(distance_scale(mid)), 0.5)


# --- shuffling ----------------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(scenes(), st.integers(0, 2**32 - 1))
def test_shuffling_keeps_each_multiset_and_padding_at_the_end(scene: Scene, seed: int) -> None:
    plain = paper_context(*scene)
    shuffled = paper_context(*scene, rng=np.random.default_rng(seed))
    np.testing.assert_array_equal(shuffled.mask, plain.mask)  # padding stays at the end
    assert_same_multisets(shuffled, plain, atol=0.0)
    for b in range(len(plain)):  # the kinds travel with their rows
        robot_rows = shuffled.rows[b][shuffled.kinds[b] == KIND_ROBOT]
        assert np.all(robot_rows[:, 4] == 1)
    again = paper_context(*scene, rng=np.random.default_rng(seed))
    np.testing.assert_array_equal(again.rows, shuffled.rows)
    np.testing.assert_array_equal(again.kinds, shuffled.kinds)


def test_shuffling_changes_the_order_and_each_sample_independently() -> None:
    positions = np.random.default_rng(0).uniform(0, 4, size=(1, 8, 2))
    present = np.ones((1, 8), dtype=bool)
    plain = paper_context(positions, present, SQUARE, [4])
    shuffled = paper_context(positions, present, SQUARE, [4], rng=np.random.default_rng(1))
    assert not np.array_equal(shuffled.kinds, plain.kinds)
    assert len({tuple(kinds) for kinds in shuffled.kinds}) > 1


# --- edge cases and errors ----------------------------------------------------------------------


def test_zero_distances_give_zero_directions_not_nan() -> None:
    positions = np.array([[[0.0, 2.0], [0.0, 2.0], [2.0, 2.0]]])  # on an edge, and coincident
    context = paper_context(positions, np.ones((1, 3), dtype=bool), SQUARE, [4])
    assert np.all(np.isfinite(context.rows))
    first = context.rows[0]
    assert first[0].tolist() == [0, 0, 0, 0, 1]  # robot 1, coincident
    assert first[1, :3].tolist() == [1, 0, pytest.approx(distance_scale(2.0))]
    edge_points = first[context.kinds[0] == KIND_EDGE_POINT]
    assert edge_points[3].tolist() == [0, 0, 0, 1, 0]  # its own edge (0, 4) -> (0, 0)


def test_there_is_no_cap_on_the_swarm_size() -> None:
    N = 30
    positions = np.stack([np.linspace(0.5, 3.5, N), np.full(N, 2.0)], axis=-1)[None]
    context = paper_context(positions, np.ones((1, N), dtype=bool), SQUARE, [4])
    assert context.rows.shape == (N, N - 1 + 8, 5) and context.mask.all()


def test_absent_robots_may_hold_nan() -> None:
    positions = np.array([[[1.0, 1.0], [np.nan, np.nan]]])
    context = paper_context(positions, np.array([[True, False]]), SQUARE, [4])
    assert context.rows.shape == (1, 8, 5) and np.all(np.isfinite(context.rows))


def test_concatenation_pads_to_the_largest_set() -> None:
    small = paper_context([[[1.0, 1.0]]], [[True]], SQUARE, [4])
    large = paper_context([[[1.0, 1.0], [2.0, 2.0]]], [[True, True]], SQUARE, [4])
    both = concatenate_contexts([small, large])
    assert both.rows.shape == (3, 9, 5) and both.mask.sum(axis=1).tolist() == [8, 9, 9]
    assert not both.rows[0, 8].any() and both.kinds[0, 8] == 0
    with pytest.raises(InputError, match="at least one"):
        concatenate_contexts([])
    with pytest.raises(InputError, match="differ"):
        concatenate_contexts([small, baseline_context([[[1.0, 1.0]]], [[True]], SQUARE, [4])[1]])


def test_no_scene_gives_an_empty_batch() -> None:
    context = paper_context(np.zeros((0, 3, 2)), np.zeros((0, 3), bool), np.zeros((0, 4, 2)), [])
    assert context.rows.shape == (0, 0, 5)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"positions": np.zeros((1, 2))}, "positions: expected shape"),
        ({"positions": np.array([[[np.nan, 1.0], [2.0, 2.0]]])}, "robot 0 of scene 0"),
        ({"present": np.ones((1, 2), dtype=int)}, "present: expected"),
        ({"include": np.ones((1, 3), dtype=bool)}, "include: expected"),
        ({"polygon_vertices": SQUARE[:, :, 0]}, "polygon_vertices: expected"),
        ({"polygon_counts": [5]}, "polygon_counts: expected values in 3..4"),
        ({"polygon_counts": [4.0]}, "polygon_counts: expected"),
        ({"polygon_vertices": SQUARE * np.nan}, "NaN or inf"),
        ({"polygon_vertices": SQUARE[:, [0, 1, 2, 0]]}, "repeats its first vertex"),
        ({"rng": 3}, "rng: expected a numpy.random.Generator"),
    ],
)
def test_bad_inputs_are_refused(change: dict, message: str) -> None:
    arguments = {
        "positions": np.array([[[1.0, 1.0], [2.0, 2.0]]]),
        "present": np.ones((1, 2), dtype=bool),
        "polygon_vertices": SQUARE,
        "polygon_counts": [4],
    } | change
    with pytest.raises(InputError, match=message):
        paper_context(**arguments)


# --- the Lloyd target ---------------------------------------------------------------------------


def shapely_cell(sites: np.ndarray, robot: int, polygon: np.ndarray) -> shapely.Polygon:
    """The robot's Voronoi cell clipped to the polygon, by intersecting half-planes in shapely."""
    cell = shapely.Polygon(polygon)
    for other, site in enumerate(sites):
        if other == robot:
            continue
        normal = (site - sites[robot]) / np.linalg.norm(site - sites[robot])
        tangent, middle, far = np.array([-normal[1], normal[0]]), (site + sites[robot]) / 2, 1e4
        half = [middle + far * tangent, middle - far * tangent]
        half += [half[1] - far * normal, half[0] - far * normal]
        cell = cell.intersection(shapely.Polygon(half))
    return cell


@settings(max_examples=40, deadline=None)
@given(scene=scenes())
def test_lloyd_targets_are_the_centroids_of_the_clipped_voronoi_cells(scene: Scene) -> None:
    positions, present, vertices, counts = scene
    for s in range(len(counts)):  # coincident robots are split by a rule shapely cannot know
        sites = positions[s][present[s]]
        assume(len(np.unique(sites, axis=0)) == len(sites))
    include = np.ones_like(present)
    targets = lloyd_targets(positions, present, vertices, counts, include=include)
    sample = 0
    for s in range(len(counts)):
        polygon = vertices[s, : counts[s]]
        for robot in range(present.shape[1]):
            others = present[s] & (np.arange(present.shape[1]) != robot)
            sites = np.concatenate([positions[s, robot][None], positions[s][others]])
            if len(np.unique(sites, axis=0)) < len(sites):  # an absent robot on a present one
                sample += 1
                continue
            cell = shapely_cell(sites, 0, polygon)
            expected = (
                np.array(cell.centroid.coords[0]) - positions[s, robot]
                if cell.area > 1e-12
                else np.zeros(2)
            )
            np.testing.assert_allclose(targets[sample], expected, atol=1e-7)
            sample += 1


def test_lloyd_targets_do_not_depend_on_the_polygons_orientation() -> None:
    positions, present = np.array([[[1.0, 0.5], [3.0, 2.5], [0.5, 3.0]]]), np.ones((1, 3), bool)
    clockwise = SQUARE[:, ::-1]
    np.testing.assert_allclose(
        lloyd_targets(positions, present, clockwise, [4]),
        lloyd_targets(positions, present, SQUARE, [4]),
        atol=1e-12,
    )


@settings(max_examples=20, deadline=None)
@given(scene=scenes(), seed=st.integers(0, 2**31 - 1))
def test_the_lloyd_context_is_the_paper_context_and_one_target_row(scene: Scene, seed: int) -> None:
    lloyd = lloyd_context(*scene)
    paper = paper_context(*scene)
    targets = lloyd_targets(*scene)
    count = paper.mask.sum(axis=1)
    np.testing.assert_array_equal(lloyd.mask.sum(axis=1), count + 1)
    K = paper.rows.shape[1]
    np.testing.assert_array_equal(lloyd.rows[:, :K][paper.mask, :5], paper.rows[paper.mask])
    assert not lloyd.rows[:, :K][paper.mask, 5:].any()
    target = lloyd.rows[np.arange(len(count)), count]
    assert (lloyd.kinds[np.arange(len(count)), count] == KIND_TARGET).all()
    np.testing.assert_allclose(target[:, 5:], np.clip(targets / A_MAX, -2, 2), atol=1e-6)
    np.testing.assert_allclose(target[:, 2], distance_scale(np.hypot(*targets.T)), atol=1e-6)
    shuffled = lloyd_context(*scene, rng=np.random.default_rng(seed))
    assert_same_multisets(shuffled, lloyd, atol=0.0)
    np.testing.assert_array_equal(np.sort(shuffled.kinds, axis=1), np.sort(lloyd.kinds, axis=1))


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_robots=st.integers(1, 30),
    neighbours=st.integers(1, 12),
    encode=st.sampled_from([relative_context, paper_context, lloyd_context]),
)
def test_a_context_of_the_nearest_robots_is_the_full_context_without_the_others(
    seed: int, n_robots: int, neighbours: int, encode: object
) -> None:
    rng = np.random.default_rng(seed)
    positions = rng.uniform(0.0, 4.0, (2, n_robots, 2))
    present = rng.random((2, n_robots)) > 0.2
    include = present | (rng.random((2, n_robots)) > 0.7)
    scene = (positions, present, np.repeat(SQUARE, 2, axis=0), [4, 4])
    near = encode(*scene, include=include, neighbours=neighbours)
    full = encode(*scene, include=include)
    scene_index, robot = np.nonzero(include)
    for sample in range(len(full)):
        others = np.flatnonzero(present[scene_index[sample]])
        others = others[others != robot[sample]]
        gaps = np.linalg.norm(
            positions[scene_index[sample], others] - positions[scene_index[sample], robot[sample]],
            axis=1,
        )
        kept = np.isin(others, others[np.argsort(gaps, kind="stable")[:neighbours]])
        robots_full = full.kinds[sample] == KIND_ROBOT
        keep = full.mask[sample].copy()
        keep[np.flatnonzero(robots_full)[~kept]] = False
        count = int(near.mask[sample].sum())
        assert count == keep.sum()
        np.testing.assert_array_equal(near.rows[sample, :count], full.rows[sample][keep])
        np.testing.assert_array_equal(near.kinds[sample, :count], full.kinds[sample][keep])
    if n_robots - 1 <= neighbours:  # nobody to leave out: the same arrays
        np.testing.assert_array_equal(near.rows, full.rows)
        np.testing.assert_array_equal(near.mask, full.mask)
    with pytest.raises(InputError, match="neighbours"):
        encode(*scene, neighbours=0)
