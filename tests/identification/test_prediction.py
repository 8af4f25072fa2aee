"""The one-step predictor: carried state, swarms that move alone, robots that join, weights."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmguard.errors import InputError
from swarmguard.geometry import pad_polygons
from swarmguard.identification import OneStepPredictor
from swarmguard.simulation import (
    PRESETS,
    Realism,
    SimulationConfig,
    StepVerdict,
    StepView,
    simulate,
)

SQUARE = np.array([[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]])
START = np.array([[[0.5, 0.5], [3.5, 0.8], [2.0, 3.6]]])


def _walk(predictor: OneStepPredictor, steps: int, runs: int = 1) -> list[np.ndarray]:
    """Predict ``steps`` steps, each starting where the last prediction ended."""
    here, out = np.repeat(START, runs, axis=0), []
    for _ in range(steps):
        here = predictor.predict(
            here, np.ones(here.shape[:2], bool), np.repeat(SQUARE, runs, 0), np.full(runs, 4)
        )
        out.append(here)
    return out


def test_the_wheels_state_is_carried_from_step_to_step() -> None:
    carried = _walk(OneStepPredictor(SimulationConfig(), START), 2)
    from_rest = OneStepPredictor(SimulationConfig(), carried[0]).predict(
        carried[0], np.ones((1, 3), bool), SQUARE, np.array([4])
    )
    assert not np.allclose(carried[1], from_rest, atol=1e-6)  # the wheels were still turning
    again = _walk(OneStepPredictor(SimulationConfig(), START), 2)
    np.testing.assert_array_equal(carried[1], again[1])


def test_a_swarm_that_does_not_move_keeps_its_state() -> None:
    both = OneStepPredictor(SimulationConfig(), np.repeat(START, 2, axis=0))
    first = both.predict(
        np.repeat(START, 2, 0), np.ones((2, 3), bool), np.repeat(SQUARE, 2, 0), np.full(2, 4)
    )
    only_second = both.predict(
        first[1:], np.ones((1, 3), bool), SQUARE, np.array([4]), runs=np.array([1])
    )
    alone = _walk(OneStepPredictor(SimulationConfig(), START), 2)
    np.testing.assert_array_equal(only_second[0], alone[1][0])
    later_first = both.predict(first[:1], np.ones((1, 3), bool), SQUARE, [4], runs=np.array([0]))
    np.testing.assert_array_equal(later_first[0], alone[1][0])


def test_a_robot_that_joins_starts_at_rest() -> None:
    joined = OneStepPredictor(SimulationConfig(), START[:, :2])
    joined.add_robots(START[:, 2:])
    assert joined.shape == (1, 3)
    np.testing.assert_array_equal(
        _walk(joined, 2)[1], _walk(OneStepPredictor(SimulationConfig(), START), 2)[1]
    )
    with pytest.raises(InputError, match="positions"):
        joined.add_robots(np.zeros((2, 1, 2)))


def test_robots_that_take_no_part_are_not_predicted_and_weights_move_cells() -> None:
    predictor = OneStepPredictor(SimulationConfig(), START)
    present = np.array([[True, True, False]])
    predicted = predictor.predict(START, present, SQUARE, np.array([4]))
    assert np.isnan(predicted[0, 2]).all() and np.isfinite(predicted[0, :2]).all()
    plain = OneStepPredictor(SimulationConfig(), START).predict(
        START, np.ones((1, 3), bool), SQUARE, [4]
    )
    zero = OneStepPredictor(SimulationConfig(), START).predict(
        START, np.ones((1, 3), bool), SQUARE, [4], weights=np.zeros((1, 3))
    )
    ceded = OneStepPredictor(SimulationConfig(), START).predict(
        START, np.ones((1, 3), bool), SQUARE, [4], weights=np.array([[-3.0, 0.0, 0.0]])
    )
    np.testing.assert_array_equal(plain, zero)
    assert not np.allclose(plain[0, 1], ceded[0, 1])  # its neighbour's cell grew


def test_bad_start_positions_are_refused() -> None:
    with pytest.raises(InputError, match="positions"):
        OneStepPredictor(SimulationConfig(), np.array([[[np.nan, 0.0]]]))
    with pytest.raises(InputError, match="positions"):
        OneStepPredictor(SimulationConfig(), np.zeros((3, 2)))


def test_it_predicts_a_simulated_swarm_exactly_with_exclusions_and_power_weights() -> None:
    """Without perturbations, the prediction from the broadcasts, the exclusions and the power
    weights of each step is where the simulated robots went, to the micrometre."""
    preset = dataclasses.replace(PRESETS["hardware"], realism=Realism())
    scenes = [preset.sample(seed, antagonists=()) for seed in range(4)]
    config = dataclasses.replace(preset.simulation_config(), countermeasure=True, trust_weight=0.5)
    width = max(len(scene.start_positions) for scene in scenes)
    first = np.zeros((len(scenes), width, 2))
    for k, scene in enumerate(scenes):
        first[k, : len(scene.start_positions)] = scene.start_positions
    predictor = OneStepPredictor(config, first)
    vertices, counts = pad_polygons([scene.polygon for scene in scenes])
    errors, weighted, excluded = [], 0, 0

    def hook(view: StepView) -> StepVerdict:
        nonlocal weighted, excluded
        predicted = predictor.predict(
            view.broadcast_positions,
            view.present,
            vertices[view.runs],
            counts[view.runs],
            runs=view.runs,
            participating=view.present & ~view.excluded,
            weights=view.power_weights,
        )
        after = view.broadcast_positions + view.actions
        errors.append(np.abs(predicted - after)[view.present].max())
        excluded += int(view.excluded.sum())
        weighted += int((view.power_weights < 0).sum())
        trust = np.ones(view.present.shape)
        trust[:, 0] = 0.2  # robot 0 of every swarm cedes ground
        flags = np.zeros(view.present.shape, dtype=bool)
        flags[:, 1] = view.step == 3  # robot 1 is left out during step 4, and rejoins
        return StepVerdict(flags, trust)

    simulate(scenes, config, step_hook=hook)
    assert weighted > 0 and excluded > 0 and max(errors) < 1e-9
