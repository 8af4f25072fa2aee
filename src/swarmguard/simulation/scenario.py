"""One run's set-up: the polygon, start positions, each robot's behaviour, ROI and faults.

A :class:`Scenario` is explicit (so a published run can be replayed) and every random choice in
it comes from its seed: :meth:`Scenario.sample` draws the start positions in one random
Delaunay triangle of the polygon (SPEC §2) and each antagonist's ROI.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.behaviours import Behaviour, Normal
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.geometry import ConvexPolygon
from swarmguard.simulation.realism import Realism, RobotVariation

__all__ = ["Scenario", "random_polygon", "sample_start_positions"]


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything that differs between runs.

    Args:
        polygon: the deployment area.
        start_positions: (N, 2) float64, metres, inside the polygon.
        behaviours: N behaviours, one per robot.
        rois: (N, 2) float64, metres: each robot's region of interest (NaN for none).
        lagging_wheels: (N,) int: each robot's lagging wheel 0-3 (a fault), or -1 for none.
        variation: how each robot differs from the model (realism); none if None.
        seed: the seed the random parts were drawn from (recorded with the run), or None.

    Raises:
        InputError: inconsistent lengths, NaN start positions, a robot outside the polygon,
            an antagonist without a ROI.
    """

    polygon: ConvexPolygon
    start_positions: NDArray[np.float64]
    behaviours: tuple[Behaviour, ...]
    rois: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    lagging_wheels: NDArray[np.int64] = field(default=None)  # type: ignore[assignment]
    seed: int | None = None
    variation: RobotVariation = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        starts = np.array(self.start_positions, dtype=np.float64)
        n_robots = len(starts)
        if starts.ndim != 2 or starts.shape[1] != 2 or n_robots == 0:
            raise InputError(f"start_positions must have shape (N >= 1, 2), got {starts.shape}")
        if not np.all(np.isfinite(starts)):
            raise InputError("start_positions contain NaN or inf")
        outside = np.flatnonzero(~self.polygon.contains(starts))
        if len(outside):
            raise InputError(
                f"start_positions: robot {int(outside[0])} at {starts[outside[0]].tolist()} "
                "lies outside the polygon"
            )
        behaviours = tuple(self.behaviours)
        if len(behaviours) != n_robots:
            raise InputError(
                f"behaviours: expected one per robot ({n_robots}), got {len(behaviours)}"
            )
        for index, behaviour in enumerate(behaviours):
            if not isinstance(behaviour, Behaviour):
                raise InputError(f"behaviours[{index}] is {behaviour!r}, not a Behaviour")
        rois = np.full((n_robots, 2), np.nan) if self.rois is None else np.array(self.rois, float)
        if rois.shape != (n_robots, 2):
            raise InputError(f"rois must have shape ({n_robots}, 2), got {rois.shape}")
        for index, behaviour in enumerate(behaviours):
            if behaviour.is_antagonist and not np.all(np.isfinite(rois[index])):
                raise InputError(
                    f"rois[{index}]: the {behaviour.name} robot needs a finite ROI; "
                    "give one or use Scenario.sample"
                )
        wheels = (
            np.full(n_robots, -1, dtype=np.int64)
            if self.lagging_wheels is None
            else np.array(self.lagging_wheels, dtype=np.int64)
        )
        if wheels.shape != (n_robots,) or np.any((wheels < -1) | (wheels > 3)):
            raise InputError(f"lagging_wheels must be {n_robots} values in -1..3, got {wheels}")
        variation = RobotVariation.none(n_robots) if self.variation is None else self.variation
        if len(variation.gain_scales) != n_robots:
            raise InputError(
                f"variation: expected {n_robots} robots, got {len(variation.gain_scales)}"
            )
        for name, value in (
            ("variation", variation),
            ("start_positions", starts),
            ("behaviours", behaviours),
            ("rois", rois),
            ("lagging_wheels", wheels),
        ):
            object.__setattr__(self, name, value)

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return len(self.behaviours)

    def replace_behaviours(self, behaviours: Mapping[int, Behaviour]) -> Scenario:
        """The same run with some robots' behaviours replaced (each keeps its start, ROI,
        faults and differences, and the seed).

        Raises:
            InputError: a robot index out of range.

        Example:
            >>> square = ConvexPolygon([[0, 0], [4, 0], [4, 4], [0, 4]])
            >>> from swarmguard.behaviours import Weibull
            >>> scenario = Scenario.sample(square, [Weibull(), Normal(), Normal()], seed=7)
            >>> [b.name for b in scenario.replace_behaviours({0: Normal()}).behaviours]
            ['normal', 'normal', 'normal']
        """
        wrong = [robot for robot in behaviours if not 0 <= robot < self.n_robots]
        if wrong:
            raise InputError(f"behaviours: robots {wrong} are not in 0..{self.n_robots - 1}")
        replaced = tuple(behaviours.get(i, b) for i, b in enumerate(self.behaviours))
        return dataclasses.replace(self, behaviours=replaced)

    def without(self, robots: ArrayLike) -> Scenario:
        """The same run with the given robots removed (the others keep their starts, ROIs,
        faults and differences, and the seed).

        Raises:
            InputError: a robot index out of range, or every robot removed.

        Example:
            >>> square = ConvexPolygon([[0, 0], [4, 0], [4, 4], [0, 4]])
            >>> scenario = Scenario.sample(square, 3, seed=7)
            >>> honest = scenario.without([1])
            >>> honest.n_robots, np.array_equal(honest.rois[1], scenario.rois[2], equal_nan=True)
            (2, True)
        """
        removed = np.asarray(robots, dtype=np.int64).reshape(-1)
        if np.any((removed < 0) | (removed >= self.n_robots)):
            raise InputError(f"robots: expected indices in 0..{self.n_robots - 1}, got {removed}")
        keep = np.setdiff1d(np.arange(self.n_robots), removed)
        if len(keep) == 0:
            raise InputError("robots: a scenario needs at least one robot left")
        variation = RobotVariation(
            *(getattr(self.variation, f.name)[keep] for f in dataclasses.fields(RobotVariation))
        )
        return Scenario(
            self.polygon,
            self.start_positions[keep],
            tuple(self.behaviours[i] for i in keep),
            self.rois[keep],
            self.lagging_wheels[keep],
            self.seed,
            variation,
        )

    @classmethod
    def sample(
        cls,
        polygon: ConvexPolygon,
        behaviours: Sequence[Behaviour] | int,
        seed: int,
        start_positions: ArrayLike | None = None,
        realism: Realism | None = None,
    ) -> Scenario:
        """A scenario whose random parts are drawn from ``seed``.

        Args:
            polygon: the deployment area.
            behaviours: one behaviour per robot, or a number of normal robots.
            seed: the run's seed; the same seed gives the same scenario.
            start_positions: (N, 2) metres; drawn in one random Delaunay triangle if None.
            realism: draws how each robot differs from the model; all alike if None.

        Example:
            >>> from swarmguard.behaviours import BruteForce
            >>> square = ConvexPolygon([[0, 0], [4, 0], [4, 4], [0, 4]])
            >>> scenario = Scenario.sample(square, [Normal(), Normal(), BruteForce()], seed=7)
            >>> scenario.n_robots, bool(np.isfinite(scenario.rois[2]).all())
            (3, True)
        """
        if isinstance(behaviours, int | np.integer):
            behaviours = [Normal()] * int(behaviours)
        behaviours = tuple(behaviours)
        rng = np.random.default_rng(seed)
        starts = (
            sample_start_positions(rng, polygon, len(behaviours))
            if start_positions is None
            else np.asarray(start_positions, dtype=np.float64)
        )
        rois = np.stack(
            [b.sample_roi(rng, polygon, s) for b, s in zip(behaviours, starts, strict=True)]
        )
        wheels = np.array([b.sample_lagging_wheel(rng) for b in behaviours], dtype=np.int64)
        variation = (
            RobotVariation.sample(rng, len(behaviours), realism)
            if realism is not None and realism.varies_robots
            else None
        )
        return cls(polygon, starts, behaviours, rois, wheels, seed, variation)


def sample_start_positions(
    rng: np.random.Generator, polygon: ConvexPolygon, n_robots: int
) -> NDArray[np.float64]:
    """(N, 2) float64, metres: all robots uniform in ONE random Delaunay triangle of the polygon.

    Example:
        >>> square = ConvexPolygon([[0, 0], [4, 0], [4, 4], [0, 4]])
        >>> sample_start_positions(np.random.default_rng(0), square, 5).shape
        (5, 2)
    """
    if n_robots < 1:
        raise ConfigurationError(f"n_robots: expected >= 1, got {n_robots}")
    triangles = polygon.delaunay_triangles()
    a, b, c = triangles[rng.integers(len(triangles))]
    u, v = rng.uniform(size=(2, n_robots))
    flip = u + v > 1.0
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    return a + u[:, None] * (b - a) + v[:, None] * (c - a)


def random_polygon(
    rng: np.random.Generator,
    n_robots: int,
    n_vertices: tuple[int, int] = (3, 8),
    area_per_robot: tuple[float, float] = (3.0, 25.0),
    aspect_ratio: tuple[float, float] = (0.2, 5.0),
    arena: tuple[float, float] | None = None,
    max_rounds: int = 1_000,
) -> ConvexPolygon:
    """A random convex deployment area drawn as the published simulations drew theirs (SPEC §2).

    k (uniform in ``n_vertices``) points uniform in a square of side 2·sqrt(N·max area per
    robot), or in the ``arena`` (x, y extent in metres, e.g. the lab's 4.5 m × 3.5 m), redrawn
    until they are all vertices of their convex hull, its area per robot lies in
    ``area_per_robot`` and its x/y extent ratio in ``aspect_ratio``. Candidates are drawn and
    tested in batches.

    Example:
        >>> polygon = random_polygon(np.random.default_rng(1), n_robots=10)
        >>> 30 <= polygon.area <= 250, 3 <= polygon.n_vertices <= 8
        (True, True)
    """
    low, high = n_vertices
    if not 3 <= low <= high:
        raise ConfigurationError(f"n_vertices: expected 3 <= low <= high, got {n_vertices}")
    k = int(rng.integers(low, high + 1))
    box = (
        np.full(2, 2.0 * np.sqrt(n_robots * area_per_robot[1]))
        if arena is None
        else np.asarray(arena, dtype=np.float64)
    )
    for _ in range(max_rounds):
        points = rng.uniform(size=(_CANDIDATES, k, 2)) * box
        ordered, convex = _convex_position(points)
        closed = np.roll(ordered, -1, axis=1)
        area = 0.5 * np.sum(
            ordered[..., 0] * closed[..., 1] - ordered[..., 1] * closed[..., 0], axis=1
        )
        extent = np.ptp(points, axis=1)
        ratio = extent[:, 0] / np.where(extent[:, 1] > 0, extent[:, 1], np.inf)
        accepted = (
            convex
            & (area > n_robots * area_per_robot[0])
            & (area < n_robots * area_per_robot[1])
            & (ratio >= aspect_ratio[0])
            & (ratio <= aspect_ratio[1])
        )
        if accepted.any():
            return ConvexPolygon(ordered[np.argmax(accepted)])
    raise ConfigurationError(
        f"no polygon met the bounds in {max_rounds * _CANDIDATES} draws; widen them"
    )


#: Candidate polygons drawn and tested at once by :func:`random_polygon`.
_CANDIDATES = 256


def _convex_position(
    points: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Sort each candidate's points by angle about their mean; they are in convex position
    exactly when every turn of that cycle is strictly to the left. Shapes: (B, k, 2) in,
    (B, k, 2) sorted and (B,) bool out."""
    centred = points - points.mean(axis=1, keepdims=True)
    order = np.argsort(np.arctan2(centred[..., 1], centred[..., 0]), axis=1)
    ordered = np.take_along_axis(points, order[..., None], axis=1)
    edge = np.roll(ordered, -1, axis=1) - ordered
    turn = (
        edge[..., 0] * np.roll(edge, -1, axis=1)[..., 1]
        - edge[..., 1] * np.roll(edge, -1, axis=1)[..., 0]
    )
    extent = np.max(np.ptp(points, axis=1), axis=1)
    return ordered, np.all(turn > 1e-9 * extent[:, None] ** 2, axis=1)
