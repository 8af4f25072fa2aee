"""The HERA mecanum robot of SPEC §3: rigid-body wheel dynamics under PI wheel control.

Each robot has three independent wheel angles and rates (the fourth wheel's rate follows from
the mecanum constraint φ̇4 = φ̇1 + φ̇3 − φ̇2), a chassis yaw and a position. Every controller
period (0.01 s) a PI controller per wheel turns the commanded world velocity into motor moments,
which are held while the equations of motion are integrated by a fixed-step RK4.

The hot path is one numba kernel (single-threaded, no fast-math) that loops over the flattened
batch in compiled code. Each robot is integrated with the same scalar operations whatever batch
it sits in, so a robot's trajectory is bit-for-bit independent of the other robots simulated
with it. The kernel reuses the yaw's cosine and sine while the yaw is unchanged (robots without
a lagging wheel do not turn), which roughly halves the cost of healthy robots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.checks import check_count, check_positive
from swarmguard.dynamics.limits import (
    _check_commands,
    _check_gain_scale,
    _check_lagging_wheel,
    _check_periods,
    _check_positions,
)
from swarmguard.errors import ConfigurationError, InputError

__all__ = ["HeraModel", "HeraParameters", "HeraState"]


@dataclass(frozen=True)
class HeraParameters:
    """Physical, controller and integrator parameters of the HERA robot (SPEC §3).

    Args:
        wheel_radius: r, metres.
        centre_to_wheel: R, metres from the chassis centre to a wheel-contact projection.
        wheel_mass: m_r, kilograms per wheel.
        total_mass: kilograms, chassis plus four wheels (> 4 wheel masses).
        kp: proportional gain of the wheel controllers, N·m per (rad/s).
        ki: integral gain; the integral term is ki · controller_period · Σe, N·m.
        max_moment: motor moment limit, N·m.
        controller_period: seconds between controller updates.
        integrator_substeps: RK4 steps per controller period. Within a period the moments are
            held and the equations are nearly polynomial in time, so the default 1 already
            keeps final positions within 2e-9 m of an adaptive RK45 reference (rtol 1e-6,
            atol 1e-8) over a 3 s step in every case we measured, with or without a lagging
            wheel; 2 and 4 sub-steps give about 1e-10 and 1e-11 m.
        wheel_lag_factor: factor on the desired rate of a lagging wheel (a fault).

    Raises:
        ConfigurationError: a value is not finite and positive (naming the field), the
            sub-step count is not a positive integer, or the wheels outweigh the robot.

    Example:
        >>> HeraParameters().wheel_radius
        0.03
        >>> HeraParameters(kp=-1.0)
        Traceback (most recent call last):
        ...
        swarmguard.errors.ConfigurationError: kp: expected a finite value > 0, got -1.0
    """

    wheel_radius: float = 0.03
    centre_to_wheel: float = 0.115
    wheel_mass: float = 0.075
    total_mass: float = 2.3
    kp: float = 0.02
    ki: float = 0.001
    max_moment: float = 0.05
    controller_period: float = 0.01
    integrator_substeps: int = 1
    wheel_lag_factor: float = 0.01

    def __post_init__(self) -> None:
        for item in fields(self):
            if item.name == "integrator_substeps":
                check_count(item.name, self.integrator_substeps)
            else:
                check_positive(item.name, getattr(self, item.name))
        if self.total_mass <= 4 * self.wheel_mass:
            raise ConfigurationError(
                f"total_mass: expected more than 4 * wheel_mass = {4 * self.wheel_mass}, "
                f"got {self.total_mass}"
            )


def _coefficients(p: HeraParameters) -> NDArray[np.float64]:
    """The kernel's scalars: period, kp, ki, max moment, r, then A/2, t1, t2, t3,
    r/(2R), r/2 of SPEC §3."""
    r, R, m_r = p.wheel_radius, p.centre_to_wheel, p.wheel_mass
    m_c = p.total_mass - 4 * m_r
    I_y = m_r * r**2 / 2
    I = m_r * (3 * r**2 + 0.03**2) / 12  # noqa: E741 - the symbol of SPEC §3
    I_c = m_c * 0.145**2 / 2
    m_s = m_c + 4 * m_r
    I_0 = I_c + 4 * I + 4 * m_r * R**2
    A = m_s * r**3 / (2 * R * m_s * r**2 + I_y)
    B = 1 / (2 * (m_s * r**2 / 4 + I_y))
    C = 1 / (I_0 * r**2 / (2 * R**2) + I_y)
    controller = (p.controller_period, p.kp, p.ki, p.max_moment, r)
    motion = (A / 2, B + C / 2, C / 2 - B, C / 2, r / (2 * R), r / 2)
    return np.array(controller + motion, dtype=np.float64)


@dataclass
class HeraState:
    """Batched state of HERA robots; every field has the same leading batch shape S.

    Args:
        wheel_angles: (S..., 3) float64, radians: φ1, φ2, φ3.
        wheel_rates: (S..., 3) float64, radians per second: φ̇1, φ̇2, φ̇3.
        yaw: (S...) float64, radians: chassis yaw φ_R.
        positions: (S..., 2) float64, metres: (x_c, y_c).
        error_sums: (S..., 4) float64, radians per second: summed wheel-rate errors of the PI
            controllers, one per wheel.

    Raises:
        InputError: the fields' shapes disagree.

    Example:
        >>> state = HeraModel().initial_state([[0.0, 1.0]])
        >>> state.batch_shape, state.error_sums.shape
        ((1,), (1, 4))
    """

    wheel_angles: NDArray[np.float64]
    wheel_rates: NDArray[np.float64]
    yaw: NDArray[np.float64]
    positions: NDArray[np.float64]
    error_sums: NDArray[np.float64]

    def __post_init__(self) -> None:
        self.yaw = np.asarray(self.yaw, dtype=np.float64)
        batch_shape = self.yaw.shape
        widths = {"wheel_angles": 3, "wheel_rates": 3, "positions": 2, "error_sums": 4}
        for name, width in widths.items():
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (*batch_shape, width):
                raise InputError(
                    f"{name}: expected shape {(*batch_shape, width)} to match yaw, "
                    f"got {value.shape}"
                )
            setattr(self, name, value)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The leading batch shape S, e.g. (R, N)."""
        return self.yaw.shape


class HeraModel:
    """The HERA mecanum robot with PI wheel control, integrated by fixed-step RK4.

    Every controller period the commanded world velocity is rotated into the body frame by the
    current yaw and turned into desired wheel rates; each wheel's PI controller computes
    M = clip(kp·e + ki·Δt·Σe, ±max_moment), where a wheel's error is left out of its sum while
    its tentative moment saturates in the direction of the error (anti-windup). The sums
    persist across calls. Satisfies :class:`swarmguard.dynamics.DynamicsModel`.

    Args:
        parameters: physical, controller and integrator parameters.

    Example:
        >>> model = HeraModel()
        >>> state = model.initial_state([[0.0, 0.0], [1.0, 1.0]])
        >>> for _ in range(15):  # one 3 s communication step
        ...     state = model.advance(state, np.array([[0.4, 0.0], [0.0, -0.4]]), 0.2)
        >>> model.positions(state).round(2).tolist()
        [[1.17, 0.0], [1.0, -0.17]]
    """

    def __init__(self, parameters: HeraParameters = HeraParameters()) -> None:
        self.parameters = parameters
        self._coefficients = _coefficients(parameters)

    def initial_state(self, positions: ArrayLike) -> HeraState:
        """Robots at rest at ``positions`` with yaw 0 and empty controller sums.

        Args:
            positions: (S..., 2) float64, metres.

        Returns:
            The batched state with batch shape S.

        Raises:
            InputError: ``positions`` is not (S..., 2) or not finite.

        Example:
            >>> HeraModel().initial_state(np.zeros((2, 3, 2))).wheel_rates.shape
            (2, 3, 3)
        """
        start = _check_positions(positions)
        batch_shape = start.shape[:-1]
        return HeraState(
            wheel_angles=np.zeros((*batch_shape, 3)),
            wheel_rates=np.zeros((*batch_shape, 3)),
            yaw=np.zeros(batch_shape),
            positions=start,
            error_sums=np.zeros((*batch_shape, 4)),
        )

    def advance(
        self,
        state: HeraState,
        velocity_commands: NDArray[np.float64],
        duration: float,
        lagging_wheel: NDArray[np.int64] | None = None,
        gain_scale: NDArray[np.float64] | None = None,
        wheel_lag_factor: NDArray[np.float64] | None = None,
    ) -> HeraState:
        """Hold the commands for ``duration`` seconds of controlled motion.

        Args:
            state: the current state, batch shape S (not modified).
            velocity_commands: (S..., 2) float64, metres per second, world frame, already
                speed-limited (see :func:`swarmguard.dynamics.limit_speed`).
            duration: seconds, a positive whole multiple of ``controller_period``.
            lagging_wheel: (S...) int, -1 for none or 0..3 for the wheel whose desired rate is
                multiplied by ``wheel_lag_factor``; None means no robot has a lagging wheel.
            gain_scale: (S...) float64, >= 0, multiplies kp and ki per robot; None means 1.
            wheel_lag_factor: (S...) float64, >= 0, each robot's factor on the desired rate of
                its lagging wheel; None means ``parameters.wheel_lag_factor`` for all.

        Returns:
            A new state after ``duration`` seconds.

        Raises:
            ConfigurationError: ``duration`` is not a positive whole multiple of the
                controller period.
            InputError: an argument has the wrong shape, dtype or range, or is not finite.

        Example:
            >>> model = HeraModel()
            >>> state = model.initial_state([[0.0, 0.0]])
            >>> state = model.advance(state, np.array([[0.4, 0.4]]), 0.2)
            >>> state.positions.round(3).tolist(), state.yaw.tolist()
            ([[0.027, 0.027]], [0.0])
        """
        batch_shape = state.batch_shape
        commands = _check_commands(velocity_commands, batch_shape)
        n_periods = _check_periods(duration, self.parameters.controller_period)
        lag = _check_lagging_wheel(lagging_wheel, batch_shape)
        gain = _check_gain_scale(gain_scale, batch_shape, "gain_scale")
        lag_factor = (
            np.full(batch_shape, self.parameters.wheel_lag_factor)
            if wheel_lag_factor is None
            else _check_gain_scale(wheel_lag_factor, batch_shape, "wheel_lag_factor")
        )
        new = HeraState(
            wheel_angles=state.wheel_angles.copy(),
            wheel_rates=state.wheel_rates.copy(),
            yaw=state.yaw.copy(),
            positions=state.positions.copy(),
            error_sums=state.error_sums.copy(),
        )
        _advance_kernel(
            new.wheel_angles.reshape(-1, 3),
            new.wheel_rates.reshape(-1, 3),
            new.yaw.reshape(-1),
            new.positions.reshape(-1, 2),
            new.error_sums.reshape(-1, 4),
            np.ascontiguousarray(commands).reshape(-1, 2),
            lag.reshape(-1),
            lag_factor.reshape(-1),
            gain.reshape(-1),
            n_periods,
            int(self.parameters.integrator_substeps),
            self._coefficients,
        )
        return new

    def positions(self, state: HeraState) -> NDArray[np.float64]:
        """(S..., 2) float64, metres: the robots' positions (a view of ``state``).

        Example:
            >>> model = HeraModel()
            >>> model.positions(model.initial_state([[1.0, 2.0]])).tolist()
            [[1.0, 2.0]]
        """
        return state.positions


@numba.njit(cache=True, fastmath=False)
def _pi_moment(
    error: float, error_sum: float, kp: float, ki_dt: float, max_moment: float
) -> tuple[float, float]:
    """One wheel's PI moment with anti-windup; returns (moment, updated error sum)."""
    tentative = kp * error + ki_dt * (error_sum + error)
    if not (abs(tentative) > max_moment and tentative * error > 0.0):
        error_sum += error
    moment = kp * error + ki_dt * error_sum
    return min(max(moment, -max_moment), max_moment), error_sum


@numba.njit(cache=True, fastmath=False)
def _cos_sin(
    angle: float, last_angle: float, last_cos: float, last_sin: float
) -> tuple[float, float, float]:
    """(angle, cos, sin), reusing the last cosine and sine when the angle is unchanged."""
    if angle == last_angle:
        return angle, last_cos, last_sin
    return angle, math.cos(angle), math.sin(angle)


@numba.njit(cache=True, fastmath=False)
def _derivative(
    p1: float,
    p2: float,
    p3: float,
    cos_yaw: float,
    sin_yaw: float,
    c: tuple[float, float, float, float, float, float],
) -> tuple[float, float, float, float, float, float]:
    """(φ̈1, φ̈2, φ̈3, φ̇_R, ẋ_c, ẏ_c) of SPEC §3 at wheel rates p and yaw (as cosine, sine).

    ``c`` holds the period's moment terms of the three wheel equations, then A/2, r/(2R), r/2.
    """
    half_a, yaw_gain, half_r = c[3], c[4], c[5]
    t0 = half_a * (p1 + p3)
    u = half_r * (p1 - p2)
    w = half_r * (p3 - p2)
    return (
        t0 * (-p1 + 2.0 * p2 - p3) + c[0],
        t0 * (p3 - p1) + c[1],
        t0 * (p1 - 2.0 * p2 + p3) + c[2],
        -yaw_gain * (p1 + p3),
        u * cos_yaw - w * sin_yaw,
        u * sin_yaw + w * cos_yaw,
    )


@numba.njit(cache=True, fastmath=False)
def _advance_kernel(
    angles: NDArray[np.float64],
    rates: NDArray[np.float64],
    yaws: NDArray[np.float64],
    positions: NDArray[np.float64],
    error_sums: NDArray[np.float64],
    commands: NDArray[np.float64],
    lagging_wheel: NDArray[np.int64],
    lag_factors: NDArray[np.float64],
    gain_scale: NDArray[np.float64],
    n_periods: int,
    n_substeps: int,
    coefficients: NDArray[np.float64],
) -> None:
    """Advance every robot of the flattened batch in place by ``n_periods`` controller periods."""
    period, kp, ki, max_moment, radius = coefficients[:5]
    half_a, t1, t2, t3, yaw_gain, half_r = coefficients[5:]
    h = period / n_substeps
    half_h = 0.5 * h
    sixth_h = h / 6.0
    for i in range(yaws.shape[0]):
        a1, a2, a3 = angles[i, 0], angles[i, 1], angles[i, 2]
        p1, p2, p3 = rates[i, 0], rates[i, 1], rates[i, 2]
        yaw, x, y = yaws[i], positions[i, 0], positions[i, 1]
        s1, s2, s3, s4 = error_sums[i, 0], error_sums[i, 1], error_sums[i, 2], error_sums[i, 3]
        vx, vy = commands[i, 0], commands[i, 1]
        kp_i = kp * gain_scale[i]
        ki_dt = ki * gain_scale[i] * period
        lag, lag_factor = lagging_wheel[i], lag_factors[i]
        f1 = lag_factor if lag == 0 else 1.0
        f2 = lag_factor if lag == 1 else 1.0
        f3 = lag_factor if lag == 2 else 1.0
        f4 = lag_factor if lag == 3 else 1.0
        last, cos_yaw, sin_yaw = yaw, math.cos(yaw), math.sin(yaw)
        for _ in range(n_periods):
            last, cos_yaw, sin_yaw = _cos_sin(yaw, last, cos_yaw, sin_yaw)
            ud = vx * cos_yaw + vy * sin_yaw
            wd = -vx * sin_yaw + vy * cos_yaw
            m1, s1 = _pi_moment(f1 * ((ud - wd) / radius) - p1, s1, kp_i, ki_dt, max_moment)
            m2, s2 = _pi_moment(f2 * ((-ud - wd) / radius) - p2, s2, kp_i, ki_dt, max_moment)
            m3, s3 = _pi_moment(f3 * ((-ud + wd) / radius) - p3, s3, kp_i, ki_dt, max_moment)
            m4, s4 = _pi_moment(
                f4 * ((ud + wd) / radius) - (p1 + p3 - p2), s4, kp_i, ki_dt, max_moment
            )
            c = (
                t1 * m1 + t3 * (m2 + m4) + t2 * m3,
                t1 * m2 + t2 * m4 + t3 * (m1 + m3),
                t1 * m3 + t2 * m1 + t3 * (m2 + m4),
                half_a,
                yaw_gain,
                half_r,
            )
            for _ in range(n_substeps):
                last, cos_yaw, sin_yaw = _cos_sin(yaw, last, cos_yaw, sin_yaw)
                k1 = _derivative(p1, p2, p3, cos_yaw, sin_yaw, c)
                q1, q2, q3 = p1 + half_h * k1[0], p2 + half_h * k1[1], p3 + half_h * k1[2]
                last, cos_yaw, sin_yaw = _cos_sin(yaw + half_h * k1[3], last, cos_yaw, sin_yaw)
                k2 = _derivative(q1, q2, q3, cos_yaw, sin_yaw, c)
                r1, r2, r3 = p1 + half_h * k2[0], p2 + half_h * k2[1], p3 + half_h * k2[2]
                last, cos_yaw, sin_yaw = _cos_sin(yaw + half_h * k2[3], last, cos_yaw, sin_yaw)
                k3 = _derivative(r1, r2, r3, cos_yaw, sin_yaw, c)
                w1, w2, w3 = p1 + h * k3[0], p2 + h * k3[1], p3 + h * k3[2]
                last, cos_yaw, sin_yaw = _cos_sin(yaw + h * k3[3], last, cos_yaw, sin_yaw)
                k4 = _derivative(w1, w2, w3, cos_yaw, sin_yaw, c)
                a1 += sixth_h * (p1 + 2.0 * q1 + 2.0 * r1 + w1)
                a2 += sixth_h * (p2 + 2.0 * q2 + 2.0 * r2 + w2)
                a3 += sixth_h * (p3 + 2.0 * q3 + 2.0 * r3 + w3)
                p1 += sixth_h * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
                p2 += sixth_h * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
                p3 += sixth_h * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
                yaw += sixth_h * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
                x += sixth_h * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
                y += sixth_h * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
        angles[i, 0], angles[i, 1], angles[i, 2] = a1, a2, a3
        rates[i, 0], rates[i, 1], rates[i, 2] = p1, p2, p3
        yaws[i], positions[i, 0], positions[i, 1] = yaw, x, y
        error_sums[i, 0], error_sums[i, 1], error_sums[i, 2], error_sums[i, 3] = s1, s2, s3, s4
