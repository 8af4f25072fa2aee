"""The guard knows what the judge knows, and the evasive antagonist stays within it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmguard.behaviours import Evasive, EvasiveSpoofer
from swarmguard.detection import OnlineDetector
from swarmguard.errors import ConfigurationError
from swarmguard.models import ResidualModel
from swarmguard.pretrained import default_detector, load_named_detector
from swarmguard.redteam import DetectorGuard
from swarmguard.simulation import PRESETS, simulate


def _evasive_scenes(guard: DetectorGuard, seeds: list[int], preset: str = "sim") -> list:
    evasive = Evasive(guard)
    scenes = [PRESETS[preset].sample(seed, antagonists=("weibull",)) for seed in seeds]
    return [
        s.replace_behaviours({i: evasive for i, b in enumerate(s.behaviours) if b.is_antagonist})
        for s in scenes
    ]


def _antagonist(scene: object) -> int:
    return next(i for i, b in enumerate(scene.behaviours) if b.is_antagonist)  # type: ignore[attr-defined]


@pytest.mark.filterwarnings("ignore::swarmguard.detection.OutsideEnvelopeWarning")
@pytest.mark.parametrize("trust_from", [None, 1e6], ids=["flags", "trust"])
@pytest.mark.parametrize(
    ("name", "preset", "seeds", "atol"),
    [
        ("default", "sim", [11, 12], 2e-3),  # float32 batches of the flow
        ("hera-lab-residual", "hera-lab", [20, 21, 22], 1e-4),  # the wheels carried as the judge
    ],
)
def test_the_guard_holds_the_record_the_judge_holds_and_is_never_flagged(
    trust_from: float | None, name: str, preset: str, seeds: list[int], atol: float
) -> None:
    detector = load_named_detector(name)
    guard = DetectorGuard(detector, margin=2.0, seed=1)
    scenes = _evasive_scenes(guard, seeds, preset)
    judge = OnlineDetector(detector, trust_from=trust_from)
    config = dataclasses.replace(PRESETS[preset].simulation_config(), max_steps=12)
    if trust_from is not None:  # the swarm weighs its cells by trust: both see the weights
        config = dataclasses.replace(config, countermeasure=True, trust_weight=1.0)
    result = simulate(scenes, config, step_hook=judge)
    for run, scene in enumerate(scenes):
        robot = _antagonist(scene)
        judged, first_flag, _ = judge.robot_record(robot, swarm=run)
        held = guard.record(run, robot)
        # the guard scores each action when the robot next plans, so it may lack the last one
        assert len(judged) - 1 <= len(held) <= len(judged) and len(held) >= 3
        np.testing.assert_allclose(held, judged[: len(held)], atol=atol)
        assert first_flag == -1 and result.flagged_step[run, robot] == -1
    assert guard.record(0, 99).size == 0


class _Beside:
    """A guard that knows the second judge, asked beside one that knows the lower bar alone
    (the same calls, so the same samples): what the first allows, the second allows too."""

    def __init__(self, knowing: DetectorGuard, bar_only: DetectorGuard) -> None:
        self.knowing, self.bar_only, self.margin = knowing, bar_only, knowing.margin
        self.forbidden = 0  # candidates the lower bar allows and the second judge does not

    def observe(self, *args: object) -> None:
        self.knowing.observe(*args)  # type: ignore[arg-type]
        self.bar_only.observe(*args)  # type: ignore[arg-type]

    def proposals(self, *args: object) -> np.ndarray:
        self.bar_only.proposals(*args)  # type: ignore[arg-type]
        return self.knowing.proposals(*args)  # type: ignore[arg-type]

    def judge(self, *args: object) -> tuple[np.ndarray, np.ndarray]:
        allowed, suspicion = self.knowing.judge(*args)  # type: ignore[arg-type]
        by_bar, _ = self.bar_only.judge(*args)  # type: ignore[arg-type]
        assert not (allowed & ~by_bar).any()
        self.forbidden += int((by_bar & ~allowed).sum())
        return allowed, suspicion


@pytest.mark.filterwarnings("ignore::swarmguard.detection.OutsideEnvelopeWarning")
def test_a_guard_that_knows_the_second_judge_keeps_its_robot_unflagged_by_both() -> None:
    flow, second = load_named_detector("hera-lab"), load_named_detector("hera-lab-residual")
    knowing = DetectorGuard(flow, margin=2.0, seed=1, flag_below=0.75, confirm=second)
    beside = _Beside(knowing, DetectorGuard(flow, margin=2.0, seed=1, flag_below=0.75))
    scenes = _evasive_scenes(beside, [20, 21, 22], "hera-lab")  # type: ignore[arg-type]
    judge = OnlineDetector(flow, trust_from=8.0, trust_fall=0.1, flag_below=0.75, confirm=second)
    config = dataclasses.replace(
        PRESETS["hera-lab"].simulation_config(), max_steps=15, countermeasure=True, trust_weight=0.5
    )
    result = simulate(scenes, config, step_hook=judge)
    assert judge.confirming is not None and knowing.confirm is not None
    for run, scene in enumerate(scenes):
        robot = _antagonist(scene)
        judged, _, _ = judge.confirming.robot_record(robot, swarm=run)
        held = knowing.confirm.record(run, robot)  # the second judge's record, as it holds it
        assert len(held) >= 3
        np.testing.assert_allclose(held, judged[: len(held)], atol=1e-4)
        assert result.flagged_step[run, robot] == -1
    assert beside.forbidden > 0
    with pytest.raises(ConfigurationError, match="flag_below < 1"):
        DetectorGuard(flow, confirm=second)


def test_a_residual_model_that_cannot_predict_is_refused() -> None:
    unknowing = dataclasses.replace(load_named_detector("hera-lab-residual"), model=ResidualModel())
    with pytest.raises(ConfigurationError, match="prediction settings"):
        DetectorGuard(unknowing)


def test_a_margin_must_be_positive_and_the_lower_bar_at_most_the_level() -> None:
    with pytest.raises(ConfigurationError, match="margin"):
        DetectorGuard(default_detector(), margin=0.0)
    for bad in (0.0, 1.5):
        with pytest.raises(ConfigurationError, match="flag_below"):
            DetectorGuard(default_detector(), flag_below=bad)


def test_the_guard_refuses_to_judge_before_it_observed() -> None:
    guard = DetectorGuard(default_detector())
    with pytest.raises(RuntimeError, match="observe"):
        guard.proposals(None, np.ones((1, 2), bool), np.zeros(2, np.int64))  # type: ignore[arg-type]


@pytest.mark.filterwarnings("ignore::swarmguard.detection.OutsideEnvelopeWarning")
@pytest.mark.parametrize(
    ("name", "preset", "seed"), [("default", "sim", 21), ("hera-lab-residual", "hera-lab", 23)]
)
def test_the_evasive_spoofer_claims_normal_motion_while_it_sits_on_its_roi(
    name: str, preset: str, seed: int
) -> None:
    detector = load_named_detector(name)
    guard = DetectorGuard(detector, seed=2)
    spoofer = EvasiveSpoofer(guard)
    scene = PRESETS[preset].sample(seed, antagonists=("spoofing",))
    robot = _antagonist(scene)
    scene = scene.replace_behaviours({robot: spoofer})
    judge = OnlineDetector(detector)
    config = dataclasses.replace(PRESETS[preset].simulation_config(), max_steps=10)
    result = simulate([scene], config, step_hook=judge)
    steps = result.n_steps[0]
    claimed = result.broadcast_positions[0, 1 : steps + 1, robot]
    truth = result.true_positions[0, 1 : steps + 1, robot]
    assert np.linalg.norm(claimed - truth, axis=-1).max() > 0.1  # it lies
    assert result.flagged_step[0, robot] == -1  # and is not caught
    assert np.linalg.norm(truth[-1] - scene.rois[robot]) < 0.05 and result.success[0, robot]
