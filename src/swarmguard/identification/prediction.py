"""The one-step prediction: where each robot's next broadcast should land, from the broadcasts.

Each step, every robot that takes part starts at its broadcast position with the wheels' state
carried on from the previous step's prediction, plans the Lloyd target of SPEC §2 from the
broadcast positions (the cells of the robots taking part, power-weighted where the swarm weighs
them) and drives one step with the simulator's dynamics (SPEC §3). The one-step residual of
SPEC §11 is the recorded position minus this prediction. :class:`OneStepPredictor` holds that
carried state for R swarms of N robots, so the same code measures whole recorded runs
(:func:`~swarmguard.identification.residuals_from_arrays`) and can follow a live swarm step by
step.
"""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.batched import put_rows, take_rows
from swarmguard.dynamics import limit_speed
from swarmguard.errors import InputError
from swarmguard.geometry import cell_centroids, points_in_polygons, voronoi_cells
from swarmguard.simulation.config import SimulationConfig

__all__ = ["OneStepPredictor"]


class OneStepPredictor:
    """The simulator's one-step prediction of R swarms of up to N robots, state carried on.

    Args:
        config: the timing, speed limit and dynamics that predict (HERA for real runs).
        positions: (R, N, 2) float64, metres: where the robots start, their wheels at rest
            (padding may hold any finite value).

    Raises:
        InputError: positions of another shape, or not finite.

    Example:
        >>> from swarmguard.simulation import SimulationConfig
        >>> square = np.array([[[0.0, 0], [4, 0], [4, 4], [0, 4]]])
        >>> start = np.array([[[1.0, 1.0], [3.0, 3.0]]])
        >>> predictor = OneStepPredictor(SimulationConfig(), start)
        >>> first = predictor.predict(start, np.ones((1, 2), bool), square, np.array([4]))
        >>> bool(np.all(np.abs(first - start) > 0.05))  # both drive towards their centroids
        True
    """

    def __init__(self, config: SimulationConfig, positions: ArrayLike) -> None:
        start = np.asarray(positions, dtype=np.float64)
        if start.ndim != 3 or start.shape[-1] != 2 or not np.all(np.isfinite(start)):
            raise InputError(f"positions: expected finite (R, N, 2) metres, got {start.shape}")
        self.config = config
        self.model = config.dynamics_model()
        self.state = self.model.initial_state(start)

    @property
    def shape(self) -> tuple[int, int]:
        """(R, N): swarms and robots per swarm."""
        return self.model.positions(self.state).shape[:2]

    def robot_state(self, run: int, robot: int) -> dict[str, list[float] | float]:
        """One robot's carried state (its wheels, controllers and pose), JSON-able: what
        :meth:`set_robot_state` takes back."""
        return {
            field.name: getattr(self.state, field.name)[run, robot].tolist()
            for field in fields(self.state)
        }

    def set_robot_state(self, run: int, robot: int, values: dict[str, list[float] | float]) -> None:
        """Give one robot the state :meth:`robot_state` returned (of this dynamics model).

        Raises:
            InputError: fields this model's state does not have, or values of other shapes.
        """
        names = {field.name for field in fields(self.state)}
        if set(values) != names:
            raise InputError(
                f"values: expected the state fields {sorted(names)}, got {sorted(values)}"
            )
        for name, value in values.items():
            target = getattr(self.state, name)
            given = np.asarray(value, dtype=np.float64)
            if given.shape != target.shape[2:]:
                raise InputError(
                    f"values[{name!r}]: expected shape {target.shape[2:]}, got {given.shape}"
                )
            target[run, robot] = given

    def add_robots(self, positions: ArrayLike) -> None:
        """Append K robots to every swarm, at rest at ``positions``: (R, K, 2) float64, metres."""
        added = np.asarray(positions, dtype=np.float64)
        if added.ndim != 3 or added.shape[0] != self.shape[0] or added.shape[-1] != 2:
            raise InputError(
                f"positions: expected ({self.shape[0]}, K, 2) metres, got {added.shape}"
            )
        fresh = self.model.initial_state(added)
        self.state = replace(
            self.state,
            **{
                field.name: np.concatenate(
                    [getattr(self.state, field.name), getattr(fresh, field.name)], axis=1
                )
                for field in fields(self.state)
            },
        )

    def predict(
        self,
        positions: ArrayLike,
        present: ArrayLike,
        vertices: ArrayLike,
        counts: ArrayLike,
        *,
        runs: NDArray[np.int64] | None = None,
        participating: ArrayLike | None = None,
        weights: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Drive one step from the broadcasts and return where each robot is predicted to be.

        Args:
            positions: (S, N, 2) float64, metres: the broadcasts of the S swarms that move.
            present: (S, N) bool: the robots that drive this step (the others keep their
                state).
            vertices: (S, V, 2) float64, metres, the swarms' convex polygons, padded as
                :func:`~swarmguard.geometry.pad_polygons` pads them; counts: (S,) their sizes.
            runs: (S,) which of the R swarms move, ascending; None: all of them (S = R).
            participating: (S, N) bool: the robots in the tessellation (None: the present
                ones); a robot the countermeasure left out still drives, to the cell it would
                have among the others, as a normal robot does.
            weights: (S, N) float64, square metres: the tessellation's power weights (None:
                Voronoi cells).

        Returns:
            (S, N, 2) float64, metres: the predicted next positions; NaN where not present.
        """
        runs = np.arange(self.shape[0]) if runs is None else np.asarray(runs, dtype=np.int64)
        here = np.asarray(positions, dtype=np.float64)
        taking_part = np.asarray(present, dtype=bool)
        in_tessellation = taking_part if participating is None else np.asarray(participating, bool)
        polygons = np.asarray(vertices, dtype=np.float64)
        sizes = np.asarray(counts)
        cells = voronoi_cells(here, polygons, in_tessellation, weights)
        targets = cell_centroids(cells, here)
        moving = np.zeros(self.shape, dtype=bool)
        moving[runs] = taking_part
        robot_run = np.nonzero(taking_part)[0]
        robot_state = take_rows(self.state, moving)
        self.model.positions(robot_state)[:] = here[taking_part]
        robot_targets = targets[taking_part]
        speed_limit = self.config.max_speed_per_axis
        for _ in range(self.config.control_intervals_per_step):
            now = self.model.positions(robot_state)
            inside = points_in_polygons(
                now[:, None], polygons[robot_run], sizes[robot_run], strict=True
            )[:, 0]
            commands = np.where(inside[:, None], robot_targets - now, 0.0)
            robot_state = self.model.advance(
                robot_state,
                limit_speed(commands, np.full(len(now), speed_limit)),
                self.config.control_interval,
            )
        put_rows(self.state, moving, robot_state)
        predicted = np.full(here.shape, np.nan)
        predicted[taking_part] = self.model.positions(robot_state)
        return predicted
