"""Density-weighted centroids of convex cells for the Weibull antagonists (SPEC §4).

The density is radial about a centre c (the antagonist's region of interest, ROI):
``φ(r) = floor + F(−r)``, F the CDF of ``scipy.stats.weibull_min(shape, loc=−shift, scale)``,
that is ``φ(r) = floor + 1 − exp(−((shift − r)/scale)^shape)`` for ``r < shift``, else floor.

Method. The floor's share is the cell's area and centroid. The rest, ``φ̃ = φ − floor``, lives
in the disk of radius shift. Each cell is split into the signed triangles (c, v_k, v_k+1). With
the edge's line at distance h from c, a triangle holds its wedge's sector out to the distance R0
of the edge (integrated radially) and, beyond R0, a band: at radius r the wedge's angles outside
±arccos(h/r), integrated over s = arsinh(τ/h), τ the coordinate along the edge (r = h cosh s
stays smooth for edges passing close to c). Pieces end where a vertex's ray leaves the band and
at the rim; each gets a fixed Gauss–Legendre rule graded towards the rim (even where the piece
stops short of it), which absorbs the ``(shift − r)^shape`` singularity of φ̃ there. No part of
a triangle is the difference of larger ones. With the default 12 nodes per piece the error, for
cells of a few metres and either Weibull kind, is about 1e-11 m typically and below 3e-7 m with
the ROI anywhere (on a vertex, on an edge, far outside). All of it is batched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gamma, gammainc

from swarmguard.errors import ConfigurationError, GeometryError, InputError
from swarmguard.geometry.polygon import polygon_area_centroid

__all__ = ["WeibullDensity", "weighted_centroids"]

_Field = float | NDArray[np.float64]

#: Triangles (c, v_k, v_k+1) thinner than this fraction of their extent count as degenerate.
_DEGENERATE = 1e-12

#: The least mass, relative to the sum of the triangles' absolute masses, worth a centroid.
_CANCELLATION = 1e-9


@dataclass(frozen=True)
class WeibullDensity:
    """φ(q) = F(−‖q − centre‖) + floor, F the CDF of ``weibull_min(shape, loc=−shift, scale)``.

    Fields are floats, or arrays broadcastable to a batch ``(B,)`` of cells (one density each);
    arrays are stored read-only.

    Args:
        shape: Weibull shape (> 0).
        scale: Weibull scale in metres (> 0).
        shift: distance in metres beyond which φ = floor (> 0; the Weibull location is −shift).
        floor: constant added everywhere (>= 0).

    Raises:
        ConfigurationError: a field is not finite, or out of its range.

    Example:
        >>> density = WeibullDensity.from_reach(4.0)
        >>> density.shape, density.scale, round(density.shift, 12), density.floor
        (0.7, 1.0, 4.4, 0.1)
        >>> density([0.0, 5.0]).round(4).tolist()
        [1.0405, 0.1]
    """

    shape: _Field
    scale: _Field
    shift: _Field
    floor: _Field = 0.1

    def __post_init__(self) -> None:
        for name in ("shape", "scale", "shift", "floor"):
            try:
                value = np.array(getattr(self, name), dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ConfigurationError(f"WeibullDensity.{name}: expected numbers: {exc}") from exc
            in_range = np.all(value >= 0) if name == "floor" else np.all(value > 0)
            if not (np.all(np.isfinite(value)) and in_range):
                raise ConfigurationError(
                    f"WeibullDensity.{name}: expected finite values "
                    f"{'>= 0' if name == 'floor' else '> 0'}, got {getattr(self, name)!r}"
                )
            value.flags.writeable = False
            object.__setattr__(self, name, float(value) if value.ndim == 0 else value)

    @classmethod
    def from_reach(cls, reach: float = 4.0, aggressive: bool = False) -> WeibullDensity:
        """The antagonist's density for a reach d: shift 1.1·d; shape, scale 0.7, d/4 (Weibull)
        or 1.6, d/2 (aggressive Weibull); floor 0.1.

        Args:
            reach: d in metres (> 0): 4 m in simulation, 1.2 m in the hardware data.
            aggressive: the aggressive Weibull instead of the Weibull.

        Raises:
            ConfigurationError: reach not finite and > 0.

        Example:
            >>> WeibullDensity.from_reach(1.2, aggressive=True).scale
            0.6
        """
        if not (np.isfinite(reach) and reach > 0):
            raise ConfigurationError(f"reach: expected a finite distance > 0 m, got {reach!r}")
        if aggressive:
            return cls(shape=1.6, scale=reach / 2, shift=1.1 * reach)
        return cls(shape=0.7, scale=reach / 4, shift=1.1 * reach)

    def __call__(self, distances: ArrayLike) -> NDArray[np.float64]:
        """φ at distances r from the centre.

        Args:
            distances: (...,) float64, metres, >= 0; broadcast against the fields.

        Returns:
            (...,) float64: φ(r), dimensionless.

        Raises:
            InputError: a negative distance.

        Example:
            >>> WeibullDensity(shape=1.0, scale=1.0, shift=2.0, floor=0.0)([1.0, 3.0]).round(6)
            array([0.632121, 0.      ])
        """
        u = np.maximum(self.shift - _distances(distances), 0.0) / self.scale
        return self.floor - np.expm1(-(u**self.shape))

    def radial_moments(self, radii: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Radial moments G1(ρ) = ∫₀^ρ φ(r) r dr and G2(ρ) = ∫₀^ρ φ(r) r² dr, in closed form.

        With u = (shift − r)/scale, ∫ u^j exp(−u^shape) du is a regularised lower incomplete
        gamma function P((j + 1)/shape, u^shape) times Γ((j + 1)/shape)/shape.

        Args:
            radii: (...,) float64, metres, >= 0; broadcast against the fields.

        Returns:
            G1 (...,) float64 in m² and G2 (...,) float64 in m³.

        Raises:
            InputError: a negative radius.

        Example:
            >>> density = WeibullDensity(shape=1.0, scale=1.0, shift=1.0, floor=1.0)
            >>> g1, g2 = density.radial_moments(2.0)
            >>> round(float(g1), 6), round(float(g2), 6)  # 5/2 − 1/e, 2 + 2/e
            (2.132121, 2.735759)
        """
        rho = _distances(radii)
        k, scale, shift = self.shape, self.scale, self.shift
        upper = (shift / scale) ** k
        lower = (np.maximum(shift - rho, 0.0) / scale) ** k
        i0, i1, i2 = (
            gamma(j / k) / k * (gammainc(j / k, upper) - gammainc(j / k, lower)) for j in (1, 2, 3)
        )
        m = np.minimum(rho, shift)
        g1 = m**2 / 2 - scale * (shift * i0 - scale * i1)
        g2 = m**3 / 3 - scale * (shift**2 * i0 - 2 * shift * scale * i1 + scale**2 * i2)
        return self.floor * rho**2 / 2 + g1, self.floor * rho**3 / 3 + g2


def _distances(values: ArrayLike) -> NDArray[np.float64]:
    r = np.asarray(values, dtype=np.float64)
    if np.any(r < 0):
        raise InputError("distances from the density centre must be >= 0 m")
    return r


def weighted_centroids(
    cell_vertices: NDArray[np.float64],
    cell_counts: NDArray[np.int_],
    centres: NDArray[np.float64],
    density: WeibullDensity,
    nodes_per_piece: int = 12,
) -> NDArray[np.float64]:
    """Centroids of convex cells weighted by a Weibull density centred on each cell's ROI.

    Args:
        cell_vertices: (..., M, 2) float64, metres: counter-clockwise convex polygons; only the
            first ``cell_counts`` vertices of a cell are read (the rest is padding, any value).
        cell_counts: (...,) int in [0, M]: the number of valid vertices of each cell.
        centres: (..., 2) float64, metres: the density centre (ROI) of each cell.
        density: its fields broadcast against the batch shape (...,).
        nodes_per_piece: Gauss–Legendre nodes per piece of each edge's integrals (>= 2).

    Returns:
        (..., 2) float64, metres: the weighted centroids; NaN for cells with fewer than 3
        vertices, zero area or (with floor 0) next to no mass (the caller falls back).

    Raises:
        InputError: inconsistent shapes, counts out of range, NaN/inf in a centre or a valid
            vertex, nodes_per_piece < 2, or density fields that do not broadcast.
        GeometryError: a clockwise cell.

    Example:
        >>> square = np.array([[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]])
        >>> roi = np.array([[0.0, 0.0]])
        >>> weighted_centroids(square, np.array([4]), roi, WeibullDensity.from_reach()).round(4)
        array([[0.9849, 0.9849]])
    """
    verts, counts, centre, batch = _validated(cell_vertices, cell_counts, centres, nodes_per_piece)
    n_cells = counts.shape[0]
    shape, scale, shift, floor = _fields(density, batch)
    valid = np.arange(verts.shape[1]) < counts[:, None]
    verts = np.where(valid[..., None], verts, 0.0)
    area, plain = polygon_area_centroid(verts, counts)
    cell, k = np.nonzero(valid & (counts >= 3)[:, None])
    start = verts[cell, k] - centre[cell]
    stop = verts[cell, np.where(k + 1 < counts[cell], k + 1, 0)] - centre[cell]
    (x0, y0), (x1, y1) = start.T, stop.T
    cross = x0 * y1 - y0 * x1
    extent_sq = np.maximum(x0**2 + y0**2, x1**2 + y1**2)
    clockwise = np.bincount(cell, cross, n_cells) < -_DEGENERATE * np.bincount(
        cell, extent_sq, n_cells
    )
    if np.any(clockwise):
        raise GeometryError(
            f"cell_vertices: cells {np.flatnonzero(clockwise)[:5].tolist()} are clockwise; "
            "give counter-clockwise vertices"
        )
    live = cross**2 > _DEGENERATE**2 * ((x1 - x0) ** 2 + (y1 - y0) ** 2) * extent_sq
    cell = cell[live]
    edges = _Edges.of(start[live], stop[live])
    weibull = tuple(f if np.ndim(f) == 0 else f[cell] for f in (shape, scale, shift))
    sector = _sector(edges, *weibull, nodes_per_piece)
    band = _band(edges, *weibull, nodes_per_piece)
    mass, along_n, along_t = (edges.sign * (s + b) for s, b in zip(sector, band, strict=True))
    moment_x = along_n * edges.nx - along_t * edges.ny
    moment_y = along_n * edges.ny + along_t * edges.nx

    floor_mass = floor * area
    total = floor_mass + np.bincount(cell, mass, n_cells)
    # With c outside, the triangles' masses cancel; what is left must stand out of the rounding.
    magnitude = np.bincount(cell, np.abs(mass), n_cells)
    ok = (counts >= 3) & (area > 0) & (total > _CANCELLATION * magnitude)
    offset = floor_mass[:, None] * np.where(ok[:, None], plain - centre, 0.0)
    offset += np.stack([np.bincount(cell, m, n_cells) for m in (moment_x, moment_y)], axis=-1)
    result = centre + offset / np.where(ok, total, 1.0)[:, None]
    return np.where(ok[:, None], result, np.nan).reshape(*batch, 2)


def _validated(
    cell_vertices: NDArray[np.float64],
    cell_counts: NDArray[np.int_],
    centres: NDArray[np.float64],
    nodes_per_piece: int,
) -> tuple[NDArray[np.float64], NDArray[np.int_], NDArray[np.float64], tuple[int, ...]]:
    """The arguments flattened to (B, M, 2), (B,), (B, 2), and the batch shape."""
    verts = np.asarray(cell_vertices, dtype=np.float64)
    counts = np.asarray(cell_counts)
    centre = np.asarray(centres, dtype=np.float64)
    if verts.ndim < 2 or verts.shape[-1] != 2:
        raise InputError(f"cell_vertices: expected shape (..., M, 2), got {verts.shape}")
    batch, n_slots = verts.shape[:-2], verts.shape[-2]
    if counts.shape != batch or centre.shape != (*batch, 2):
        raise InputError(
            f"cell_counts, centres: expected shapes {batch} and {(*batch, 2)} to match "
            f"cell_vertices {verts.shape}, got {counts.shape} and {centre.shape}"
        )
    if not np.issubdtype(counts.dtype, np.integer) or np.any((counts < 0) | (counts > n_slots)):
        raise InputError(f"cell_counts: expected integers in [0, {n_slots}], got {counts!r}")
    if isinstance(nodes_per_piece, bool) or not (
        isinstance(nodes_per_piece, int | np.integer) and nodes_per_piece >= 2
    ):
        raise InputError(f"nodes_per_piece: expected an integer >= 2, got {nodes_per_piece!r}")
    verts, counts = verts.reshape(-1, n_slots, 2), counts.reshape(-1)
    centre = centre.reshape(-1, 2)
    valid = np.arange(n_slots) < counts[:, None]
    if not (np.all(np.isfinite(centre)) and np.all(np.isfinite(verts[valid]))):
        raise InputError("centres and the valid cell vertices must be finite")
    return verts, counts, centre, batch


def _fields(density: WeibullDensity, batch: tuple[int, ...]) -> list[_Field]:
    """shape, scale, shift, floor: floats if all are, else each (B,) over the flat batch."""
    values = (density.shape, density.scale, density.shift, density.floor)
    if all(np.ndim(v) == 0 for v in values):
        return list(values)
    try:
        return [np.broadcast_to(v, batch).reshape(-1) for v in np.broadcast_arrays(*values)]
    except ValueError as exc:
        raise InputError(f"density fields do not broadcast to the batch {batch}: {exc}") from exc


@dataclass(frozen=True)
class _Edges:
    """Edges seen from the density centre c, one entry (E,) each, metres and radians.

    (nx, ny) is the unit normal from c towards the edge's line, at distance h > 0; the tangent
    is the normal turned by +90°. The vertices' coordinates along it, in increasing order, are
    tau_lo < tau_hi, their distances r_lo, r_hi and polar angles from the normal psi_lo < psi_hi.
    sign is +1 (−1) where the triangle (c, start, stop) is counter-clockwise (clockwise).
    """

    nx: NDArray[np.float64]
    ny: NDArray[np.float64]
    h: NDArray[np.float64]
    tau_lo: NDArray[np.float64]
    tau_hi: NDArray[np.float64]
    r_lo: NDArray[np.float64]
    r_hi: NDArray[np.float64]
    psi_lo: NDArray[np.float64]
    psi_hi: NDArray[np.float64]
    sign: NDArray[np.float64]

    @classmethod
    def of(cls, start: NDArray[np.float64], stop: NDArray[np.float64]) -> _Edges:
        """The edges from start to stop, (E, 2) each relative to c, none degenerate."""
        (x0, y0), (x1, y1) = start.T, stop.T
        cross = x0 * y1 - y0 * x1
        length = np.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2)
        sign = np.sign(cross)
        # The edge direction turned by −90° (+90° for a clockwise triangle) points away from c.
        nx, ny = (y1 - y0) * (sign / length), (x0 - x1) * (sign / length)
        h = np.abs(cross) / length
        tau0, tau1 = nx * y0 - ny * x0, nx * y1 - ny * x1
        tau_lo, tau_hi = np.minimum(tau0, tau1), np.maximum(tau0, tau1)
        r_lo, r_hi = np.sqrt(h**2 + tau_lo**2), np.sqrt(h**2 + tau_hi**2)
        psi_lo, psi_hi = np.arctan(tau_lo / h), np.arctan(tau_hi / h)
        return cls(nx, ny, h, tau_lo, tau_hi, r_lo, r_hi, psi_lo, psi_hi, sign)


def _sector(
    edges: _Edges, shape: _Field, scale: _Field, shift: _Field, nodes: int
) -> tuple[NDArray[np.float64], ...]:
    """φ̃-mass and moment (along the normal, the tangent) of each triangle's wedge out to R0.

    R0, the distance from c to the edge (capped at shift), is h where the foot of the normal
    lies inside the edge, else the nearer vertex's distance; the sector holds ∫₀^R0 φ̃ r dr per
    radian and ∫₀^R0 φ̃ r² dr times the integral of the unit direction over the wedge.
    """
    gap = np.maximum(np.maximum(edges.tau_lo, -edges.tau_hi), 0.0)
    reach = np.minimum(np.sqrt(edges.h**2 + gap**2), shift)
    r, dm = _towards_rim(np.zeros_like(reach), reach, shift + 0 * reach, _column(shape), nodes)
    dm *= _excess_density(r, _column(shape), _column(scale), _column(shift))
    g1, g2 = np.einsum("ij,ij->i", dm, r), np.einsum("ij,ij,ij->i", dm, r, r)
    along_n = g2 * (edges.tau_hi / edges.r_hi - edges.tau_lo / edges.r_lo)
    along_t = g2 * (edges.h / edges.r_lo - edges.h / edges.r_hi)
    return (edges.psi_hi - edges.psi_lo) * g1, along_n, along_t


def _band(
    edges: _Edges, shape: _Field, scale: _Field, shift: _Field, nodes: int
) -> tuple[NDArray[np.float64], ...]:
    """φ̃-mass and moment (along the normal, the tangent) of the rest of each triangle.

    Beyond R0, with r² = h² + τ² (r dr = τ dτ), the triangle holds at radius r the angles of
    [ψ_lo, ψ_hi] outside [−A, A], A = arctan(τ/h): [ψ_lo, −A] while ψ_lo < −A and [A, ψ_hi] while
    A < ψ_hi. Pieces run between 0 (if the foot of the normal is inside the edge), the vertices'
    |τ| and the rim √(shift² − h²), over s = arsinh(τ/h): τ = h sinh s, r = h cosh s.
    """
    rim = np.sqrt(np.maximum(shift**2 - edges.h**2, 0.0))
    near = np.minimum(np.minimum(np.abs(edges.tau_lo), np.abs(edges.tau_hi)), rim)
    far = np.minimum(np.maximum(np.abs(edges.tau_lo), np.abs(edges.tau_hi)), rim)
    straddles = (edges.tau_lo < 0) & (edges.tau_hi > 0)
    bounds = np.stack([near * ~straddles, near, far], axis=-1)
    edge, piece = np.nonzero(bounds[:, 1:] > bounds[:, :-1])
    a, b, h = bounds[edge, piece], bounds[edge, piece + 1], edges.h[edge]
    s, ds = _towards_rim(
        np.arcsinh(a / h), np.arcsinh(b / h), np.arcsinh(rim[edge] / h), _column(shape, edge), nodes
    )
    tau = np.sinh(s)
    angle = np.arctan(tau)
    tau *= h[:, None]
    r = np.cosh(s, out=s)
    r *= h[:, None]
    dm = _excess_density(r, _column(shape, edge), _column(scale, edge), _column(shift, edge))
    dm *= ds
    dm *= tau
    dm *= r
    s_1, s_angle = np.einsum("ij->i", dm), np.einsum("ij,ij->i", dm, angle)
    s_r, s_tau = np.einsum("ij,ij->i", dm, r), np.einsum("ij,ij->i", dm, tau)
    # Which of the two angle intervals the piece holds, decided at its middle.
    middle = np.arctan(0.5 * (a + b) / h)
    lo, hi = edges.psi_lo[edge], edges.psi_hi[edge]
    first, second = (lo < -middle).astype(float), (hi > middle).astype(float)
    sin_lo, sin_hi = edges.tau_lo[edge] / edges.r_lo[edge], edges.tau_hi[edge] / edges.r_hi[edge]
    cos_lo, cos_hi = h / edges.r_lo[edge], h / edges.r_hi[edge]
    mass = (second * hi - first * lo) * s_1 - (first + second) * s_angle
    along_n = (second * sin_hi - first * sin_lo) * s_r - (first + second) * s_tau
    along_t = (first * cos_lo - second * cos_hi) * s_r + (second - first) * h * s_1
    return tuple(np.bincount(edge, v, edges.h.shape[0]) for v in (mass, along_n, along_t))


def _column(value: _Field, rows: NDArray[np.int_] | None = None) -> _Field:
    """A density field against (rows, nodes) arrays: the float itself, or a column."""
    if np.ndim(value) == 0:
        return value
    return (value if rows is None else value[rows])[:, None]


def _excess_density(r: NDArray[np.float64], shape: _Field, scale: _Field, shift: _Field) -> NDArray:
    """φ̃(r) = 1 − exp(−((shift − r)/scale)^shape) at quadrature nodes r < shift, fast: on one
    buffer, through exp and log (SIMD, unlike pow), to an absolute accuracy of 1e-16."""
    shapes = (np.shape(r), np.shape(shape), np.shape(scale), np.shape(shift))
    out = np.subtract(shift, r, out=np.empty(np.broadcast_shapes(*shapes)))
    np.maximum(out, np.finfo(np.float64).tiny, out=out)
    np.log(out, out=out)
    out -= np.log(scale)
    out *= shape
    np.exp(out, out=out)
    np.negative(out, out=out)
    np.exp(out, out=out)
    return np.subtract(1.0, out, out=out)


def _towards_rim(
    start: NDArray[np.float64],
    stop: NDArray[np.float64],
    rim: NDArray[np.float64],
    shape: _Field,
    nodes: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Quadrature nodes and weights (P, nodes) on [start, stop] (P,), graded towards rim >= stop.

    Gauss–Legendre in y on [0, y_stop], mapped through rim − (rim − start)(1 − y)^q: a rim
    singularity (rim − ·)^a becomes (1 − y)^(q(a+1)−1), smooth for the q chosen from the shape,
    and stays that smooth where the piece stops short of the rim.
    """
    x, w = np.polynomial.legendre.leggauss(nodes)
    x, w = (x + 1) / 2, w / 2
    power = np.where(np.asarray(shape) < 1, 3.0, np.where(np.asarray(shape) < 2, 2.0, 1.0))
    span = (rim - start)[:, None]
    y_stop = 1 - ((rim - stop)[:, None] / span) ** (1 / power)
    remaining = 1 - y_stop * x
    lifted = remaining ** (power - 1)
    return rim[:, None] - span * lifted * remaining, (power * span * y_stop) * lifted * w
