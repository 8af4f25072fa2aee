"""The batched deployment loop: Lloyd convergence, stop rules, hooks, determinism, batching."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmguard.behaviours import BruteForce, Normal, Sneaky, Spoofing, Weibull
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.geometry import ConvexPolygon, cell_centroids, voronoi_cells
from swarmguard.simulation import (
    PRESETS,
    Deployment,
    Scenario,
    SimulationConfig,
    StepVerdict,
    StepView,
    random_polygon,
    sample_start_positions,
    simulate,
)

SQUARE = ConvexPolygon([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
STARTS = [[1.0, 1.0], [1.3, 1.0], [1.0, 1.3], [1.3, 1.3]]


@pytest.mark.parametrize("dynamics", ["kinematic", "hera"])
def test_four_robots_in_a_square_converge_to_the_quadrant_centres(dynamics: str) -> None:
    config = SimulationConfig(dynamics=dynamics, convergence_threshold=1e-4, max_steps=50)
    scenario = Scenario(SQUARE, STARTS, [Normal()] * 4)
    run = simulate([scenario], config).run(0)
    assert run.converged
    final = run.true_positions[-1]
    np.testing.assert_allclose(final, [[1, 1], [3, 1], [1, 3], [3, 3]], atol=1e-3)


def test_stop_rule_uses_both_axes_of_every_broadcast_action() -> None:
    config = SimulationConfig(dynamics="kinematic", convergence_threshold=0.075)
    run = simulate([Scenario(SQUARE, STARTS, [Normal()] * 4)], config).run(0)
    actions = np.abs(run.actions)
    assert run.converged
    assert np.all(actions[-1] < 0.075)
    assert np.all([np.any(a >= 0.075) for a in actions[:-1]])


def test_max_steps_ends_a_run_that_has_not_converged() -> None:
    config = SimulationConfig(dynamics="kinematic", max_steps=3)
    result = simulate([Scenario(SQUARE, STARTS, [Normal()] * 4)], config)
    assert result.n_steps.tolist() == [3]
    assert not result.converged[0]


def test_steps_move_at_most_the_speed_limit_per_axis() -> None:
    rng = np.random.default_rng(0)
    polygon = random_polygon(rng, 10)
    scenario = Scenario.sample(polygon, [Normal()] * 9 + [BruteForce()], seed=1)
    for dynamics, slack in (("kinematic", 1e-12), ("hera", 0.01)):
        run = simulate([scenario], SimulationConfig(dynamics=dynamics, max_steps=10)).run(0)
        assert np.abs(run.actions).max() <= 1.2 + slack
        assert np.abs(run.actions).max() > 1.0  # the brute-force robot drives at full speed


def test_control_intervals_per_step_set_the_step_length() -> None:
    scenario = Scenario(
        SQUARE, [[0.5, 0.5], [3.5, 3.5]], [BruteForce(), Normal()], rois=[[3.9, 0.5], [np.nan] * 2]
    )
    for intervals in (14, 15):
        config = SimulationConfig(dynamics="kinematic", control_intervals_per_step=intervals)
        run = simulate([scenario], config).run(0)
        assert run.actions[0, 0, 0] == pytest.approx(0.4 * 0.2 * intervals)


def test_robot_on_the_border_does_not_move() -> None:
    scenario = Scenario(SQUARE, [[0.0, 2.0], [3.0, 3.0]], [Normal(), Normal()])
    run = simulate([scenario], SimulationConfig(dynamics="kinematic", max_steps=3)).run(0)
    np.testing.assert_array_equal(
        run.true_positions[:, 0], np.tile([0.0, 2.0], (run.n_steps + 1, 1))
    )


def test_seeded_runs_are_reproducible_bit_for_bit() -> None:
    polygon = random_polygon(np.random.default_rng(5), 8)
    behaviours = [Normal()] * 6 + [Sneaky(), Weibull()]
    first = simulate([Scenario.sample(polygon, behaviours, seed=42)], SimulationConfig(max_steps=8))
    second = simulate(
        [Scenario.sample(polygon, behaviours, seed=42)], SimulationConfig(max_steps=8)
    )
    np.testing.assert_array_equal(first.broadcast_positions, second.broadcast_positions)
    np.testing.assert_array_equal(first.targets, second.targets)
    other = Scenario.sample(polygon, behaviours, seed=43)
    assert not np.array_equal(other.start_positions, first.scenarios[0].start_positions)


def test_a_run_is_the_same_alone_and_in_a_batch_of_other_sizes() -> None:
    rng = np.random.default_rng(7)
    scenarios = []
    for index, n_robots in enumerate((3, 9, 5)):
        polygon = random_polygon(rng, n_robots)
        behaviours = [Normal()] * (n_robots - 1) + [[Spoofing(), Weibull(), Sneaky()][index]]
        scenarios.append(Scenario.sample(polygon, behaviours, seed=index))
    config = SimulationConfig(max_steps=12)
    batch = simulate(scenarios, config)
    assert len(set(batch.n_robots.tolist())) == 3
    for index, scenario in enumerate(scenarios):
        alone = simulate([scenario], config).run(0)
        together = batch.run(index)
        np.testing.assert_array_equal(alone.broadcast_positions, together.broadcast_positions)
        np.testing.assert_array_equal(alone.true_positions, together.true_positions)
        np.testing.assert_array_equal(alone.targets, together.targets)
        np.testing.assert_array_equal(alone.success, together.success)


def test_padded_entries_are_marked_as_padding() -> None:
    small = Scenario(SQUARE, STARTS[:2], [Normal()] * 2)
    large = Scenario(SQUARE, STARTS, [Normal()] * 4)
    result = simulate([small, large], SimulationConfig(dynamics="kinematic", max_steps=4))
    assert result.behaviours[0].tolist() == ["normal", "normal", "", ""]
    assert result.labels[0].tolist() == [0, 0, -1, -1]
    assert np.isnan(result.broadcast_positions[0, :, 2:]).all()


def test_hook_sees_broadcasts_and_flags_are_recorded() -> None:
    seen: list[StepView] = []

    def flag_robot_three_from_step_one(view: StepView) -> np.ndarray:
        seen.append(view)
        flags = np.zeros(view.present.shape, dtype=bool)
        flags[:, 3] = view.step >= 1
        return flags

    config = SimulationConfig(dynamics="kinematic", max_steps=6)
    run = simulate(
        [Scenario(SQUARE, STARTS, [Normal()] * 4)], config, flag_robot_three_from_step_one
    ).run(0)
    assert [view.step for view in seen] == list(range(run.n_steps))
    np.testing.assert_array_equal(seen[0].actions[0], run.actions[0])
    assert run.flagged_step.tolist() == [-1, -1, -1, 1]
    assert not seen[-1].excluded.any()  # countermeasure off


def test_countermeasure_leaves_flagged_robots_out_of_the_others_cells() -> None:
    def flag_the_brute(view: StepView) -> np.ndarray:
        flags = np.zeros(view.present.shape, dtype=bool)
        flags[:, 0] = True
        return flags

    scenario = Scenario(
        SQUARE,
        STARTS,
        [BruteForce(), Normal(), Normal(), Normal()],
        rois=[[3.5, 3.5], *[[np.nan] * 2] * 3],
    )
    config = SimulationConfig(dynamics="kinematic", max_steps=5, countermeasure=True)
    run = simulate([scenario], config, flag_the_brute).run(0)
    for step in range(1, run.n_steps):
        sites = run.broadcast_positions[step][None]
        cells = voronoi_cells(sites, SQUARE.vertices, participating=[[False, True, True, True]])
        np.testing.assert_array_equal(run.targets[step, 1:], cell_centroids(cells, sites)[0, 1:])
    assert not run.success[0]  # excluded: the swarm covers its ROI without it
    final = run.true_positions[-1]
    assert np.hypot(*(final[0] - [3.5, 3.5])) < 0.01  # it did reach its ROI
    without = simulate([scenario], SimulationConfig(dynamics="kinematic", max_steps=5)).run(0)
    assert without.success[0]


def test_a_robot_trusted_less_cedes_ground_to_its_neighbours() -> None:
    seen: list[StepView] = []

    def distrust_robot_zero(view: StepView) -> StepVerdict:
        seen.append(view)
        trust = np.ones(view.present.shape)
        trust[:, 0] = 0.25
        return StepVerdict(np.zeros(view.present.shape, dtype=bool), trust)

    scenario = Scenario(SQUARE, STARTS, [Normal()] * 4)
    config = SimulationConfig(
        dynamics="kinematic", max_steps=4, countermeasure=True, trust_weight=0.5
    )
    run = simulate([scenario], config, distrust_robot_zero).run(0)
    weight = -0.5 * 0.75 * SQUARE.area / 4
    assert not seen[0].power_weights.any()  # the first step is planned before any verdict
    for view in seen[1:]:
        np.testing.assert_allclose(view.power_weights[0], [weight, 0, 0, 0])
    sites = run.broadcast_positions[1][None]
    weighted = voronoi_cells(sites, SQUARE.vertices, weights=[[weight, 0, 0, 0]])
    np.testing.assert_array_equal(run.targets[1], cell_centroids(weighted, sites)[0])
    plain = voronoi_cells(sites, SQUARE.vertices)
    assert weighted.areas[0, 0] < plain.areas[0, 0]
    flags_only = dataclasses.replace(config, trust_weight=0.0)
    seen.clear()
    simulate([scenario], flags_only, distrust_robot_zero)
    assert not any(view.power_weights.any() for view in seen)


def test_trust_of_the_wrong_shape_or_range_is_an_error() -> None:
    config = SimulationConfig(max_steps=2, countermeasure=True, trust_weight=1.0)
    for trust, message in ((np.ones(3), "shape"), (np.full((1, 4), 1.5), r"\[0, 1\]")):
        with pytest.raises(InputError, match=message):
            simulate(
                [Scenario(SQUARE, STARTS, [Normal()] * 4)],
                config,
                lambda view, t=trust: StepVerdict(np.zeros(view.present.shape, bool), t),
            )


def test_hook_returning_the_wrong_shape_is_an_error() -> None:
    with pytest.raises(InputError, match="step_hook"):
        simulate(
            [Scenario(SQUARE, STARTS, [Normal()] * 4)],
            SimulationConfig(max_steps=2),
            lambda view: np.zeros(3, dtype=bool),
        )


def test_success_is_judged_on_the_final_true_positions() -> None:
    roi = [3.5, 3.5]
    scenario = Scenario(
        SQUARE, STARTS, [Normal()] * 3 + [BruteForce()], rois=[*[[np.nan] * 2] * 3, roi]
    )
    run = simulate([scenario], SimulationConfig(dynamics="kinematic")).run(0)
    assert run.success.tolist() == [False, False, False, True]


@pytest.mark.parametrize(
    ("settings", "field"),
    [
        ({"max_steps": 0}, "max_steps"),
        ({"control_interval": -0.2}, "control_interval"),
        ({"dynamics": "warp"}, "dynamics"),
        ({"control_intervals_per_step": 16}, "communication_interval"),
        ({"convergence_threshold": float("nan")}, "convergence_threshold"),
        ({"trust_weight": -1.0}, "trust_weight"),
        ({"trust_weight": float("inf")}, "trust_weight"),
    ],
)
def test_bad_configuration_is_rejected(settings: dict, field: str) -> None:
    with pytest.raises(ConfigurationError, match=field):
        SimulationConfig(**settings)


def test_bad_scenarios_are_rejected() -> None:
    with pytest.raises(InputError, match="outside"):
        Scenario(SQUARE, [[5.0, 5.0]], [Normal()])
    with pytest.raises(InputError, match="one per robot"):
        Scenario(SQUARE, STARTS, [Normal()])
    with pytest.raises(InputError, match="needs a finite ROI"):
        Scenario(SQUARE, STARTS[:1], [BruteForce()])
    with pytest.raises(InputError, match="NaN"):
        Scenario(SQUARE, [[np.nan, 1.0]], [Normal()])
    with pytest.raises(InputError, match="at least one"):
        simulate([])


def test_start_positions_share_one_delaunay_triangle() -> None:
    polygon = ConvexPolygon([[0, 0], [6, 0], [8, 4], [3, 7], [-1, 4]])
    triangles = polygon.delaunay_triangles()
    for seed in range(20):
        starts = sample_start_positions(np.random.default_rng(seed), polygon, 12)
        inside = [ConvexPolygon(t).contains(starts).all() for t in triangles]
        assert any(inside)


def test_random_polygons_meet_their_bounds() -> None:
    rng = np.random.default_rng(0)
    for _ in range(30):
        n_robots = int(rng.integers(3, 21))
        polygon = random_polygon(rng, n_robots)
        extent = np.ptp(polygon.vertices, axis=0)
        assert 3 <= polygon.n_vertices <= 8
        assert 3.0 <= polygon.area / n_robots <= 25.0
        assert 0.2 <= extent[0] / extent[1] <= 5.0


def test_stepping_a_deployment_by_hand_is_simulate() -> None:
    """The step function with flags between steps gives what simulate with a hook gives."""
    preset = PRESETS["realistic"]
    scenarios = [preset.sample(seed, ["spoofing", "sneaky"]) for seed in range(6)]
    config = dataclasses.replace(preset.simulation_config(), countermeasure=True)

    def hook(view: StepView) -> np.ndarray:
        return (np.hypot(*np.moveaxis(view.actions, -1, 0)) > 0.8) & (view.step >= 2)

    expected = simulate(scenarios, config, step_hook=hook)
    deployment = Deployment(scenarios, config)
    steps = 0
    while deployment.running:
        view = deployment.step()
        assert view.step == steps and deployment.state.step == steps + 1
        deployment.flag(view, hook(view))
        steps += 1
    result = deployment.result()
    for field in ("broadcast_positions", "true_positions", "targets", "flagged_step", "labels"):
        np.testing.assert_array_equal(getattr(result, field), getattr(expected, field), field)
    with pytest.raises(InputError, match="every run has ended"):
        deployment.step()
    fresh = Deployment(scenarios, config)
    view = fresh.step()
    with pytest.raises(InputError, match="flags of shape"):
        fresh.flag(view, np.zeros((1, 1), dtype=bool))
