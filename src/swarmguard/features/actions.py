"""Action encodings of SPEC §5 and the Jacobians that put their densities in m⁻².

An action is a robot's broadcast displacement over one step, ``a_t = p_{t+1} − p_t`` in metres.
The proposed detector models the 3-D encoding ``e(a) = (a_x/‖a‖, a_y/‖a‖, ‖a‖/a_max)``, whose
values lie on a 2-D surface (a unit-radius cylinder cut at heights 0..1 for ‖a‖ <= a_max); the
baseline models the raw 2-D action. A density of the 3-D flow evaluated on that surface is per
unit surface area, the baseline's is per m² of action: :func:`log_jacobian_3d` turns the first
into the second, so both models' log-likelihoods can be compared in one space (SPEC §6: the
published 5.765 and 1.957 are in different spaces).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.errors import InputError

__all__ = [
    "A_MAX",
    "MIN_ACTION_NORM",
    "decode_actions_3d",
    "encode_actions_2d",
    "encode_actions_3d",
    "log_jacobian_2d",
    "log_jacobian_3d",
]

#: Metres: the action length that the 3-D encoding maps to 1, √2 · 1.2 m (SPEC §5).
A_MAX = math.sqrt(2.0) * 1.2

#: Metres: action lengths below this count as this in :func:`log_jacobian_3d` (keeps it finite).
MIN_ACTION_NORM = 1e-6


def _check(name: str, values: ArrayLike, width: int) -> NDArray[np.float64]:
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"{name}: expected numbers of shape (B, {width}): {error}") from None
    if array.ndim < 1 or array.shape[-1] != width:
        raise InputError(f"{name}: expected shape (B, {width}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name}: contains NaN or inf; give finite values")
    return array


def encode_actions_3d(actions: ArrayLike) -> NDArray[np.float64]:
    """The proposed encoding ``(a_x/‖a‖, a_y/‖a‖, ‖a‖/A_MAX)`` of each action.

    A zero action has no direction: it maps to (0, 0, 0), the one encoded point off the unit
    circle (:func:`decode_actions_3d` maps it back to zero).

    Args:
        actions: (B, 2) float64, metres (any leading dimensions work the same).

    Returns:
        (B, 3) float64: unit direction, then the length over :data:`A_MAX` (>= 0, unitless).

    Raises:
        InputError: wrong shape, NaN or inf.

    Example:
        >>> encode_actions_3d([[0.3, 0.4], [0.0, 0.0]]).round(4).tolist()
        [[0.6, 0.8, 0.2946], [0.0, 0.0, 0.0]]
    """
    a = _check("actions", actions, 2)
    norm = np.hypot(a[..., 0], a[..., 1])
    moving = norm > 0
    direction = a / np.where(moving, norm, 1.0)[..., None]
    return np.concatenate([direction, (norm / A_MAX)[..., None]], axis=-1)


def decode_actions_3d(encoded: ArrayLike) -> NDArray[np.float64]:
    """Invert :func:`encode_actions_3d` on its surface: ``A_MAX · e_z · (e_x, e_y)/‖(e_x, e_y)‖``.

    The direction is normalised first, so a point off the surface (a flow's sample, say) decodes
    to the action with its direction and length; a zero direction decodes to the zero action.

    Args:
        encoded: (B, 3) float64; the third column is a length, so it must be >= 0.

    Returns:
        (B, 2) float64, metres.

    Raises:
        InputError: wrong shape, NaN or inf, or a negative third column.

    Example:
        >>> decode_actions_3d([[0.6, 0.8, 0.5 / A_MAX], [0.0, 0.0, 0.0]]).round(12).tolist()
        [[0.3, 0.4], [0.0, 0.0]]
    """
    e = _check("encoded", encoded, 3)
    if np.any(e[..., 2] < 0):
        raise InputError(
            f"encoded: the third column is ‖a‖/A_MAX and must be >= 0, got {float(e[..., 2].min())}"
        )
    norm = np.hypot(e[..., 0], e[..., 1])
    direction = e[..., :2] / np.where(norm > 0, norm, 1.0)[..., None]
    return direction * (A_MAX * e[..., 2:3])


def log_jacobian_3d(actions: ArrayLike) -> NDArray[np.float64]:
    """Log of the factor that turns a density on the 3-D encoded surface into one in m⁻².

    In polar coordinates ``a = r (cos θ, sin θ)`` the action's area element is ``r dr dθ``; the
    encoded point ``(cos θ, sin θ, r/A_MAX)`` has the surface element ``dθ · dr/A_MAX``. Hence
    ``p_a(a) = p_surface(e(a)) / (A_MAX · r)`` and the factor is ``−log A_MAX − log r``, with
    ``r`` clipped below at :data:`MIN_ACTION_NORM` so that it stays finite. The paper's 3-D
    flow is evaluated on that surface; adding this to its log-likelihood makes it comparable
    with a 2-D model's log-likelihood in m⁻² (SPEC §6: 5.765 vs 1.957 are in different spaces).

    Args:
        actions: (B, 2) float64, metres (the raw actions, not their encoding).

    Returns:
        (B,) float64, log m⁻²: add to ``log p_surface(encode_actions_3d(actions))``.

    Raises:
        InputError: wrong shape, NaN or inf.

    Example:
        >>> bool(np.isclose(log_jacobian_3d([[0.0, 0.5]])[0], -np.log(A_MAX * 0.5)))
        True
    """
    a = _check("actions", actions, 2)
    norm = np.maximum(np.hypot(a[..., 0], a[..., 1]), MIN_ACTION_NORM)
    return -math.log(A_MAX) - np.log(norm)


def encode_actions_2d(actions: ArrayLike) -> NDArray[np.float64]:
    """The baseline's encoding: the raw 2-D action in metres (a checked float64 copy).

    Args:
        actions: (B, 2) float64, metres.

    Returns:
        (B, 2) float64, metres.

    Raises:
        InputError: wrong shape, NaN or inf.

    Example:
        >>> encode_actions_2d([[0.3, -0.1]]).tolist()
        [[0.3, -0.1]]
    """
    return _check("actions", actions, 2).copy()


def log_jacobian_2d(actions: ArrayLike) -> NDArray[np.float64]:
    """The 2-D encoding is the identity, so its log-Jacobian is 0 for every action.

    Args:
        actions: (B, 2) float64, metres.

    Returns:
        (B,) float64 zeros, log m⁻².

    Raises:
        InputError: wrong shape, NaN or inf.

    Example:
        >>> log_jacobian_2d([[0.3, -0.1], [0.0, 0.0]]).tolist()
        [0.0, 0.0]
    """
    return np.zeros(_check("actions", actions, 2).shape[:-1])
