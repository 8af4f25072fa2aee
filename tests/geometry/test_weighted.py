"""Weibull-weighted centroids against independent references, and their invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.spatial import ConvexHull, QhullError
from scipy.stats import weibull_min

from swarmguard.errors import ConfigurationError, GeometryError, InputError
from swarmguard.geometry.polygon import polygon_area_centroid
from swarmguard.geometry.weighted import WeibullDensity, weighted_centroids

TRIANGLE = np.array([[0.0, 0.0], [2.6, 0.4], [0.9, 2.2]])
PENTAGON = 0.8 * np.array([[0.0, 0.0], [2.5, -0.5], [3.5, 1.5], [2.0, 3.2], [-0.5, 2.0]])
KINDS = [(reach, aggressive) for reach in (4.0, 1.2) for aggressive in (False, True)]


def centroid(polygon: np.ndarray, roi: np.ndarray, density: WeibullDensity, **kw) -> np.ndarray:
    return weighted_centroids(polygon[None], np.array([len(polygon)]), roi[None], density, **kw)[0]


def grid_reference(
    polygon: np.ndarray, roi: np.ndarray, densities: list[WeibullDensity], step: float = 1e-3
) -> np.ndarray:
    """Midpoint rule over the grid cells whose centres lie in the polygon, (len(densities), 2).

    Containment is exact: each grid row keeps the columns inside the polygon's x-interval there.
    """
    low, high = polygon.min(axis=0), polygon.max(axis=0)
    rows = low[1] + step * (np.arange(int(np.ceil((high[1] - low[1]) / step))) + 0.5)
    start, stop = polygon, np.roll(polygon, -1, axis=0)
    dy = stop[:, 1] - start[:, 1]
    fraction = (rows[:, None] - start[:, 1]) / np.where(dy != 0, dy, 1.0)
    crossing = (dy != 0) & (fraction >= 0) & (fraction <= 1)
    x = start[:, 0] + fraction * (stop[:, 0] - start[:, 0])
    first = np.ceil((np.where(crossing, x, np.inf).min(axis=1) - low[0]) / step - 0.5)
    last = np.floor((np.where(crossing, x, -np.inf).max(axis=1) - low[0]) / step - 0.5)
    sums = np.zeros((len(densities), 3))
    for chunk in np.array_split(np.arange(len(rows)), max(1, len(rows) // 300)):
        length = np.maximum(last[chunk] - first[chunk] + 1, 0).astype(int)
        row = np.repeat(chunk, length)
        column = (
            np.repeat(first[chunk], length)
            + np.arange(length.sum())
            - np.repeat(np.cumsum(length) - length, length)
        )
        px = low[0] + step * (column + 0.5) - roi[0]
        py = rows[row] - roi[1]
        r = np.sqrt(px**2 + py**2)
        plain = np.array([len(r), px.sum(), py.sum()])
        for i, density in enumerate(densities):
            near = r < density.shift  # elsewhere φ = floor
            excess = density(r[near]) - density.floor
            sums[i] += density.floor * plain + [excess.sum(), excess @ px[near], excess @ py[near]]
    return roi + sums[:, 1:] / sums[:, :1]


def quad_reference(polygon: np.ndarray, roi: np.ndarray, density: WeibullDensity) -> np.ndarray:
    """Nested adaptive quadrature in polar coordinates about the ROI, fan triangle by triangle."""
    mass, moment = 0.0, np.zeros(2)
    for p, q in zip(polygon - roi, np.roll(polygon, -1, axis=0) - roi, strict=True):
        edge = q - p
        outward = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)
        if abs(p @ outward) > 1e-12:
            triangle_mass, triangle_moment = fan_triangle(p, q, outward, density)
            mass, moment = mass + triangle_mass, moment + triangle_moment
    return roi + moment / mass


def fan_triangle(
    p: np.ndarray, q: np.ndarray, outward: np.ndarray, density: WeibullDensity
) -> tuple[float, np.ndarray]:
    """Signed mass and moment of the triangle (0, p, q): ψ from the normal, r up to h / cos ψ."""
    h, shift = abs(p @ outward), density.shift
    normal = outward * np.sign(p @ outward)
    tangent = np.array([-normal[1], normal[0]])
    a, b = np.arctan2(p @ tangent, h), np.arctan2(q @ tangent, h)
    kinks = [] if h >= shift else [np.arccos(h / shift), -np.arccos(h / shift)]
    points = [k for k in kinks if min(a, b) < k < max(a, b)] or None

    def phi(r: float) -> float:
        u = max(shift - r, 0.0) / density.scale
        return density.floor - math.expm1(-(u**density.shape))

    def radial(psi: float, power: int) -> float:
        rho = h / np.cos(psi)
        inner = quad(lambda r: phi(r) * r**power, 0, min(rho, shift), epsabs=0, epsrel=1e-12)[0]
        return inner + density.floor * max(rho ** (power + 1) - shift ** (power + 1), 0) / (
            power + 1
        )

    def along(f) -> float:
        span = (min(a, b), max(a, b))
        return np.sign(b - a) * quad(f, *span, points=points, epsabs=1e-14, epsrel=1e-12)[0]

    mass = along(lambda psi: radial(psi, 1))
    along_normal = along(lambda psi: np.cos(psi) * radial(psi, 2))
    along_tangent = along(lambda psi: np.sin(psi) * radial(psi, 2))
    return mass, along_normal * normal + along_tangent * tangent


@pytest.mark.parametrize("polygon", [TRIANGLE, PENTAGON], ids=["triangle", "pentagon"])
@pytest.mark.parametrize(
    "roi", [[1.2, 0.9], [3.2, -0.6], [5.5, 4.5]], ids=["inside", "outside", "3m-away"]
)
def test_agrees_with_a_millimetre_grid(polygon: np.ndarray, roi: list[float]) -> None:
    roi = np.array(roi)
    densities = [WeibullDensity.from_reach(reach, aggressive) for reach, aggressive in KINDS]
    expected = grid_reference(polygon, roi, densities)
    got = np.array([centroid(polygon, roi, density) for density in densities])
    assert np.max(np.linalg.norm(got - expected, axis=-1)) < 1e-4  # well inside 1 mm


@pytest.mark.parametrize(
    ("polygon", "roi", "kind"),
    [
        (TRIANGLE, [1.2, 0.9], KINDS[0]),
        (TRIANGLE, [1.3, 0.2 + 1e-3], KINDS[1]),
        (PENTAGON, [3.2, -0.6], KINDS[2]),
        (PENTAGON, [5.5, 4.5], KINDS[1]),
    ],
    ids=["inside", "1mm-from-an-edge", "outside", "3m-away"],
)
def test_agrees_with_adaptive_quadrature(
    polygon: np.ndarray, roi: list[float], kind: tuple[float, bool]
) -> None:
    density = WeibullDensity.from_reach(*kind)
    expected = quad_reference(polygon, np.array(roi), density)
    assert np.linalg.norm(centroid(polygon, np.array(roi), density) - expected) < 2e-8
    assert (
        np.linalg.norm(centroid(polygon, np.array(roi), density, nodes_per_piece=24) - expected)
        < 1e-10
    )


@pytest.mark.parametrize("kind", KINDS)
def test_radial_moments_match_quadrature(kind: tuple[float, bool]) -> None:
    density = WeibullDensity.from_reach(*kind)
    radii = density.shift * np.array([0.0, 0.01, 0.3, 0.9, 0.999, 1.0, 1.5, 3.0])
    g1, g2 = density.radial_moments(radii)
    for rho, m1, m2 in zip(radii, g1, g2, strict=True):
        points = [density.shift] if rho > density.shift else None
        for power, value in ((1, m1), (2, m2)):
            expected = quad(lambda r, p=power: float(density(r)) * r**p, 0, rho, points=points)[0]
            assert value == pytest.approx(expected, rel=1e-10, abs=1e-13)


@pytest.mark.parametrize(
    ("reach", "aggressive", "expected"),
    [(4.0, False, (0.7, 1.0, 4.4)), (4.0, True, (1.6, 2.0, 4.4)), (1.2, False, (0.7, 0.3, 1.32))],
)
def test_from_reach_follows_the_spec(reach: float, aggressive: bool, expected: tuple) -> None:
    density = WeibullDensity.from_reach(reach, aggressive)
    fields = (density.shape, density.scale, density.shift, density.floor)
    assert fields == pytest.approx((*expected, 0.1), rel=1e-15)


@pytest.mark.parametrize("kind", KINDS)
def test_density_is_the_shifted_weibull_cdf(kind: tuple[float, bool]) -> None:
    density = WeibullDensity.from_reach(*kind)
    r = np.linspace(0, 2 * density.shift, 41)
    cdf = weibull_min.cdf(-r, density.shape, loc=-density.shift, scale=density.scale)
    np.testing.assert_allclose(density(r), cdf + 0.1, rtol=1e-13, atol=1e-15)


@st.composite
def convex_cells(draw: st.DrawFn) -> np.ndarray:
    points = np.array(draw(st.lists(st.tuples(*[st.floats(-3, 3)] * 2), min_size=3, max_size=9)))
    try:
        hull = ConvexHull(points)
    except QhullError:
        hull = None
    if hull is None or hull.volume < 0.05:
        return np.array([[0.0, 0.0], [2.0, 0.0], [0.5, 1.5]])
    return points[hull.vertices]


ROIS = st.tuples(st.floats(-6, 6), st.floats(-6, 6)).map(np.array)


@settings(max_examples=60, deadline=None)
@given(convex_cells(), ROIS, st.sampled_from(KINDS))
def test_lies_inside_the_cell(polygon: np.ndarray, roi: np.ndarray, kind: tuple) -> None:
    weighted = centroid(polygon, roi, WeibullDensity.from_reach(*kind))
    edges = np.roll(polygon, -1, axis=0) - polygon
    offsets = weighted - polygon
    inward = edges[:, 0] * offsets[:, 1] - edges[:, 1] * offsets[:, 0]
    assert np.all(inward / np.linalg.norm(edges, axis=-1) > -1e-9)


@settings(max_examples=60, deadline=None)
@given(convex_cells(), st.floats(-8, 8), st.sampled_from(KINDS))
def test_moves_towards_the_roi(polygon: np.ndarray, offset: float, kind: tuple) -> None:
    """Mirrored about x = 0, every horizontal slice is centred on the axis, so with the ROI level
    with the plain centroid the weighted one lies between the two along x."""
    mirrored = np.concatenate([polygon, polygon * [-1, 1]])
    cell = mirrored[ConvexHull(mirrored).vertices]
    _, plain = polygon_area_centroid(cell)
    roi = plain + np.array([offset, 0.0])
    weighted = centroid(cell, roi, WeibullDensity.from_reach(*kind))
    assert np.dot(weighted - plain, roi - plain) >= -1e-12
    assert np.dot(weighted - roi, plain - roi) >= -1e-12


def test_need_not_move_towards_an_roi_near_the_plain_centroid() -> None:
    """Without symmetry the far, down-weighted parts of a cell can pull the other way."""
    cell = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 1.0]])
    _, plain = polygon_area_centroid(cell)
    roi = plain + np.array([0.05, 0.0])
    weighted = centroid(cell, roi, WeibullDensity.from_reach(1.2))
    assert np.dot(weighted - plain, roi - plain) < 0


@pytest.mark.parametrize(
    "density",
    [WeibullDensity(0.7, 1.0, 4.4, floor=1e12), WeibullDensity(0.7, 1.0, 1e-9)],
    ids=["huge-floor", "tiny-shift"],
)
def test_a_constant_density_gives_the_plain_centroid(density: WeibullDensity) -> None:
    _, plain = polygon_area_centroid(PENTAGON)
    np.testing.assert_allclose(centroid(PENTAGON, np.array([1.0, 1.0]), density), plain, atol=1e-9)


def test_is_equivariant_under_rigid_motions() -> None:
    density = WeibullDensity.from_reach(1.2)
    roi = np.array([0.8, 1.1])
    angle = 0.7
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    move = np.array([120.0, -45.0])
    expected = centroid(PENTAGON, roi, density) @ rotation.T + move
    got = centroid(PENTAGON @ rotation.T + move, roi @ rotation.T + move, density)
    np.testing.assert_allclose(got, expected, atol=1e-9)


def test_padding_is_ignored() -> None:
    density = WeibullDensity.from_reach()
    cells = np.stack([np.pad(TRIANGLE, ((0, 2), (0, 0))), PENTAGON])
    counts, rois = np.array([3, 5]), np.array([[1.0, 0.5], [1.0, 1.0]])
    padded = np.concatenate([cells, np.full((2, 4, 2), np.nan)], axis=1)
    padded[0, 3:5] = [[np.inf, -np.inf], [1e300, 7.0]]
    expected = weighted_centroids(cells, counts, rois, density)
    np.testing.assert_array_equal(weighted_centroids(padded, counts, rois, density), expected)
    np.testing.assert_array_equal(centroid(TRIANGLE, rois[0], density), expected[0])


def test_degenerate_cells_are_nan() -> None:
    cells = np.zeros((4, 3, 2))
    cells[3] = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]  # collinear: zero area
    got = weighted_centroids(
        cells, np.array([0, 1, 2, 3]), np.zeros((4, 2)), WeibullDensity(1, 1, 1)
    )
    assert np.all(np.isnan(got))


def test_zero_mass_is_nan() -> None:
    far = np.array([10.0, 10.0])
    assert np.all(np.isnan(centroid(TRIANGLE, far, WeibullDensity(0.7, 1.0, 4.4, floor=0.0))))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(
    "roi",
    [PENTAGON[2], 0.5 * (PENTAGON[1] + PENTAGON[2]), 2.5 * PENTAGON[4] - 1.5 * PENTAGON[3]],
    ids=["vertex", "edge", "edge-line"],
)
def test_rois_on_the_boundary_are_regular(roi: list[float], kind: tuple[float, bool]) -> None:
    density = WeibullDensity.from_reach(*kind)
    roi = np.asarray(roi, dtype=float)
    got = centroid(PENTAGON, roi, density)  # RuntimeWarnings are errors in this test suite
    assert np.all(np.isfinite(got))
    nearby = centroid(PENTAGON, roi + np.array([1e-7, 2e-7]), density)
    np.testing.assert_allclose(got, nearby, atol=1e-6)


def test_batches_any_leading_shape_and_per_cell_densities() -> None:
    cells = np.stack([np.pad(TRIANGLE, ((0, 2), (0, 0)), mode="edge"), PENTAGON] * 3)
    counts, rois = np.array([3, 5] * 3), np.array([[1.0, 0.5], [4.0, 1.0]] * 3)
    shapes, scales = np.array([0.7, 1.6] * 3), np.array([1.0, 2.0] * 3)
    density = WeibullDensity(shape=shapes, scale=scales, shift=4.4)
    flat = weighted_centroids(cells, counts, rois, density)
    for i in range(6):
        single = WeibullDensity(shapes[i], scales[i], 4.4)
        np.testing.assert_allclose(
            flat[i], centroid(cells[i, : counts[i]], rois[i], single), atol=1e-13
        )
    grid = WeibullDensity(shape=shapes.reshape(2, 3), scale=scales.reshape(2, 3), shift=4.4)
    nested = weighted_centroids(
        cells.reshape(2, 3, 5, 2), counts.reshape(2, 3), rois.reshape(2, 3, 2), grid
    )
    np.testing.assert_allclose(nested.reshape(6, 2), flat, atol=1e-13)


@pytest.mark.parametrize(
    ("fields", "name"),
    [((0.0, 1.0, 1.0), "shape"), ((1.0, -1.0, 1.0), "scale"), ((1.0, 1.0, np.inf), "shift")],
)
def test_density_validation_names_the_field(fields: tuple[float, ...], name: str) -> None:
    with pytest.raises(ConfigurationError, match=f"WeibullDensity.{name}"):
        WeibullDensity(*fields)
    with pytest.raises(ConfigurationError, match="floor"):
        WeibullDensity(1.0, 1.0, 1.0, floor=-0.1)
    with pytest.raises(ConfigurationError, match="reach"):
        WeibullDensity.from_reach(0.0)


def test_argument_validation() -> None:
    density, cell = WeibullDensity.from_reach(), TRIANGLE[None]
    with pytest.raises(InputError, match="cell_counts"):
        weighted_centroids(cell, np.array([4]), np.zeros((1, 2)), density)
    with pytest.raises(InputError, match="centres"):
        weighted_centroids(cell, np.array([3]), np.zeros((2, 2)), density)
    with pytest.raises(InputError, match="finite"):
        weighted_centroids(cell, np.array([3]), np.full((1, 2), np.nan), density)
    with pytest.raises(InputError, match="nodes_per_piece"):
        weighted_centroids(cell, np.array([3]), np.zeros((1, 2)), density, nodes_per_piece=1)
    with pytest.raises(GeometryError, match="clockwise"):
        weighted_centroids(cell[:, ::-1], np.array([3]), np.zeros((1, 2)), density)
    with pytest.raises(InputError, match=">= 0"):
        density(-1.0)
