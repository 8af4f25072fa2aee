"""The evasive antagonist: its candidates, its drive and its choices."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from swarmguard.behaviours import Evasive, PlanContext
from swarmguard.behaviours.evasive import BLENDS, candidate_actions, kinematic_step
from swarmguard.simulation import PRESETS, simulate


@given(
    st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4),
    st.lists(st.floats(-1.2, 1.2), min_size=2, max_size=2),
)
@settings(max_examples=50, deadline=None)
def test_blends_run_from_each_sample_to_the_step_towards_the_roi(
    sample_values: list[float], towards_values: list[float]
) -> None:
    samples = np.array(sample_values).reshape(1, 2, 2)
    towards = np.array([towards_values])
    actions = candidate_actions(samples, towards).reshape(1, 2, len(BLENDS), 2)
    np.testing.assert_allclose(actions[0, :, 0], samples[0], atol=1e-12)
    np.testing.assert_allclose(actions[0, :, -1], np.repeat(towards, 2, axis=0), atol=1e-12)


def test_the_kinematic_step_is_the_kinematic_simulation_of_one_step() -> None:
    preset = PRESETS["sim"]
    config = dataclasses.replace(preset.simulation_config(), dynamics="kinematic", max_steps=1)
    scene = preset.sample(5)
    result = simulate([scene], config)
    start, target = result.true_positions[0, 0], result.targets[0, 0]
    np.testing.assert_allclose(
        kinematic_step(target - start, 0.4, 0.2, 15), result.true_positions[0, 1] - start, atol=1e-9
    )


class _StepLimit:
    """A guard that allows steps up to ``limit_m`` times the margin long and proposes standing
    still; it records the margins it was asked with."""

    def __init__(self, limit_m: float, margin: float = 1.0) -> None:
        self.limit_m, self.margin, self.asked, self.margins = limit_m, margin, [], []

    def observe(self, context: PlanContext, robots: NDArray, run_index: NDArray) -> None:
        self.asked.append(int(robots.sum()))

    def proposals(self, context: PlanContext, robots: NDArray, run_index: NDArray) -> NDArray:
        return np.zeros((int(robots.sum()), 1, 2))

    def judge(
        self,
        context: PlanContext,
        robots: NDArray,
        run_index: NDArray,
        actions: NDArray,
        margins: NDArray | None = None,
    ) -> tuple[NDArray, NDArray]:
        margin = np.full(len(actions), self.margin) if margins is None else margins
        self.margins.append(margin.tolist())
        length = np.linalg.norm(actions, axis=-1)
        return length <= self.limit_m * margin[:, None], length


def test_the_evasive_robot_realises_the_longest_allowed_step_towards_its_roi() -> None:
    guard = _StepLimit(0.1)
    preset = PRESETS["sim"]
    scene = preset.sample(8, antagonists=("weibull",))
    robot = next(i for i, b in enumerate(scene.behaviours) if b.is_antagonist)
    scene = scene.replace_behaviours({robot: Evasive(guard)})
    config = dataclasses.replace(preset.simulation_config(), max_steps=4)
    result = simulate([scene], config)
    path = result.true_positions[0, :5, robot]
    steps = np.linalg.norm(np.diff(path, axis=0), axis=-1)
    assert np.all(steps <= 0.1 + 1e-6) and steps[0] > 0.07  # it knows its own drive
    to_roi = np.linalg.norm(path - scene.rois[robot], axis=-1)
    assert np.all(np.diff(to_roi) < 0)
    assert guard.asked == [1, 1, 1, 1]


def test_a_late_spender_keeps_its_margin_until_the_others_settle_then_spends() -> None:
    guard = _StepLimit(0.01)
    preset = PRESETS["sim"]
    scene = preset.sample(8, antagonists=("weibull",))
    robot = next(i for i, b in enumerate(scene.behaviours) if b.is_antagonist)
    scene = scene.replace_behaviours({robot: Evasive(guard, late_margin=20.0, settled_m=0.15)})
    config = dataclasses.replace(preset.simulation_config(), max_steps=40)
    result = simulate([scene], config)
    margins = [m[0] for m in guard.margins[::2]]  # judged twice a step: screen, shortlist
    late = margins.index(20.0)
    assert set(margins[:late]) == {1.0} and set(margins[late:]) == {20.0}  # and it stays late
    path = result.true_positions[0, : result.n_steps[0] + 1, robot]
    steps = np.linalg.norm(np.diff(path, axis=0), axis=-1)
    others = np.delete(result.broadcast_positions[0], robot, axis=1)
    moved = np.abs(np.diff(others, axis=0)).max(axis=(1, 2))
    assert moved[late - 1] < 0.15 and (moved[: late - 1] >= 0.15).all()  # settling, then
    assert steps[:late].max() <= 0.01 + 1e-6 < steps[late:].max()
