"""The per-axis speed limit of velocity commands, and the checks every dynamics model shares.

:func:`limit_speed` is public. The ``_check_*`` helpers validate the arguments of the models'
public methods (batch shapes, finiteness, durations) so that both models report bad input the
same way.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.errors import ConfigurationError, InputError

__all__ = ["limit_speed"]

#: Relative tolerance when checking that a duration is a whole number of controller periods.
_PERIOD_TOLERANCE = 1e-9


def limit_speed(
    velocity_commands: ArrayLike, max_speed_per_axis: float | ArrayLike = 0.4
) -> NDArray[np.float64]:
    """Scale velocity commands so that neither axis exceeds the speed limit.

    A command v becomes ``v * min(1, max_speed / max(|v_x|, |v_y|))``: its direction is kept and
    the faster axis is brought down to the limit. Commands under the limit, and zero commands, are
    returned unchanged (no division by zero, no NaN).

    Args:
        velocity_commands: (S..., 2) float64, metres per second, world frame.
        max_speed_per_axis: float or (S...) float64, metres per second, > 0; one limit for all
            robots or one per robot.

    Returns:
        (S..., 2) float64, metres per second: the limited commands (a new array).

    Raises:
        InputError: a command or a limit is NaN/inf, a limit is not positive, or the shapes do
            not match.

    Example:
        >>> limit_speed([[1.0, 0.5], [0.1, -0.2], [0.0, 0.0]]).tolist()
        [[0.4, 0.2], [0.1, -0.2], [0.0, 0.0]]
        >>> limit_speed([[1.0, 0.0], [1.0, 0.0]], [0.4, 0.2]).tolist()
        [[0.4, 0.0], [0.2, 0.0]]
    """
    commands = _check_vectors(velocity_commands, "velocity_commands")
    batch_shape = commands.shape[:-1]
    limit = np.asarray(max_speed_per_axis, dtype=np.float64)
    if limit.ndim != 0 and limit.shape != batch_shape:
        raise InputError(
            f"max_speed_per_axis: expected a float or shape {batch_shape}, got shape {limit.shape}"
        )
    if not np.all(np.isfinite(limit)) or np.any(limit <= 0.0):
        raise InputError("max_speed_per_axis: expected finite values > 0")
    fastest = np.max(np.abs(commands), axis=-1)
    over = fastest > limit
    scale = np.where(over, limit / np.where(over, fastest, 1.0), 1.0)
    return commands * scale[..., None]


def _check_vectors(values: ArrayLike, name: str) -> NDArray[np.float64]:
    """Return ``values`` as a finite (S..., 2) float64 array or raise :class:`InputError`."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim < 1 or array.shape[-1] != 2:
        raise InputError(f"{name}: expected shape (S..., 2), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name}: expected finite values, got NaN or inf")
    return array


def _check_commands(
    velocity_commands: ArrayLike, batch_shape: tuple[int, ...]
) -> NDArray[np.float64]:
    """Return finite (S..., 2) float64 commands matching the state's batch shape S."""
    commands = _check_vectors(velocity_commands, "velocity_commands")
    if commands.shape != (*batch_shape, 2):
        raise InputError(
            f"velocity_commands: expected shape {(*batch_shape, 2)} to match the state, "
            f"got {commands.shape}"
        )
    return commands


def _check_positions(positions: ArrayLike) -> NDArray[np.float64]:
    """Return finite (S..., 2) float64 start positions (a new array)."""
    return np.array(_check_vectors(positions, "positions"), dtype=np.float64, copy=True)


def _check_lagging_wheel(
    lagging_wheel: NDArray[np.int64] | None, batch_shape: tuple[int, ...]
) -> NDArray[np.int64]:
    """Return (S...) int64 lagging-wheel indices (-1 for none; all -1 for None)."""
    if lagging_wheel is None:
        return np.full(batch_shape, -1, dtype=np.int64)
    lag = np.asarray(lagging_wheel)
    if lag.shape != batch_shape:
        raise InputError(f"lagging_wheel: expected shape {batch_shape}, got {lag.shape}")
    if lag.dtype == np.bool_ or not np.issubdtype(lag.dtype, np.integer):
        raise InputError(f"lagging_wheel: expected integers, got dtype {lag.dtype}")
    if np.any((lag < -1) | (lag > 3)):
        raise InputError("lagging_wheel: expected -1 (none) or a wheel index 0..3")
    return np.ascontiguousarray(lag, dtype=np.int64)


def _check_gain_scale(
    gain_scale: NDArray[np.float64] | None,
    batch_shape: tuple[int, ...],
    name: str = "gain_scale",
) -> NDArray[np.float64]:
    """Return (S...) float64 finite per-robot factors >= 0 (all 1 for None)."""
    if gain_scale is None:
        return np.ones(batch_shape)
    gain = np.ascontiguousarray(gain_scale, dtype=np.float64)
    if gain.shape != batch_shape:
        raise InputError(f"{name}: expected shape {batch_shape}, got {gain.shape}")
    if not np.all(np.isfinite(gain)) or np.any(gain < 0.0):
        raise InputError(f"{name}: expected finite values >= 0")
    return gain


def _check_periods(duration: float, period: float) -> int:
    """Return how many controller periods (seconds) make up ``duration`` (seconds), >= 1."""
    ratio = float(duration) / period
    n_periods = round(ratio) if math.isfinite(ratio) else 0
    if n_periods < 1 or abs(n_periods * period - duration) > _PERIOD_TOLERANCE * duration:
        raise ConfigurationError(
            f"duration: expected a positive whole multiple of the controller period "
            f"{period} s, got {duration!r}"
        )
    return n_periods
