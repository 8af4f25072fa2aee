"""Tests of the kinematic model and of the per-axis speed limit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarmguard.dynamics import DynamicsModel, KinematicModel, KinematicState, limit_speed
from swarmguard.errors import ConfigurationError, InputError


def test_position_follows_the_command_exactly() -> None:
    rng = np.random.default_rng(0)
    model = KinematicModel()
    starts = rng.uniform(-5.0, 5.0, (3, 4, 2))
    commands = rng.uniform(-0.4, 0.4, (3, 4, 2))
    state = model.initial_state(starts)
    new = model.advance(state, commands, 0.2)
    np.testing.assert_array_equal(model.positions(new), starts + commands * 0.2)
    np.testing.assert_array_equal(state.positions, starts)  # not mutated
    assert new.batch_shape == (3, 4)
    assert isinstance(model, DynamicsModel)


def test_one_step_of_fifteen_commands() -> None:
    model = KinematicModel()
    state = model.initial_state([[0.0, 0.0]])
    for _ in range(15):
        state = model.advance(state, np.array([[0.4, -0.4]]), 0.2)
    np.testing.assert_allclose(state.positions, [[1.2, -1.2]], rtol=0, atol=1e-12)


def test_wheel_faults_and_gains_are_ignored() -> None:
    model = KinematicModel()
    state = model.initial_state(np.zeros((2, 2)))
    commands = np.full((2, 2), 0.3)
    faulty = model.advance(state, commands, 0.2, np.array([1, -1]), np.array([0.0, 2.0]))
    np.testing.assert_array_equal(faulty.positions, model.advance(state, commands, 0.2).positions)


@pytest.mark.parametrize(
    ("kwargs", "error", "name"),
    [
        ({"velocity_commands": np.array([[np.nan, 0.0]])}, InputError, "velocity_commands"),
        ({"velocity_commands": np.zeros((2, 2))}, InputError, "velocity_commands"),
        ({"duration": 0.0}, ConfigurationError, "duration"),
        ({"duration": float("inf")}, ConfigurationError, "duration"),
        ({"lagging_wheel": np.array([0, 1])}, InputError, "lagging_wheel"),
        ({"gain_scale": np.array([-1.0])}, InputError, "gain_scale"),
    ],
)
def test_bad_arguments_are_rejected(kwargs: dict, error: type[Exception], name: str) -> None:
    model = KinematicModel()
    arguments = {"velocity_commands": np.zeros((1, 2)), "duration": 0.2} | kwargs
    with pytest.raises(error, match=name):
        model.advance(model.initial_state([[0.0, 0.0]]), **arguments)


def test_bad_positions_are_rejected() -> None:
    with pytest.raises(InputError, match="positions"):
        KinematicModel().initial_state([[np.nan, 0.0]])
    with pytest.raises(InputError, match="positions"):
        KinematicState(np.zeros((2, 3)))


def test_limit_speed_scales_by_the_faster_axis() -> None:
    limited = limit_speed(np.array([[1.0, 0.5], [-2.0, 1.0], [0.3, -0.8]]))
    np.testing.assert_allclose(limited, [[0.4, 0.2], [-0.4, 0.2], [0.15, -0.4]], rtol=1e-15)


def test_limit_speed_leaves_slow_and_zero_commands_unchanged() -> None:
    commands = np.array([[0.1, -0.2], [0.4, 0.4], [0.0, 0.0], [-0.0, 0.0]])
    limited = limit_speed(commands)
    np.testing.assert_array_equal(limited, commands)
    assert np.all(np.isfinite(limited))


def test_limit_speed_per_robot_limits() -> None:
    commands = np.ones((2, 3, 2))
    limits = np.array([[0.4, 0.2, 2.0], [0.1, 1.0, 0.5]])
    limited = limit_speed(commands, limits)
    np.testing.assert_allclose(limited[..., 0], np.minimum(limits, 1.0), rtol=1e-15)
    np.testing.assert_array_equal(limited[..., 0], limited[..., 1])


@pytest.mark.parametrize(
    ("commands", "limit"),
    [
        (np.array([[np.nan, 0.0]]), 0.4),
        (np.zeros((2, 3)), 0.4),
        (np.zeros((2, 2)), 0.0),
        (np.zeros((2, 2)), np.array([0.4, np.inf])),
        (np.zeros((2, 2)), np.array([0.4, 0.4, 0.4])),
    ],
)
def test_limit_speed_rejects_bad_input(commands: np.ndarray, limit: float | np.ndarray) -> None:
    with pytest.raises(InputError):
        limit_speed(commands, limit)


@given(
    arrays(np.float64, (6, 2), elements=st.floats(-10.0, 10.0)),
    st.floats(0.01, 2.0),
)
def test_limit_speed_laws(commands: np.ndarray, limit: float) -> None:
    limited = limit_speed(commands, limit)
    assert np.all(np.abs(limited) <= limit * (1 + 1e-12))
    cross = commands[:, 0] * limited[:, 1] - commands[:, 1] * limited[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)  # direction kept
    assert np.all(np.sum(commands * limited, axis=1) >= 0.0)
    slow = np.abs(commands).max(axis=1) <= limit
    np.testing.assert_array_equal(limited[slow], commands[slow])
