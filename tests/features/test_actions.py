"""Action encodings: invertibility, unit directions and the surface Jacobian checked numerically."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmguard.errors import InputError
from swarmguard.features import (
    A_MAX,
    MIN_ACTION_NORM,
    decode_actions_3d,
    encode_actions_2d,
    encode_actions_3d,
    log_jacobian_2d,
    log_jacobian_3d,
)

coordinates = st.floats(-2.0, 2.0, allow_subnormal=False)
actions = st.tuples(coordinates, coordinates).filter(lambda a: math.hypot(*a) > 1e-9)


@given(st.lists(actions, min_size=1, max_size=20))
def test_decode_inverts_encode(values: list[tuple[float, float]]) -> None:
    a = np.array(values)
    np.testing.assert_allclose(decode_actions_3d(encode_actions_3d(a)), a, rtol=1e-12, atol=1e-15)


@given(st.lists(actions, min_size=1, max_size=20))
def test_directions_have_unit_length_and_the_third_column_is_the_scaled_length(
    values: list[tuple[float, float]],
) -> None:
    a = np.array(values)
    encoded = encode_actions_3d(a)
    assert encoded.shape == (len(a), 3)
    np.testing.assert_allclose(np.hypot(encoded[:, 0], encoded[:, 1]), 1.0, rtol=1e-12)
    np.testing.assert_allclose(encoded[:, 2], np.hypot(a[:, 0], a[:, 1]) / A_MAX, rtol=1e-12)


def test_the_zero_action_encodes_to_zero_and_back() -> None:
    assert encode_actions_3d([[0.0, 0.0]]).tolist() == [[0.0, 0.0, 0.0]]
    assert decode_actions_3d([[0.0, 0.0, 0.0]]).tolist() == [[0.0, 0.0]]
    assert math.isclose(A_MAX, math.sqrt(2) * 1.2)


def test_decoding_normalises_the_direction() -> None:
    expected = np.array([[0.6, 0.8]]) * A_MAX * 0.5
    np.testing.assert_allclose(decode_actions_3d([[3.0, 4.0, 0.5]]), expected, rtol=1e-12)


def surface_area_ratio(a: np.ndarray, h: float) -> float:
    """Area of the encoded image of a small square of actions around ``a`` over its area."""
    dx, dy = np.array([h, 0.0]), np.array([0.0, h])
    tangent_x = (encode_actions_3d([a + dx])[0] - encode_actions_3d([a - dx])[0]) / (2 * h)
    tangent_y = (encode_actions_3d([a + dy])[0] - encode_actions_3d([a - dy])[0]) / (2 * h)
    return float(np.linalg.norm(np.cross(tangent_x, tangent_y)))


@settings(max_examples=200)
@given(st.floats(1e-3, 2.0), st.floats(0, 2 * np.pi))
def test_the_jacobian_is_the_surface_area_per_action_area(radius: float, angle: float) -> None:
    a = radius * np.array([math.cos(angle), math.sin(angle)])
    ratio = surface_area_ratio(a, h=1e-5 * radius)
    assert ratio == pytest.approx(1 / (A_MAX * radius), rel=1e-4)  # dS/da = 1/(A_MAX r)
    # p_a(a) = p_surface(e(a)) · dS/da, so the log-Jacobian is log(dS/da)
    assert math.exp(log_jacobian_3d([a])[0]) == pytest.approx(ratio, rel=1e-4)


def test_the_jacobian_stays_finite_at_zero() -> None:
    assert log_jacobian_3d([[0.0, 0.0]]).tolist() == [-math.log(A_MAX * MIN_ACTION_NORM)]


def test_the_2d_encoding_is_the_identity_with_zero_jacobian() -> None:
    a = np.array([[0.3, -0.2], [0.0, 0.0]])
    encoded = encode_actions_2d(a)
    assert np.array_equal(encoded, a) and encoded is not a
    assert log_jacobian_2d(a).tolist() == [0.0, 0.0]


@pytest.mark.parametrize(
    ("function", "value", "message"),
    [
        (encode_actions_3d, [[1.0, 2.0, 3.0]], r"expected shape \(B, 2\)"),
        (encode_actions_3d, [[np.nan, 1.0]], "NaN or inf"),
        (encode_actions_2d, [["a", 1.0]], "expected numbers"),
        (log_jacobian_3d, [[np.inf, 1.0]], "NaN or inf"),
        (log_jacobian_2d, [1.0], r"expected shape \(B, 2\)"),
        (decode_actions_3d, [[1.0, 0.0]], r"expected shape \(B, 3\)"),
        (decode_actions_3d, [[1.0, 0.0, -0.1]], "must be >= 0"),
    ],
)
def test_bad_actions_are_refused(function: object, value: object, message: str) -> None:
    with pytest.raises(InputError, match=message):
        function(value)  # type: ignore[operator]
