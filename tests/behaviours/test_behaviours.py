"""Each behaviour's defining trait, in short simulated runs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from swarmguard.behaviours import (
    BEHAVIOURS,
    AggressiveWeibull,
    Behaviour,
    Broadcast,
    BroadcastContext,
    BruteForce,
    LaggingWheel,
    Normal,
    PlanContext,
    Sneaky,
    Spoofing,
    Stopped,
    Weibull,
    behaviour_from_name,
)
from swarmguard.behaviours.sampling import uniform_in_polygon, uniform_in_reach
from swarmguard.errors import ConfigurationError
from swarmguard.geometry import (
    ConvexPolygon,
    cell_centroids,
    polygon_area_centroid,
    voronoi_cells,
)
from swarmguard.simulation import Realism, RunRecord, Scenario, SimulationConfig, simulate

AREA = ConvexPolygon([[0.0, 0.0], [12.0, 0.0], [12.0, 9.0], [0.0, 9.0]])
KINEMATIC = SimulationConfig(dynamics="kinematic")


def run_with(behaviour: Behaviour, seed: int = 0, n_normal: int = 5, **config: object) -> RunRecord:
    scenario = Scenario.sample(AREA, [*[Normal()] * n_normal, behaviour], seed=seed)
    settings = SimulationConfig(**{"dynamics": "kinematic", **config})
    return simulate([scenario], settings).run(0)


def test_normal_robots_drive_to_their_cell_centroids() -> None:
    run = run_with(Normal())
    for step in range(run.n_steps):
        cells = voronoi_cells(run.broadcast_positions[step][None], AREA.vertices)
        centroids = cell_centroids(cells, run.broadcast_positions[step][None])[0]
        np.testing.assert_array_equal(run.targets[step], centroids)
    np.testing.assert_array_equal(run.broadcast_positions, run.true_positions)


def test_brute_force_charges_to_its_roi() -> None:
    run = run_with(BruteForce(), seed=2)
    roi = run.scenario.rois[-1]
    np.testing.assert_array_equal(run.targets[:, -1], np.broadcast_to(roi, (run.n_steps, 2)))
    assert np.hypot(*(run.true_positions[-1, -1] - roi)) < 1e-9
    assert run.success[-1]


@pytest.mark.parametrize("behaviour", [Weibull(), AggressiveWeibull()], ids=["weibull", "aggr"])
def test_weibull_targets_lean_towards_the_roi(behaviour: Weibull) -> None:
    run = run_with(behaviour, seed=4)
    roi = run.scenario.rois[-1]
    assert np.hypot(*(roi - run.scenario.start_positions[-1])) < behaviour.reach
    for step in range(run.n_steps):
        sites = run.broadcast_positions[step][None]
        cells = voronoi_cells(sites, AREA.vertices)
        centroid = cell_centroids(cells, sites)[0, -1]
        lean = run.targets[step, -1] - centroid
        assert np.dot(lean, roi - centroid) > 0


def test_aggressive_weibull_pulls_harder_than_weibull() -> None:
    cell = np.array([[[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]]])
    roi = np.array([[5.0, 5.0]])
    plain = polygon_area_centroid(cell[0])[1]
    from swarmguard.geometry import weighted_centroids

    pulls = [
        np.hypot(*(weighted_centroids(cell, np.array([4]), roi, b.density())[0] - plain))
        for b in (Weibull(), AggressiveWeibull())
    ]
    assert pulls[1] > pulls[0] > 0


def test_spoofing_broadcasts_its_normal_target_while_it_drives_to_the_roi() -> None:
    run = run_with(Spoofing(), seed=1)
    broadcast, true = run.broadcast_positions[:, -1], run.true_positions[:, -1]
    roi = run.scenario.rois[-1]
    distance = np.hypot(*(true - roi).T)
    honest_from = next(
        b for b in range(run.n_steps + 1) if b > 3 and np.any(distance[: b + 1] < 0.1)
    )
    assert honest_from < run.n_steps, "the spoofer should reach its ROI in this run"
    np.testing.assert_array_equal(broadcast[0], true[0])
    for boundary in range(1, honest_from):
        sites = run.broadcast_positions[boundary - 1][None]
        claimed = cell_centroids(voronoi_cells(sites, AREA.vertices), sites)[0, -1]
        np.testing.assert_array_equal(broadcast[boundary], claimed)
        assert not np.allclose(broadcast[boundary], true[boundary])
        np.testing.assert_array_equal(run.targets[boundary - 1, -1], roi)
    np.testing.assert_array_equal(broadcast[honest_from:], true[honest_from:])
    jump = np.hypot(*(broadcast[honest_from] - broadcast[honest_from - 1]))
    assert jump > 1.0


def test_sneaky_creeps_by_its_step_size_once_sneaky() -> None:
    run = run_with(Sneaky(), seed=3, convergence_threshold=0.01)
    assert run.labels[-1] == 6
    creeping = np.hypot(*(run.targets[:, -1] - run.true_positions[:-1, -1]).T)
    sneaky_steps = np.flatnonzero(np.isclose(creeping, 0.15, atol=1e-12))
    assert len(sneaky_steps) >= 2
    before = sneaky_steps[0]
    assert before >= 3
    last_moves = np.hypot(*(run.targets[before - 1, -1] - run.targets[before - 2, -1]))
    assert last_moves <= 0.15
    if run.success[-1]:
        assert creeping[-1] in (0.0, pytest.approx(0.15))


def test_a_sneaky_robot_that_never_turns_sneaky_is_labelled_normal() -> None:
    run = run_with(Sneaky(), seed=3, max_steps=2)
    assert run.labels[-1] == 0
    assert run.behaviours[-1] == "sneaky"


def test_lagging_wheel_changes_the_hera_motion() -> None:
    scenario = Scenario.sample(AREA, [Normal(), Normal(), LaggingWheel()], seed=5)
    assert scenario.lagging_wheels[-1] in range(4)
    healthy = Scenario(scenario.polygon, scenario.start_positions, [Normal()] * 3)
    config = SimulationConfig(max_steps=3)
    faulty_run, healthy_run = simulate([scenario, healthy], config).runs()
    deviation = np.hypot(*(faulty_run.true_positions[1, -1] - healthy_run.true_positions[1, -1]))
    assert deviation > 0.05


def test_stopped_robot_never_moves() -> None:
    run = run_with(Stopped(), seed=6)
    np.testing.assert_array_equal(
        run.true_positions[:, -1], np.broadcast_to(run.true_positions[0, -1], (run.n_steps + 1, 2))
    )


@pytest.mark.parametrize("name", sorted(BEHAVIOURS))
def test_every_behaviour_runs_in_a_swarm(name: str) -> None:
    behaviour = behaviour_from_name(name)
    scenario = Scenario.sample(AREA, [Normal(), behaviour, Normal(), behaviour], seed=11)
    run = simulate([scenario], SimulationConfig(max_steps=6)).run(0)
    assert run.broadcast_positions.shape == (run.n_steps + 1, 4, 2)
    assert np.all(np.isfinite(run.broadcast_positions))
    assert np.all(np.isfinite(run.targets))
    assert list(run.behaviours) == ["normal", name, "normal", name]
    assert run.is_antagonist[1] == behaviour.is_antagonist
    assert not run.success[0]
    if behaviour.is_antagonist:
        assert np.all(np.isfinite(scenario.rois[1]))
        assert AREA.contains(scenario.rois[1])


def test_roi_sampling_respects_reach_and_polygon() -> None:
    rng = np.random.default_rng(0)
    start = np.array([1.0, 1.0])
    points = np.array([uniform_in_reach(rng, AREA, start, 4.0) for _ in range(300)])
    assert np.all(np.hypot(*(points - start).T) < 4.0)
    assert AREA.contains(points).all()
    uniform = np.array([uniform_in_polygon(rng, AREA) for _ in range(2000)])
    assert AREA.contains(uniform).all()
    np.testing.assert_allclose(uniform.mean(axis=0), AREA.centroid, atol=0.25)


def test_spoofing_roi_lies_near_a_reachable_corner() -> None:
    rng = np.random.default_rng(0)
    start = np.array([11.0, 8.0])
    for _ in range(50):
        roi = Spoofing(reach=3.0).sample_roi(rng, AREA, start)
        assert np.max(np.abs(roi - [12.0, 9.0])) <= 1.0


def test_unknown_behaviours_and_parameters_are_errors() -> None:
    with pytest.raises(ConfigurationError, match=r"behaviour: unknown 'teleport'"):
        behaviour_from_name("teleport")
    with pytest.raises(ConfigurationError, match="sneaky"):
        behaviour_from_name("sneaky", speed=3.0)
    with pytest.raises(ConfigurationError, match=r"weibull\.reach"):
        Weibull(reach=-1.0)
    with pytest.raises(ConfigurationError, match="step_size"):
        Sneaky(step_size=float("nan"))


def test_a_run_may_hold_several_antagonists_of_different_types() -> None:
    antagonists = [BruteForce(), Sneaky(), Spoofing(), Weibull(), AggressiveWeibull()]
    scenario = Scenario.sample(AREA, [Normal()] * 4 + antagonists, seed=8)
    run = simulate([scenario], SimulationConfig(max_steps=12)).run(0)
    assert run.is_antagonist.tolist() == [False] * 4 + [True] * 5
    np.testing.assert_array_equal(run.targets[:, 4], np.tile(scenario.rois[4], (run.n_steps, 1)))
    spoofer = 6
    assert not np.allclose(run.broadcast_positions[1:4, spoofer], run.true_positions[1:4, spoofer])
    assert np.all(np.isfinite(run.targets))


@dataclass
class _Steps:
    planned: np.ndarray  # (R, N) int: steps each robot has planned


@dataclass(frozen=True)
class _Beacon(Behaviour):
    """A behaviour written here alone: it counts its steps in a state of its own, claims a
    fixed corner as its position, and stays where it is."""

    name: ClassVar[str] = "beacon"
    label: ClassVar[int] = 9

    def initial_state(self, robots: np.ndarray, start_positions: np.ndarray) -> _Steps:
        return _Steps(np.zeros(robots.shape, dtype=np.int64))

    def broadcast(self, context: BroadcastContext, robots: np.ndarray, state: _Steps) -> Broadcast:
        corner = np.zeros((int(robots.sum()), 2)) + 0.5
        return Broadcast(corner, np.ones(len(corner), dtype=bool))

    def plan(self, context: PlanContext, robots: np.ndarray, state: _Steps) -> np.ndarray:
        state.planned[robots] += 1
        return context.true_positions[robots]

    def final_label(self, robots: np.ndarray, state: _Steps) -> np.ndarray:
        return state.planned[robots]  # the label says how often it planned


def test_a_behaviour_with_its_own_state_and_claims_needs_no_change_elsewhere() -> None:
    delayed = Realism(broadcast_delay_max=0.5)  # honest broadcasts lag; claims never do
    run = run_with(_Beacon(), realism=delayed)
    assert np.all(run.broadcast_positions[:, -1] == 0.5)  # sent exactly as claimed
    assert run.labels[-1] == run.n_steps  # its state lasted the whole run
    honest = run.broadcast_positions[1:, :-1]
    assert not np.allclose(honest, run.true_positions[1:, :-1])  # the others' lag behind
