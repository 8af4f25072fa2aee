"""Realism perturbations: what makes real robots differ from the model (SPEC §11).

The detector learns from simulation but must hold on real robots, so a simulation can add what a
lab adds: motion-capture jitter on broadcast positions, broadcasts that arrive late or not at all
(receivers keep the last position they got), robots that differ from one another (speed
limit, wheel-controller gains, a weak wheel), and steps that land off the model's prediction
(:class:`MotionPerturbation`: a step too long or short, turned, a noise floor, rough first
steps, bumps when robots come close, rare large slips, and labs or runs noisier than others).
All are off by default. Per-robot differences are drawn once per run when the scenario is
sampled; broadcast and motion perturbations are drawn step by step from streams of the run's own
seed, so a run's result never depends on its batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmguard.checks import check_non_negative
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.geometry import nearest_other_distances

__all__ = ["BroadcastChannel", "MotionPerturbation", "Realism", "RobotVariation"]

#: Spawn key of the broadcast stream of a run's seed (the scenario uses the seed itself).
_CHANNEL_STREAM = 1

#: Spawn key of the motion stream of a run's seed.
_MOTION_STREAM = 3

#: Standard normal draws per robot and step of the motion stream (length, heading, floor x/y,
#: first-step x/y, contact x/y, slip x/y) and uniforms (slip or not).
_MOTION_NORMALS = 10


@dataclass(frozen=True)
class Realism:
    """Perturbations of simulated runs; every value 0 (off) by default.

    Args:
        broadcast_noise_std: metres, per axis: Gaussian noise added to every broadcast position.
        broadcast_loss_probability: each broadcast is lost with this probability; the others
            keep the last position they received from that robot.
        broadcast_delay_max: fraction of a step: each broadcast carries the sender's position
            from U(0, max) of a step earlier (rounded to whole control intervals); a spoofed
            claim is sent as claimed.
        speed_limit_spread: relative standard deviation of each robot's speed limit.
        gain_spread: relative standard deviation of each robot's wheel-controller gains.
        weak_wheel_probability: chance that a robot has one weak wheel.
        weak_wheel_factor: (low, high): a weak wheel reaches a factor uniform in this range of
            its desired rate.
        step_length_spread: relative standard deviation of each step's length (the step the
            model drove is scaled by 1 + spread·z).
        heading_error_std_deg: degrees: standard deviation of each step's turn off its course.
        motion_noise_std: metres, per axis: Gaussian noise on where each step ends (the floor
            of wheels and motion capture).
        first_step_noise_std: metres, per axis: extra noise on a run's first step (wheels that
            start from rest, yaw not yet settled).
        contact_noise_std: metres, per axis: extra noise on a step that starts with another
            robot closer than ``contact_distance`` (robots that touch push each other).
        contact_step_spread: relative, per axis: extra noise in proportion to the step's length
            on a step that starts with another robot that close (robots that move near each
            other bump the more, the farther they drive).
        contact_distance: metres between robot centres below which the contact noise adds.
        slip_probability: chance that a step slips: ``slip_std`` of extra noise.
        slip_std: metres, per axis, of a slip (rare large errors: a bump, a tracking glitch).
        robot_step_spread: relative standard deviation of a per-robot factor on every step's
            length, drawn once per run (a robot that always falls short or overshoots).
        robot_heading_std_deg: degrees: standard deviation of a per-robot turn of every step,
            drawn once per run (a robot that always drifts to one side).
        run_noise_spread: log-normal spread of a per-run factor on every motion perturbation
            above (one run, or one lab, is noisier than another); 0: every run alike.

    Example:
        >>> Realism().enabled, Realism(broadcast_noise_std=0.004).enabled
        (False, True)
    """

    broadcast_noise_std: float = 0.0
    broadcast_loss_probability: float = 0.0
    broadcast_delay_max: float = 0.0
    speed_limit_spread: float = 0.0
    gain_spread: float = 0.0
    weak_wheel_probability: float = 0.0
    weak_wheel_factor: tuple[float, float] = (0.8, 0.95)
    step_length_spread: float = 0.0
    heading_error_std_deg: float = 0.0
    motion_noise_std: float = 0.0
    first_step_noise_std: float = 0.0
    contact_noise_std: float = 0.0
    contact_step_spread: float = 0.0
    contact_distance: float = 0.6
    slip_probability: float = 0.0
    slip_std: float = 0.0
    robot_step_spread: float = 0.0
    robot_heading_std_deg: float = 0.0
    run_noise_spread: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "broadcast_noise_std",
            "broadcast_loss_probability",
            "broadcast_delay_max",
            "speed_limit_spread",
            "gain_spread",
            "weak_wheel_probability",
            *_MOTION_FIELDS,
        ):
            check_non_negative(f"realism.{name}", getattr(self, name))
        for name in (
            "broadcast_loss_probability",
            "broadcast_delay_max",
            "weak_wheel_probability",
            "slip_probability",
        ):
            if getattr(self, name) >= 1.0:
                raise ConfigurationError(
                    f"realism.{name}: expected a value below 1, got {getattr(self, name)!r}"
                )
        low, high = self.weak_wheel_factor
        if not 0.0 <= low <= high <= 1.0:
            raise ConfigurationError(
                f"realism.weak_wheel_factor: expected 0 <= low <= high <= 1, got {(low, high)}"
            )
        object.__setattr__(self, "weak_wheel_factor", (float(low), float(high)))

    @property
    def enabled(self) -> bool:
        """Whether any perturbation is on."""
        return self.perturbs_broadcasts or self.varies_robots or self.perturbs_motion

    @property
    def perturbs_motion(self) -> bool:
        """Whether steps land off the model's prediction (see :class:`MotionPerturbation`)."""
        spreads = (
            self.step_length_spread,
            self.heading_error_std_deg,
            self.motion_noise_std,
            self.first_step_noise_std,
            self.contact_noise_std,
            self.contact_step_spread,
            self.slip_probability * self.slip_std,
            self.robot_step_spread,
            self.robot_heading_std_deg,
        )
        return any(value > 0 for value in spreads)

    @property
    def perturbs_broadcasts(self) -> bool:
        """Whether broadcasts are perturbed (noise, loss or delay)."""
        return (
            self.broadcast_noise_std > 0
            or self.broadcast_loss_probability > 0
            or self.broadcast_delay_max > 0
        )

    @property
    def varies_robots(self) -> bool:
        """Whether robots differ from one another."""
        spreads = (self.speed_limit_spread, self.gain_spread, self.weak_wheel_probability)
        return any(value > 0 for value in spreads)


#: The fields of :class:`Realism` that perturb motion.
_MOTION_FIELDS = (
    "step_length_spread",
    "heading_error_std_deg",
    "motion_noise_std",
    "first_step_noise_std",
    "contact_noise_std",
    "contact_step_spread",
    "contact_distance",
    "slip_probability",
    "slip_std",
    "robot_step_spread",
    "robot_heading_std_deg",
    "run_noise_spread",
)


@dataclass(frozen=True)
class RobotVariation:
    """How each robot of one run differs from the model.

    Attributes:
        speed_limit_factors: (N,) float64, multiplies the speed limit.
        gain_scales: (N,) float64, multiplies the wheel-controller gains kp and ki.
        weak_wheels: (N,) int, the weak wheel 0-3, or -1 for none.
        weak_wheel_factors: (N,) float64, the weak wheel's factor on its desired rate (NaN: none).
    """

    speed_limit_factors: NDArray[np.float64]
    gain_scales: NDArray[np.float64]
    weak_wheels: NDArray[np.int64]
    weak_wheel_factors: NDArray[np.float64]

    @classmethod
    def none(cls, n_robots: int) -> RobotVariation:
        """N robots exactly as the model.

        Example:
            >>> RobotVariation.none(2).gain_scales.tolist()
            [1.0, 1.0]
        """
        return cls(
            np.ones(n_robots), np.ones(n_robots), np.full(n_robots, -1), np.full(n_robots, np.nan)
        )

    @classmethod
    def sample(cls, rng: np.random.Generator, n_robots: int, realism: Realism) -> RobotVariation:
        """Draw N robots' differences (always the same number of draws, so adding a
        perturbation does not change the others' values).

        Example:
            >>> rng = np.random.default_rng(0)
            >>> variation = RobotVariation.sample(rng, 3, Realism(gain_spread=0.1))
            >>> bool(np.all(variation.gain_scales != 1.0)), variation.weak_wheels.tolist()
            (True, [-1, -1, -1])
        """
        speed, gain = rng.standard_normal((2, n_robots))
        weak, wheel, factor = rng.uniform(size=(3, n_robots))
        has_weak = weak < realism.weak_wheel_probability
        low, high = realism.weak_wheel_factor
        return cls(
            speed_limit_factors=np.clip(1.0 + realism.speed_limit_spread * speed, 0.5, 1.5),
            gain_scales=np.clip(1.0 + realism.gain_spread * gain, 0.2, 5.0),
            weak_wheels=np.where(has_weak, np.minimum((wheel * 4).astype(np.int64), 3), -1),
            weak_wheel_factors=np.where(has_weak, low + (high - low) * factor, np.nan),
        )


class BroadcastChannel:
    """Delivers broadcasts with noise, delay and loss, one random stream per run.

    Args:
        realism: the perturbations.
        seeds: the runs' seeds.
        n_robots: (R,) robots per run.
        control_intervals_per_step: to turn the delay fraction into control intervals.

    Raises:
        InputError: broadcasts are perturbed but a run has no seed.
    """

    def __init__(
        self,
        realism: Realism,
        seeds: list[int | None],
        n_robots: NDArray[np.int64],
        control_intervals_per_step: int,
    ) -> None:
        if realism.perturbs_broadcasts and any(seed is None for seed in seeds):
            raise InputError(
                "scenarios need a seed when broadcasts are perturbed: use Scenario.sample or "
                "give seed="
            )
        self.realism = realism
        self.n_robots = n_robots
        self.intervals = control_intervals_per_step
        self.streams = [
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_CHANNEL_STREAM,)))
            if realism.perturbs_broadcasts
            else None
            for seed in seeds
        ]

    def transmit(
        self,
        rows: NDArray[np.int64],
        sent: NDArray[np.float64],
        claimed: NDArray[np.bool_],
        interval_positions: NDArray[np.float64] | None,
        last_received: NDArray[np.float64] | None,
    ) -> NDArray[np.float64]:
        """What the swarm receives at a step boundary.

        Args:
            rows: (K,) the runs concerned.
            sent: (K, N, 2) float64, metres: what each robot broadcast.
            claimed: (K, N) bool: broadcasts a robot claims rather than measures (a spoofer's
                lie): sent as claimed, never delayed along the robot's motion.
            interval_positions: (K, I + 1, N, 2) float64, metres: true positions at every
                control interval of the step that just ended (None at the first boundary).
            last_received: (K, N, 2) float64: the previous boundary's deliveries (None at the
                first boundary, where nothing is lost).

        Returns:
            (K, N, 2) float64, metres.
        """
        if not self.realism.perturbs_broadcasts:
            return sent
        noise = np.zeros_like(sent)
        delay = np.zeros(sent.shape[:2], dtype=np.int64)
        lost = np.zeros(sent.shape[:2], dtype=bool)
        for k, run in enumerate(rows):
            n = int(self.n_robots[run])
            stream = self.streams[run]
            noise[k, :n] = stream.standard_normal((n, 2))
            delay[k, :n] = np.rint(
                stream.uniform(size=n) * self.realism.broadcast_delay_max * self.intervals
            )
            lost[k, :n] = stream.uniform(size=n) < self.realism.broadcast_loss_probability
        received = sent.copy()
        if interval_positions is not None:
            honest = ~claimed
            index = (self.intervals - delay)[:, None, :, None]
            delayed = np.take_along_axis(interval_positions, index, axis=1)[:, 0]
            received = np.where(honest[..., None], delayed, received)
        received = received + self.realism.broadcast_noise_std * noise
        if last_received is not None:
            received = np.where(lost[..., None], last_received, received)
        return received


class MotionPerturbation:
    """Moves where each step of the model ends, as real robots land off the prediction.

    A robot that the model drove by d during a step instead ends at

        start + (1 + f·(ℓ·z₁ + b)) R(f·(θ·z₂ + c)) d + f·σ·(z₃, z₄)

    where ℓ is ``step_length_spread``, θ ``heading_error_std_deg``, b and c the robot's own
    step-length and heading biases (``robot_step_spread · z``, ``robot_heading_std_deg · z``,
    drawn once per run), f the run's noise factor (``exp(run_noise_spread · z)``, z clipped to
    ±2, one draw per run) and σ² the sum of the variances that
    apply: ``motion_noise_std``² always, ``first_step_noise_std``² on step 0,
    ``contact_noise_std``² + (``contact_step_spread``·|d|)² when another robot was within
    ``contact_distance`` at the start of the step, ``slip_std``² with probability
    ``slip_probability``. Every robot of every step uses a
    fixed number of draws from its run's own stream, so a run's result never depends on its
    batch, and turning one perturbation on does not change the draws of the others.

    Args:
        realism: the perturbations.
        seeds: the runs' seeds.
        n_robots: (R,) robots per run.

    Raises:
        InputError: motion is perturbed but a run has no seed.

    Example:
        >>> motion = MotionPerturbation(Realism(motion_noise_std=0.01), [0], np.array([2]))
        >>> start = np.array([[[0.0, 0.0], [3.0, 0.0]]])
        >>> moved = motion.perturb(np.array([0]), 0, start, start + [1.0, 0.0],
        ...                        np.ones((1, 2), bool))
        >>> bool(np.all(np.abs(moved - start - [1.0, 0.0]) < 0.05)), bool(np.all(moved != 1.0))
        (True, True)
    """

    def __init__(
        self, realism: Realism, seeds: list[int | None], n_robots: NDArray[np.int64]
    ) -> None:
        if realism.perturbs_motion and any(seed is None for seed in seeds):
            raise InputError(
                "scenarios need a seed when motion is perturbed: use Scenario.sample or give seed="
            )
        self.realism = realism
        self.n_robots = n_robots
        self.streams = [
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_MOTION_STREAM,)))
            if realism.perturbs_motion
            else None
            for seed in seeds
        ]
        width = int(np.max(n_robots, initial=0))
        self.run_factors = np.ones(len(seeds))
        self.robot_biases = np.zeros((len(seeds), width, 2))
        for run, stream in enumerate(self.streams):
            if stream is None:
                continue
            self.run_factors[run] = np.exp(
                realism.run_noise_spread * np.clip(stream.standard_normal(), -2.0, 2.0)
            )
            n = int(n_robots[run])
            self.robot_biases[run, :n] = stream.standard_normal((n, 2)) * [
                realism.robot_step_spread,
                np.radians(realism.robot_heading_std_deg),
            ]

    def perturb(
        self,
        rows: NDArray[np.int64],
        step: int,
        start: NDArray[np.float64],
        end: NDArray[np.float64],
        present: NDArray[np.bool_],
    ) -> NDArray[np.float64]:
        """Where the robots of runs ``rows`` really end the step ``step``.

        Args:
            rows: (K,) the runs concerned.
            step: the step's index (0 = the run's first).
            start: (K, N, 2) float64, metres: true positions at the start of the step.
            end: (K, N, 2) float64, metres: where the model's dynamics ended it.
            present: (K, N) bool: real robots (padding is left as it is).

        Returns:
            (K, N, 2) float64, metres.
        """
        if not self.realism.perturbs_motion:
            return end
        realism = self.realism
        width = start.shape[1]
        normals = np.zeros((len(rows), width, _MOTION_NORMALS))
        slips = np.ones((len(rows), width))
        for k, run in enumerate(rows):
            n = int(self.n_robots[run])
            stream = self.streams[run]
            normals[k, :n] = stream.standard_normal((n, _MOTION_NORMALS))
            slips[k, :n] = stream.uniform(size=n)
        factor = self.run_factors[rows][:, None]
        biases = self.robot_biases[rows, :width]
        length = 1.0 + factor * (realism.step_length_spread * normals[..., 0] + biases[..., 0])
        turn = factor * (
            np.radians(realism.heading_error_std_deg) * normals[..., 1] + biases[..., 1]
        )
        drive = end - start
        cos, sin = np.cos(turn), np.sin(turn)
        turned = np.stack(
            [cos * drive[..., 0] - sin * drive[..., 1], sin * drive[..., 0] + cos * drive[..., 1]],
            axis=-1,
        )
        noise = realism.motion_noise_std * normals[..., 2:4]
        if step == 0:
            noise = noise + realism.first_step_noise_std * normals[..., 4:6]
        close = nearest_other_distances(start, present) < realism.contact_distance
        contact = np.hypot(
            realism.contact_noise_std, realism.contact_step_spread * np.hypot(*drive.T).T
        )
        noise = noise + np.where(close, contact, 0.0)[..., None] * normals[..., 6:8]
        slipped = slips < realism.slip_probability
        noise = noise + np.where(slipped, realism.slip_std, 0.0)[..., None] * normals[..., 8:10]
        moved = start + length[..., None] * turned + factor[..., None] * noise
        return np.where(present[..., None], moved, end)
