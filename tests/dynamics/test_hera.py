"""Tests of the HERA mecanum model against SPEC §3 and an adaptive-RK45 reference."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from swarmguard.dynamics import (
    DynamicsModel,
    HeraModel,
    HeraParameters,
    HeraState,
    limit_speed,
)
from swarmguard.dynamics.hera import _advance_kernel
from swarmguard.errors import ConfigurationError, InputError

COMMAND_PERIOD = 0.2
COMMANDS_PER_STEP = 15
PERIODS_PER_COMMAND = 20


# --- Reference: SPEC §3 written out per robot with plain numpy and scipy's RK45. -------------

_r, _R, _m_r = 0.03, 0.115, 0.075
_m_c = 2.3 - 4 * _m_r
_I_y = _m_r * _r**2 / 2
_I = _m_r * (3 * _r**2 + 0.03**2) / 12
_I_c = _m_c * 0.145**2 / 2
_m_s = _m_c + 4 * _m_r
_I_0 = _I_c + 4 * _I + 4 * _m_r * _R**2
_A = _m_s * _r**3 / (2 * _R * _m_s * _r**2 + _I_y)
_B = 1 / (2 * (_m_s * _r**2 / 4 + _I_y))
_C = 1 / (_I_0 * _r**2 / (2 * _R**2) + _I_y)


def _reference_rhs(_t: float, x: NDArray[np.float64], M: NDArray[np.float64]) -> list[float]:
    p1, p2, p3, yaw = x[3], x[4], x[5], x[6]
    t0 = _A / 2 * (p1 + p3)
    t1, t2, t3 = _B + _C / 2, _C / 2 - _B, _C / 2
    u, w = _r / 2 * (p1 - p2), _r / 2 * (p3 - p2)
    return [
        p1,
        p2,
        p3,
        t0 * (-p1 + 2 * p2 - p3) + t1 * M[0] + t3 * (M[1] + M[3]) + t2 * M[2],
        t0 * (p3 - p1) + t1 * M[1] + t2 * M[3] + t3 * (M[0] + M[2]),
        t0 * (p1 - 2 * p2 + p3) + t1 * M[2] + t2 * M[0] + t3 * (M[1] + M[3]),
        -_r / (2 * _R) * (p1 + p3),
        u * np.cos(yaw) - w * np.sin(yaw),
        u * np.sin(yaw) + w * np.cos(yaw),
    ]


def _reference_step(
    commands: NDArray[np.float64], lagging_wheel: int = -1
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One robot from rest at the origin; returns (x = φ, φ̇, φ_R, x_c, y_c; error sums)."""
    x = np.zeros(9)
    error_sum = np.zeros(4)
    kp, ki = 0.02, 0.001
    for v in commands:
        for _ in range(PERIODS_PER_COMMAND):
            yaw = x[6]
            u_d = v[0] * np.cos(yaw) + v[1] * np.sin(yaw)
            w_d = -v[0] * np.sin(yaw) + v[1] * np.cos(yaw)
            omega = np.array([u_d - w_d, -u_d - w_d, -u_d + w_d, u_d + w_d]) / _r
            if lagging_wheel >= 0:
                omega[lagging_wheel] *= 0.01
            e = omega - np.array([x[3], x[4], x[5], x[3] + x[5] - x[4]])
            tentative = kp * e + ki * 0.01 * (error_sum + e)
            saturating = (np.abs(tentative) > 0.05) & (tentative * e > 0)
            error_sum = error_sum + np.where(saturating, 0.0, e)
            M = np.clip(kp * e + ki * 0.01 * error_sum, -0.05, 0.05)
            solution = solve_ivp(
                _reference_rhs,
                (0.0, 0.01),
                x,
                method="RK45",
                rtol=1e-6,
                atol=1e-8,
                max_step=5e-3,
                args=(M,),
            )
            x = solution.y[:, -1]
    return x, error_sum


# --- Helpers. ----------------------------------------------------------------------------------


def _drive(
    model: HeraModel,
    state: HeraState,
    commands: NDArray[np.float64],
    lagging_wheel: NDArray[np.int64] | None = None,
    gain_scale: NDArray[np.float64] | None = None,
) -> HeraState:
    """Apply a (C, S..., 2) sequence of commands, each held for 0.2 s."""
    for command in commands:
        state = model.advance(state, command, COMMAND_PERIOD, lagging_wheel, gain_scale)
    return state


@pytest.fixture(scope="module")
def model() -> HeraModel:
    return HeraModel()


# --- Tests. ------------------------------------------------------------------------------------


def test_zero_command_keeps_the_robot_at_rest(model: HeraModel) -> None:
    start = model.initial_state([[1.5, -2.0], [0.0, 0.0]])
    state = _drive(model, start, np.zeros((5, 2, 2)))
    np.testing.assert_array_equal(state.positions, start.positions)
    np.testing.assert_array_equal(state.wheel_rates, 0.0)
    np.testing.assert_array_equal(state.wheel_angles, 0.0)
    np.testing.assert_array_equal(state.yaw, 0.0)
    np.testing.assert_array_equal(state.error_sums, 0.0)


@pytest.mark.parametrize("raw", [(1.0, 0.0), (0.0, -1.0), (1.0, 1.0), (-0.3, 0.2)])
def test_straight_command_reaches_the_limited_speed(model: HeraModel, raw: tuple) -> None:
    command = limit_speed(np.array([raw]))
    state = _drive(model, model.initial_state([[0.0, 0.0]]), np.repeat(command[None], 20, axis=0))
    before = state.positions.copy()
    state = _drive(model, state, np.repeat(command[None], 5, axis=0))
    velocity = (state.positions - before) / 1.0
    assert np.all(np.abs(velocity - command) <= 0.01 * np.abs(command).max())
    assert np.all(np.abs(state.yaw) < 1e-6)


def test_lagging_wheel_makes_the_robot_deviate(model: HeraModel) -> None:
    commands = np.full((25, 2, 2), 0.4)
    state = _drive(model, model.initial_state(np.zeros((2, 2))), commands, np.array([-1, 1]))
    healthy, lagging = state.positions
    assert np.linalg.norm(lagging - healthy) > 0.1
    assert abs(state.yaw[0]) < 1e-6 < abs(state.yaw[1])


def test_zero_gain_keeps_the_robot_still(model: HeraModel) -> None:
    start = model.initial_state(np.zeros((2, 2)))
    state = _drive(model, start, np.full((3, 2, 2), 0.4), gain_scale=np.array([0.0, 1.0]))
    np.testing.assert_array_equal(state.positions[0], 0.0)
    assert np.all(state.positions[1] > 0.1)


_SEQUENCE = limit_speed(np.random.default_rng(7).uniform(-1.0, 1.0, (COMMANDS_PER_STEP, 2)))


@pytest.mark.parametrize(
    ("commands", "lagging_wheel"),
    [
        (np.tile([0.4, 0.0], (COMMANDS_PER_STEP, 1)), -1),
        (np.tile([0.4, -0.4], (COMMANDS_PER_STEP, 1)), -1),
        (np.tile([1e-3, 2e-4], (COMMANDS_PER_STEP, 1)), -1),
        (_SEQUENCE, -1),
        (np.tile([0.3, 0.2], (COMMANDS_PER_STEP, 1)), 2),
        (_SEQUENCE, 0),
    ],
    ids=["straight", "diagonal", "tiny", "sequence", "lagging", "lagging-sequence"],
)
def test_matches_adaptive_rk45_over_one_step(
    model: HeraModel, commands: NDArray[np.float64], lagging_wheel: int
) -> None:
    expected, expected_sums = _reference_step(commands, lagging_wheel)
    state = _drive(
        model, model.initial_state([[0.0, 0.0]]), commands[:, None], np.array([lagging_wheel])
    )
    error = np.linalg.norm(state.positions[0] - expected[7:9])
    assert error < 1e-3  # the requirement
    assert error < 1e-8  # measured: at most 4e-10 m with the default single RK4 step
    assert abs(state.yaw[0] - expected[6]) < 1e-8
    np.testing.assert_allclose(state.wheel_rates[0], expected[3:6], atol=1e-6)
    np.testing.assert_allclose(state.error_sums[0], expected_sums, rtol=1e-6, atol=1e-6)


def test_more_substeps_converge_to_the_same_motion(model: HeraModel) -> None:
    fine = HeraModel(HeraParameters(integrator_substeps=4))
    commands = _SEQUENCE[:, None]
    lag = np.array([1])
    coarse_state = _drive(model, model.initial_state([[0.0, 0.0]]), commands, lag)
    fine_state = _drive(fine, fine.initial_state([[0.0, 0.0]]), commands, lag)
    np.testing.assert_allclose(coarse_state.positions, fine_state.positions, rtol=0, atol=1e-9)


def test_anti_windup_freezes_the_sums_of_saturating_wheels(model: HeraModel) -> None:
    p = model.parameters
    u, w = 0.4, 0.1
    command = np.array([[u, w]])
    desired = np.array([u - w, -u - w, -u + w, u + w]) / p.wheel_radius  # yaw stays 0
    state = model.initial_state([[0.0, 0.0]])
    saturated = unsaturated = 0
    naive_sums = np.zeros(4)
    for _ in range(100):
        rates = state.wheel_rates[0]
        error = desired - np.append(rates, rates[0] + rates[2] - rates[1])
        sums = state.error_sums[0]
        tentative = p.kp * error + p.ki * p.controller_period * (sums + error)
        saturating = (np.abs(tentative) > p.max_moment) & (tentative * error > 0)
        state = model.advance(state, command, p.controller_period)
        np.testing.assert_array_equal(state.error_sums[0][saturating], sums[saturating])
        np.testing.assert_array_equal(state.error_sums[0][~saturating], (sums + error)[~saturating])
        naive_sums += error
        saturated += int(saturating.sum())
        unsaturated += int((~saturating).sum())
    assert saturated > 0 and unsaturated > 0
    assert np.all(np.abs(state.error_sums[0]) < 0.5 * np.abs(naive_sums))


def test_a_robot_moves_the_same_alone_and_in_a_batch(model: HeraModel) -> None:
    rng = np.random.default_rng(3)
    shape = (5, 11)
    commands = limit_speed(rng.uniform(-1.0, 1.0, (COMMANDS_PER_STEP, *shape, 2)))
    starts = rng.uniform(-5.0, 5.0, (*shape, 2))
    lag = rng.integers(-1, 4, shape)
    gain = rng.uniform(0.5, 1.5, shape)
    lag[2, 7], gain[2, 7] = 1, 0.8
    batch = _drive(model, model.initial_state(starts), commands, lag, gain)
    alone = _drive(
        model,
        model.initial_state(starts[2:3, 7]),
        commands[:, 2:3, 7],
        lag[2:3, 7],
        gain[2:3, 7],
    )
    for name in ("wheel_angles", "wheel_rates", "yaw", "positions", "error_sums"):
        assert np.array_equal(getattr(batch, name)[2, 7], getattr(alone, name)[0]), name


def test_shapes_and_no_mutation(model: HeraModel) -> None:
    state = model.initial_state(np.zeros((3, 4, 2)))
    assert state.batch_shape == (3, 4)
    assert state.wheel_angles.shape == state.wheel_rates.shape == (3, 4, 3)
    assert state.yaw.shape == (3, 4) and state.error_sums.shape == (3, 4, 4)
    new = model.advance(state, np.full((3, 4, 2), 0.2), 0.4, np.full((3, 4), 3), np.ones((3, 4)))
    assert model.positions(new).shape == (3, 4, 2) and new.batch_shape == (3, 4)
    np.testing.assert_array_equal(state.positions, 0.0)
    np.testing.assert_array_equal(state.wheel_rates, 0.0)
    assert np.all(new.positions > 0.0)
    assert isinstance(model, DynamicsModel)


def test_single_robot_without_batch_dimension(model: HeraModel) -> None:
    state = model.advance(model.initial_state([0.0, 0.0]), np.array([0.4, 0.0]), 0.2)
    assert state.positions.shape == (2,) and state.yaw.shape == ()
    assert state.positions[0] > 0.0


@pytest.mark.parametrize(
    ("kwargs", "error", "name"),
    [
        ({"velocity_commands": np.array([[np.nan, 0.0]])}, InputError, "velocity_commands"),
        ({"velocity_commands": np.zeros((2, 2))}, InputError, "velocity_commands"),
        ({"velocity_commands": np.zeros((1, 3))}, InputError, "velocity_commands"),
        ({"duration": 0.015}, ConfigurationError, "duration"),
        ({"duration": 0.0}, ConfigurationError, "duration"),
        ({"duration": -0.2}, ConfigurationError, "duration"),
        ({"duration": float("nan")}, ConfigurationError, "duration"),
        ({"lagging_wheel": np.array([4])}, InputError, "lagging_wheel"),
        ({"lagging_wheel": np.array([0.5])}, InputError, "lagging_wheel"),
        ({"lagging_wheel": np.array([0, 1])}, InputError, "lagging_wheel"),
        ({"gain_scale": np.array([-1.0])}, InputError, "gain_scale"),
        ({"gain_scale": np.array([np.inf])}, InputError, "gain_scale"),
    ],
)
def test_bad_arguments_are_rejected(
    model: HeraModel, kwargs: dict, error: type[Exception], name: str
) -> None:
    arguments = {"velocity_commands": np.zeros((1, 2)), "duration": 0.2} | kwargs
    with pytest.raises(error, match=name):
        model.advance(model.initial_state([[0.0, 0.0]]), **arguments)


@pytest.mark.parametrize("duration", [0.2, 0.01, 0.07, 3.0, 0.1 + 0.2])
def test_durations_that_are_multiples_of_the_period_are_accepted(
    model: HeraModel, duration: float
) -> None:
    state = model.advance(model.initial_state([[0.0, 0.0]]), np.zeros((1, 2)), duration)
    np.testing.assert_array_equal(state.positions, 0.0)


def test_bad_positions_and_states_are_rejected(model: HeraModel) -> None:
    with pytest.raises(InputError, match="positions"):
        model.initial_state([[np.inf, 0.0]])
    with pytest.raises(InputError, match="positions"):
        model.initial_state([[0.0, 0.0, 0.0]])
    with pytest.raises(InputError, match="error_sums"):
        HeraState(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2), np.zeros((2, 2)), np.zeros(2))


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("kp", 0.0),
        ("ki", -1.0),
        ("wheel_radius", float("nan")),
        ("max_moment", float("inf")),
        ("controller_period", -0.01),
        ("integrator_substeps", 0),
        ("integrator_substeps", 1.5),
        ("wheel_lag_factor", 0.0),
        ("total_mass", 0.2),
    ],
)
def test_bad_parameters_name_the_field(field: str, value: float) -> None:
    with pytest.raises(ConfigurationError, match=field):
        HeraParameters(**{field: value})


def test_the_kernel_is_compiled_for_one_signature(model: HeraModel) -> None:
    state = model.initial_state(np.zeros((2, 2), dtype=np.float32))
    model.advance(state, np.zeros((2, 2), dtype=np.float32), 0.2, np.array([0, -1], np.int32))
    model.advance(state, np.zeros((2, 2)), 0.2, gain_scale=np.array([1, 2]))
    assert len(_advance_kernel.signatures) == 1


def test_per_robot_lag_factors_override_the_parameter() -> None:
    model = HeraModel()
    state = model.initial_state(np.zeros((3, 2)))
    command = np.tile([0.4, 0.0], (3, 1))
    lagging = np.array([0, 0, -1])
    for _ in range(15):
        state = model.advance(
            state, command, 0.2, lagging_wheel=lagging, wheel_lag_factor=np.array([0.01, 0.9, 0.5])
        )
    default = model.initial_state(np.zeros((1, 2)))
    for _ in range(15):
        default = model.advance(default, command[:1], 0.2, lagging_wheel=np.array([0]))
    np.testing.assert_array_equal(state.positions[0], default.positions[0])
    mild, healthy = state.positions[1], state.positions[2]
    assert 0 < np.hypot(*(mild - healthy)) < np.hypot(*(state.positions[0] - healthy))
    with pytest.raises(InputError, match="wheel_lag_factor"):
        model.advance(state, command, 0.2, wheel_lag_factor=np.array([1.0, -1.0, 1.0]))
