"""Realism perturbations: off by default, each doing what it says, reproducible and batch-free."""

from __future__ import annotations

import numpy as np
import pytest

from swarmguard.behaviours import Normal, Spoofing
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.geometry import ConvexPolygon, cell_centroids, voronoi_cells
from swarmguard.simulation import Scenario, SimulationConfig, random_polygon, simulate
from swarmguard.simulation.realism import MotionPerturbation, Realism, RobotVariation

AREA = ConvexPolygon([[0.0, 0.0], [12.0, 0.0], [12.0, 9.0], [0.0, 9.0]])


def normal_runs(realism: Realism, n_runs: int = 4, dynamics: str = "kinematic", steps: int = 8):
    scenarios = [Scenario.sample(AREA, 8, seed=seed, realism=realism) for seed in range(n_runs)]
    config = SimulationConfig(dynamics=dynamics, max_steps=steps, realism=realism)
    return simulate(scenarios, config)


def test_default_realism_changes_nothing() -> None:
    plain = simulate(
        [Scenario.sample(AREA, 8, seed=0)], SimulationConfig(dynamics="kinematic", max_steps=8)
    )
    perturbed = normal_runs(Realism(), n_runs=1)
    np.testing.assert_array_equal(plain.broadcast_positions, perturbed.broadcast_positions)


def test_broadcast_noise_has_the_stated_spread_and_leaves_the_truth_alone() -> None:
    result = normal_runs(Realism(broadcast_noise_std=0.01), n_runs=6)
    error = (result.broadcast_positions - result.true_positions).reshape(-1, 2)
    error = error[np.isfinite(error[:, 0])]
    assert len(error) > 300
    np.testing.assert_allclose(error.std(axis=0), 0.01, rtol=0.15)
    np.testing.assert_allclose(error.mean(axis=0), 0.0, atol=0.003)


def test_lost_broadcasts_repeat_the_last_received_position() -> None:
    result = normal_runs(Realism(broadcast_loss_probability=0.5), n_runs=2)
    run = result.run(0)
    repeated = np.all(run.broadcast_positions[1:] == run.broadcast_positions[:-1], axis=-1)
    moved = np.hypot(*np.diff(run.true_positions, axis=0).transpose(2, 0, 1)) > 1e-6
    assert np.sum(repeated & moved) >= 5
    assert np.sum(~repeated & moved) >= 5


def test_delayed_broadcasts_lag_behind_the_truth() -> None:
    result = normal_runs(Realism(broadcast_delay_max=0.9), n_runs=2)
    run = result.run(0)
    lag = np.hypot(*(run.broadcast_positions[1:] - run.true_positions[1:]).transpose(2, 0, 1))
    step = np.hypot(*np.diff(run.true_positions, axis=0).transpose(2, 0, 1))
    assert np.any(lag > 1e-3)
    assert np.all(lag <= step + 1e-9)  # never further back than the start of the step
    np.testing.assert_array_equal(run.broadcast_positions[0], run.true_positions[0])


def test_a_spoofed_claim_is_not_delayed() -> None:
    realism = Realism(broadcast_delay_max=0.9)
    scenario = Scenario.sample(AREA, [Normal(), Normal(), Spoofing()], seed=3, realism=realism)
    config = SimulationConfig(dynamics="kinematic", max_steps=3, realism=realism)
    run = simulate([scenario], config).run(0)
    sites = run.broadcast_positions[0][None]
    claim = cell_centroids(voronoi_cells(sites, AREA.vertices), sites)[0, 2]
    np.testing.assert_array_equal(run.broadcast_positions[1, 2], claim)
    assert not np.allclose(run.broadcast_positions[1, 2], run.true_positions[1, 2])


def test_per_robot_speed_limits_bound_each_robots_steps() -> None:
    realism = Realism(speed_limit_spread=0.2)
    result = normal_runs(realism, n_runs=3)
    for index in range(3):
        run = result.run(index)
        limits = 1.2 * run.scenario.variation.speed_limit_factors
        assert np.all(np.abs(run.actions).max(axis=(0, 2)) <= limits + 1e-12)
        assert len(np.unique(limits)) == 8


def test_gain_spread_and_weak_wheels_change_the_hera_motion() -> None:
    realism = Realism(gain_spread=0.3, weak_wheel_probability=0.5)
    scenario = Scenario.sample(AREA, 8, seed=1, realism=realism)
    assert np.any(scenario.variation.weak_wheels >= 0)
    plain = Scenario(scenario.polygon, scenario.start_positions, scenario.behaviours)
    varied_run, plain_run = simulate([scenario, plain], SimulationConfig(max_steps=3)).runs()
    assert not np.allclose(varied_run.true_positions, plain_run.true_positions, atol=1e-3)


def test_realistic_runs_are_reproducible_and_independent_of_their_batch() -> None:
    realism = Realism(
        broadcast_noise_std=0.004,
        broadcast_loss_probability=0.05,
        broadcast_delay_max=0.2,
        speed_limit_spread=0.05,
        gain_spread=0.1,
        weak_wheel_probability=0.2,
    )
    rng = np.random.default_rng(0)
    scenarios = [
        Scenario.sample(random_polygon(rng, n), n, seed=seed, realism=realism)
        for seed, n in enumerate((4, 9))
    ]
    config = SimulationConfig(max_steps=5, realism=realism)
    batch = simulate(scenarios, config)
    again = simulate(scenarios, config)
    alone = simulate(scenarios[1:], config)
    np.testing.assert_array_equal(batch.broadcast_positions, again.broadcast_positions)
    np.testing.assert_array_equal(
        batch.run(1).broadcast_positions, alone.run(0).broadcast_positions
    )


def test_perturbed_broadcasts_need_a_seed() -> None:
    scenario = Scenario(AREA, [[1.0, 1.0], [2.0, 2.0]], [Normal(), Normal()])
    with pytest.raises(InputError, match="seed"):
        simulate([scenario], SimulationConfig(realism=Realism(broadcast_noise_std=0.01)))


@pytest.mark.parametrize(
    ("settings", "field"),
    [
        ({"broadcast_noise_std": -1.0}, "broadcast_noise_std"),
        ({"broadcast_loss_probability": 1.0}, "broadcast_loss_probability"),
        ({"weak_wheel_factor": (0.9, 0.5)}, "weak_wheel_factor"),
        ({"gain_spread": float("inf")}, "gain_spread"),
    ],
)
def test_bad_realism_is_rejected(settings: dict, field: str) -> None:
    with pytest.raises(ConfigurationError, match=field):
        Realism(**settings)


def test_variation_draws_do_not_depend_on_which_perturbations_are_on() -> None:
    both = RobotVariation.sample(np.random.default_rng(4), 5, Realism(0, 0, 0, 0.1, 0.1))
    gains_only = RobotVariation.sample(np.random.default_rng(4), 5, Realism(gain_spread=0.1))
    np.testing.assert_array_equal(both.gain_scales, gains_only.gain_scales)


def _one_step(realism: Realism, n_runs: int = 40, start_gap: float = 2.0):
    """Robots far apart driven for one step, with and without ``realism``: (plain, perturbed)
    true positions after the step, as (runs × robots, 2) arrays."""
    starts = [[2.0, 2.0], [2.0 + start_gap, 2.0], [2.0, 2.0 + start_gap]]
    scenarios = [
        Scenario.sample(AREA, 3, seed=seed, start_positions=starts, realism=realism)
        for seed in range(n_runs)
    ]
    results = [
        simulate(scenarios, SimulationConfig(dynamics="kinematic", max_steps=2, realism=r))
        for r in (Realism(), realism)
    ]
    return [result.true_positions[:, 1].reshape(-1, 2) for result in results], [
        result.true_positions[:, 2].reshape(-1, 2) for result in results
    ]


def test_motion_noise_has_the_stated_spread_on_every_step() -> None:
    (plain, perturbed), _ = _one_step(Realism(motion_noise_std=0.01), n_runs=200)
    error = perturbed - plain
    np.testing.assert_allclose(error.std(axis=0), 0.01, rtol=0.12)
    np.testing.assert_allclose(error.mean(axis=0), 0.0, atol=0.002)


def test_first_step_noise_moves_only_the_first_step() -> None:
    realism = Realism(first_step_noise_std=0.05)
    (plain, perturbed), _ = _one_step(realism, n_runs=100)
    assert np.std(perturbed - plain) > 0.03
    motion = MotionPerturbation(realism, [0, 1], np.array([3, 3]))
    start = np.zeros((2, 3, 2)) + np.array([[[0.0], [2.0], [4.0]]])
    end = start + 0.5
    present = np.ones((2, 3), bool)
    assert np.all(motion.perturb(np.arange(2), 0, start, end, present) != end)
    np.testing.assert_array_equal(motion.perturb(np.arange(2), 1, start, end, present), end)


def test_contact_noise_needs_a_neighbour_within_the_contact_distance() -> None:
    realism = Realism(contact_noise_std=0.05, contact_distance=0.6)
    (plain, perturbed), _ = _one_step(realism, n_runs=50, start_gap=2.0)
    np.testing.assert_array_equal(perturbed, plain)
    (plain, perturbed), _ = _one_step(realism, n_runs=50, start_gap=0.3)
    assert np.std(perturbed - plain) > 0.03


def test_step_length_and_heading_errors_scale_with_the_step() -> None:
    (plain, perturbed), _ = _one_step(
        Realism(step_length_spread=0.1, heading_error_std_deg=5.0), n_runs=200
    )
    start = np.tile([[2.0, 2.0], [4.0, 2.0], [2.0, 4.0]], (200, 1))
    drive, real = plain - start, perturbed - start
    ratio = np.linalg.norm(real, axis=1) / np.linalg.norm(drive, axis=1)
    turn = np.degrees(
        np.arctan2(
            drive[:, 0] * real[:, 1] - drive[:, 1] * real[:, 0], np.sum(drive * real, axis=1)
        )
    )
    assert 0.08 < ratio.std() < 0.12 and abs(ratio.mean() - 1) < 0.02
    assert 4.0 < turn.std() < 6.0


def test_slips_happen_at_the_stated_rate() -> None:
    (plain, perturbed), _ = _one_step(Realism(slip_probability=0.2, slip_std=0.1), n_runs=300)
    moved = np.linalg.norm(perturbed - plain, axis=1) > 0
    assert 0.15 < moved.mean() < 0.25


def test_run_noise_spread_makes_some_runs_noisier_than_others() -> None:
    realism = Realism(motion_noise_std=0.01, run_noise_spread=1.0)
    (plain, perturbed), _ = _one_step(realism, n_runs=60)
    per_run = np.linalg.norm(perturbed - plain, axis=1).reshape(60, 3).mean(axis=1)
    assert per_run.max() / per_run.min() > 5


def test_motion_perturbations_do_not_depend_on_the_batch() -> None:
    realism = Realism(motion_noise_std=0.01, slip_probability=0.1, slip_std=0.05)
    scenarios = [
        Scenario.sample(AREA, n, seed=seed, realism=realism) for seed, n in ((0, 4), (1, 7), (2, 5))
    ]
    config = SimulationConfig(dynamics="hera", max_steps=4, realism=realism)
    together = simulate(scenarios, config)
    alone = simulate(scenarios[1:2], config)
    np.testing.assert_array_equal(
        together.broadcast_positions[1, :, :7], alone.broadcast_positions[0]
    )


@pytest.mark.parametrize(
    "field, value",
    [("motion_noise_std", -0.1), ("slip_probability", 1.0), ("run_noise_spread", -1.0)],
)
def test_bad_motion_perturbations_are_refused(field: str, value: float) -> None:
    with pytest.raises(ConfigurationError, match=field):
        Realism(**{field: value})


def test_perturbed_motion_needs_seeds() -> None:
    realism = Realism(motion_noise_std=0.01)
    scenario = Scenario(AREA, [[1.0, 1.0], [3.0, 3.0]], [Normal(), Normal()])
    with pytest.raises(InputError, match="seed"):
        simulate([scenario], SimulationConfig(dynamics="kinematic", max_steps=2, realism=realism))


def test_robot_biases_persist_over_a_robots_steps() -> None:
    realism = Realism(robot_step_spread=0.1, robot_heading_std_deg=5.0)
    motion = MotionPerturbation(realism, list(range(50)), np.full(50, 3))
    start = np.zeros((50, 3, 2)) + np.array([[[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]]])
    end = start + np.array([1.0, 0.0])
    present = np.ones((50, 3), bool)
    first = motion.perturb(np.arange(50), 1, start, end, present) - start
    second = motion.perturb(np.arange(50), 2, start, end, present) - start
    np.testing.assert_allclose(first, second)  # no per-step spread: the same bias every step
    lengths = np.linalg.norm(first, axis=-1)
    assert 0.07 < lengths.std() < 0.13
    turns = np.degrees(np.arctan2(first[..., 1], first[..., 0]))
    assert 3.5 < turns.std() < 6.5
