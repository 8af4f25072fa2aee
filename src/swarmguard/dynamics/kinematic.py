"""The kinematic robot: its position follows the (already limited) velocity command exactly.

A fast stand-in for :mod:`swarmguard.dynamics.hera` (SPEC §3) with no inertia, no wheels and
no controller, hence no wheel faults and no gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.dynamics.limits import (
    _check_commands,
    _check_gain_scale,
    _check_lagging_wheel,
    _check_positions,
)
from swarmguard.errors import ConfigurationError, InputError

__all__ = ["KinematicModel", "KinematicState"]


@dataclass
class KinematicState:
    """Batched state of kinematic robots.

    Args:
        positions: (S..., 2) float64, metres.

    Raises:
        InputError: ``positions`` is not (S..., 2).

    Example:
        >>> KinematicState(np.zeros((2, 3, 2))).batch_shape
        (2, 3)
    """

    positions: NDArray[np.float64]

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64)
        if self.positions.ndim < 1 or self.positions.shape[-1] != 2:
            raise InputError(f"positions: expected shape (S..., 2), got {self.positions.shape}")

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The leading batch shape S, e.g. (R, N)."""
        return self.positions.shape[:-1]


class KinematicModel:
    """Robots whose position integrates the command exactly: p ← p + v · duration.

    Satisfies :class:`swarmguard.dynamics.DynamicsModel`. The model has no wheels and no
    controller, so ``advance`` accepts ``lagging_wheel`` and ``gain_scale`` only for a common
    signature with :class:`swarmguard.dynamics.HeraModel` and ignores them (after checking their
    shapes and values): a robot with a wheel fault moves as a healthy one here.

    Example:
        >>> model = KinematicModel()
        >>> state = model.advance(model.initial_state([[0.0, 0.0]]), np.array([[0.4, -0.2]]), 3.0)
        >>> model.positions(state).round(12).tolist()
        [[1.2, -0.6]]
    """

    def initial_state(self, positions: ArrayLike) -> KinematicState:
        """Robots at ``positions``.

        Args:
            positions: (S..., 2) float64, metres.

        Returns:
            The batched state with batch shape S (holding a copy of ``positions``).

        Raises:
            InputError: ``positions`` is not (S..., 2) or not finite.

        Example:
            >>> KinematicModel().initial_state(np.zeros((4, 2))).batch_shape
            (4,)
        """
        return KinematicState(_check_positions(positions))

    def advance(
        self,
        state: KinematicState,
        velocity_commands: NDArray[np.float64],
        duration: float,
        lagging_wheel: NDArray[np.int64] | None = None,
        gain_scale: NDArray[np.float64] | None = None,
        wheel_lag_factor: NDArray[np.float64] | None = None,
    ) -> KinematicState:
        """Move every robot by its command times ``duration``.

        Args:
            state: the current state, batch shape S (not modified).
            velocity_commands: (S..., 2) float64, metres per second, world frame, already
                speed-limited.
            duration: seconds, finite and > 0.
            lagging_wheel: (S...) int or None; ignored (no wheels in this model).
            gain_scale: (S...) float64 or None; ignored (no controller in this model).
            wheel_lag_factor: (S...) float64 or None; ignored (no wheels in this model).

        Returns:
            A new state.

        Raises:
            ConfigurationError: ``duration`` is not finite and positive.
            InputError: the commands are not finite or do not match the batch shape, or
                ``lagging_wheel``/``gain_scale`` are invalid (as for ``HeraModel.advance``).

        Example:
            >>> model = KinematicModel()
            >>> state = model.initial_state([[1.0, 1.0]])
            >>> model.advance(state, np.array([[0.5, 0.0]]), 0.2).positions.tolist()
            [[1.1, 1.0]]
        """
        batch_shape = state.batch_shape
        commands = _check_commands(velocity_commands, batch_shape)
        if not math.isfinite(duration) or duration <= 0:
            raise ConfigurationError(f"duration: expected a finite value > 0, got {duration!r}")
        _check_lagging_wheel(lagging_wheel, batch_shape)
        _check_gain_scale(gain_scale, batch_shape)
        _check_gain_scale(wheel_lag_factor, batch_shape, "wheel_lag_factor")
        return KinematicState(state.positions + commands * float(duration))

    def positions(self, state: KinematicState) -> NDArray[np.float64]:
        """(S..., 2) float64, metres: the robots' positions (a view of ``state``).

        Example:
            >>> model = KinematicModel()
            >>> model.positions(model.initial_state([[1.0, 2.0]])).tolist()
            [[1.0, 2.0]]
        """
        return state.positions
