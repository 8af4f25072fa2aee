"""Scoring datasets with a model, calibrated detectors, and their files."""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from swarmguard.data import read_dataset, robot_truth
from swarmguard.detection import (
    RobotScores,
    SwarmFdrWarning,
    calibrate,
    calibrate_detector,
    concatenate_scores,
    decide,
    load_detector,
    save_detector,
    score_dataset,
    score_run,
    swarm_flags,
)
from swarmguard.errors import ConfigurationError, InputError, ModelFileError
from swarmguard.features import samples_from_dataset
from swarmguard.models import ModelInput, build_model
from swarmguard.simulation import ScenarioPreset
from swarmguard.simulation.generate import DatasetJob, generate_dataset

SMALL = ScenarioPreset(name="small", robots=(3, 5), max_steps=6, dynamics="kinematic")


@pytest.fixture(scope="module")
def datasets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("detection")
    jobs = {
        "tuning": DatasetJob(30, SMALL, seed=5, shard_size=15),
        "spoofing": DatasetJob(6, SMALL, antagonists=("spoofing",), seed=6, shard_size=6),
    }
    return {name: generate_dataset(root / name, job, workers=1) for name, job in jobs.items()}


def tiny_model(name: str = "set") -> torch.nn.Module:
    torch.manual_seed(0)
    if name == "set":
        return build_model(
            "set", row_hidden=[8], embedding=4, transforms=1, bins=4, hidden=[8]
        ).eval()
    return build_model(name).eval()


@pytest.mark.parametrize("name", ["set", "baseline"])
def test_scores_are_the_models_log_prob_of_every_robot_step(
    datasets: dict[str, Path], name: str
) -> None:
    dataset = read_dataset(datasets["spoofing"])
    model = tiny_model(name)
    scores = score_dataset(model, dataset)
    assert len(scores) == int(dataset.runs.n_robots.sum())
    n_steps = dataset.runs.set_index("run_id").n_steps[scores.run_id].to_numpy()
    assert np.array_equal(scores.valid.sum(axis=1), n_steps)
    assert np.all(np.isfinite(scores.log_likelihood[scores.valid]))
    assert np.all(np.isnan(scores.log_likelihood[~scores.valid]))
    assert not hasattr(scores, "behaviour")  # scores hold only what a detector sees
    truth = robot_truth(dataset, scores.run_id, scores.robot)
    assert set(truth.behaviour) == {"normal", "spoofing"} and truth.is_antagonist.sum() == 6
    samples = samples_from_dataset(dataset, encoder=model.encoder)
    with torch.no_grad():
        expected, outside = model.log_prob(
            ModelInput.from_context(samples.context), torch.as_tensor(samples.actions).float()
        )
    row = {(r, b): i for i, (r, b) in enumerate(zip(scores.run_id, scores.robot, strict=True))}
    rows = [row[r, b] for r, b in zip(samples.run_ids, samples.robots, strict=True)]
    np.testing.assert_allclose(
        scores.log_likelihood[rows, samples.steps], expected.double().numpy(), rtol=1e-5
    )
    assert np.array_equal(scores.out_of_support[rows, samples.steps], outside.numpy())


def test_scores_of_chosen_runs_and_unknown_runs(datasets: dict[str, Path]) -> None:
    dataset = read_dataset(datasets["tuning"])
    scores = score_dataset(tiny_model(), dataset, runs=[4, 2], name="tune")
    assert sorted(set(scores.run_id)) == [2, 4] and set(scores.dataset) == {"tune"}
    with pytest.raises(InputError, match="runs"):
        score_dataset(tiny_model(), dataset, runs=[999])


def test_scores_are_the_same_in_any_number_of_threads(
    datasets: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    from swarmguard.detection import scores as scores_module

    monkeypatch.setattr(scores_module, "_RUNS_PER_CHUNK", 4)  # 30 runs: 8 chunks to share
    dataset = read_dataset(datasets["tuning"])
    model = tiny_model("lloyd")
    before = torch.get_num_threads()
    progress: list[int] = []
    alone = score_dataset(model, dataset, threads=1)
    shared = score_dataset(model, dataset, threads=3, on_runs=progress.append)
    assert torch.get_num_threads() == before  # torch's own threads come back
    assert sum(progress) == len(dataset.runs) and len(progress) == 8
    for field in ("run_id", "robot", "valid", "out_of_support", "swarm_size"):
        assert np.array_equal(getattr(alone, field), getattr(shared, field)), field
    assert np.array_equal(alone.log_likelihood, shared.log_likelihood, equal_nan=True)
    for threads in (0, -1, 1.5, True):
        with pytest.raises(InputError, match="threads"):
            score_dataset(model, dataset, threads=threads)


def test_a_failing_chunk_raises_and_gives_torch_its_threads_back(
    datasets: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    from swarmguard.detection import scores as scores_module

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("encoding failed")

    monkeypatch.setattr(scores_module, "samples_from_dataset", broken)
    before = torch.get_num_threads()
    with pytest.raises(RuntimeError, match="encoding failed"):
        score_dataset(tiny_model(), read_dataset(datasets["tuning"]), threads=2)
    assert torch.get_num_threads() == before


def test_concatenated_scores_pad_steps(datasets: dict[str, Path]) -> None:
    dataset = read_dataset(datasets["tuning"])
    scores = score_dataset(tiny_model(), dataset)
    short = scores.select(scores.valid.sum(axis=1) == scores.valid.sum(axis=1).min())
    both = concatenate_scores([short, scores])
    assert len(both) == len(short) + len(scores) and both.valid.shape[1] == scores.valid.shape[1]
    assert np.array_equal(both.valid[len(short) :], scores.valid)
    with pytest.raises(InputError):
        concatenate_scores([])


def test_decisions_agree_with_the_calibration() -> None:
    rng = np.random.default_rng(1)
    log_likelihood = rng.normal(size=(200, 6))
    valid = np.arange(6) < rng.integers(0, 7, size=200)[:, None]
    log_likelihood[~valid] = np.nan
    calibration = calibrate("mean", log_likelihood[:150], valid[:150], fpr=0.1)
    new = RobotScores(
        np.full(50, "d"), np.arange(50), np.zeros(50, np.int32), log_likelihood[150:],
        np.zeros((50, 6), bool), valid[150:],
    )  # fmt: skip
    decisions = decide(calibration, new)
    args = (new.log_likelihood, new.valid)
    assert np.array_equal(decisions.flags, calibration.flags(*args))
    assert np.array_equal(decisions.first_flag_step, calibration.first_flag_step(*args))
    assert np.array_equal(decisions.final, calibration.final_flags(*args))
    assert np.array_equal(decisions.ever, calibration.ever_flagged(*args))
    np.testing.assert_array_equal(decisions.p_values, calibration.p_values(*args))
    last = valid[150:].sum(axis=1) - 1
    decided = (last >= 0) & ~np.isnan(decisions.final_statistic)
    assert np.array_equal(
        decisions.final_statistic[decided],
        decisions.statistic[np.flatnonzero(decided), last[decided]],
    )
    assert np.array_equal(decisions.verdict, decisions.ever)  # anytime: a flag stands
    assert np.array_equal(
        decisions.standing[:, -1] | ~valid[150:, -1], decisions.ever | ~valid[150:, -1]
    )
    assert not (decisions.standing & ~decisions.flags.cumsum(axis=1).astype(bool)).any()
    worst = np.nanmin(np.where(np.isnan(decisions.statistic), np.inf, decisions.statistic), 1)
    ranked = np.isfinite(worst)
    assert np.array_equal(decisions.run_statistic[ranked], worst[ranked])
    assert np.array_equal(decisions.verdict, decisions.run_statistic < calibration.threshold)
    final = calibrate("mean", log_likelihood[:150], valid[:150], fpr=0.1, mode="final")
    at_end = decide(final, new)
    assert np.array_equal(at_end.verdict, at_end.final)
    np.testing.assert_array_equal(at_end.run_statistic, at_end.final_statistic)


def _swarms(
    rng: np.random.Generator, runs: int, robots: int, shift: float, antagonists: int = 2
) -> RobotScores:
    """``runs`` swarms of ``robots`` robots with N(0, 1) log-likelihoods over 5 steps, the
    first ``antagonists`` robots of each swarm ``shift`` lower."""
    log_likelihood = rng.normal(size=(runs * robots, 5))
    log_likelihood[np.arange(runs * robots) % robots < antagonists] -= shift
    return RobotScores(
        np.full(runs * robots, "d"), np.repeat(np.arange(runs), robots),
        np.tile(np.arange(robots, dtype=np.int32), runs), log_likelihood,
        np.zeros(log_likelihood.shape, bool), np.ones(log_likelihood.shape, bool),
        np.full(runs * robots, robots),
    )  # fmt: skip


def test_deciding_a_swarm_together_bounds_the_share_of_false_flags() -> None:
    shares = []
    for seed in range(5):  # the bound is on average over tuning sets too
        rng = np.random.default_rng(seed)
        tuning = rng.normal(size=(3000, 5))
        per_robot = calibrate("mean", tuning, np.ones((3000, 5), bool), fpr=0.05)
        together = dataclasses.replace(per_robot, swarm_fdr=0.1)
        scores = _swarms(rng, runs=300, robots=20, shift=2.5)
        alone, joint = decide(per_robot, scores), decide(together, scores)
        antagonist = scores.robot < 2
        flags = np.bincount(scores.run_id, weights=joint.verdict)
        false = np.bincount(scores.run_id, weights=joint.verdict & ~antagonist)
        shares.append(np.mean(false / np.maximum(flags, 1)))
        assert (joint.verdict & ~antagonist).mean() < (alone.verdict & ~antagonist).mean()
        assert joint.verdict[antagonist].mean() > 0.9
    assert np.mean(shares) <= 0.1 * 18 / 20 + 0.03  # BH: at most fdr · m0 / m
    held = np.fmin.accumulate(joint.p_values, axis=1)
    np.testing.assert_array_equal(joint.flags, swarm_flags(held, scores.valid, scores.run_id, 0.1))
    assert not (joint.standing[:, :-1] & ~joint.standing[:, 1:]).any()  # flags only grow
    np.testing.assert_array_equal(joint.p_values, alone.p_values)
    with pytest.raises(ConfigurationError, match="decides the robots of a swarm together"):
        together.flags(scores.log_likelihood, scores.valid)


def test_swarms_too_large_for_a_lone_antagonist_to_be_flagged_warn() -> None:
    rng = np.random.default_rng(4)
    calibration = calibrate("mean", rng.normal(size=(99, 5)), np.ones((99, 5), bool))
    together = dataclasses.replace(calibration, swarm_fdr=0.1)  # 1 / 100 > 0.1 / 20
    with pytest.warns(SwarmFdrWarning, match="in 2 swarms .*20 robots.* a lone improbable"):
        lone = decide(together, _swarms(rng, runs=2, robots=20, shift=9.0, antagonists=1))
    assert not lone.verdict.any()
    with pytest.warns(SwarmFdrWarning):
        pair = decide(together, _swarms(rng, runs=2, robots=20, shift=9.0, antagonists=2))
    assert pair.verdict.reshape(2, 20)[:, :2].all()  # 2 / 100 <= 2 · 0.1 / 20: both


def test_a_detector_round_trips_through_its_file(datasets: dict[str, Path], tmp_path: Path) -> None:
    tuning = read_dataset(datasets["tuning"])
    detector = calibrate_detector(tiny_model(), {"epoch": 3}, tuning, criterion="mean", fpr=0.1)
    assert detector.tuning["fingerprint"] == tuning.fingerprint
    assert detector.tuning["robots"] == int(tuning.runs.n_robots.sum())
    path = save_detector(tmp_path / "d.detector", detector)
    loaded = load_detector(path)
    assert loaded.calibration == detector.calibration and loaded.model_metadata == {"epoch": 3}
    test = read_dataset(datasets["spoofing"])
    first, second = detector.decide(detector.score(test)), loaded.decide(loaded.score(test))
    assert np.array_equal(first.flags, second.flags)
    np.testing.assert_array_equal(first.p_values, second.p_values)


def test_calibrating_needs_normal_robots(datasets: dict[str, Path]) -> None:
    dataset = read_dataset(datasets["spoofing"])
    scores = score_dataset(tiny_model(), dataset)
    antagonists = scores.select(robot_truth(dataset, scores.run_id, scores.robot).is_antagonist)
    with pytest.raises(InputError, match="no normal robot"):
        calibrate_detector(tiny_model(), {}, dataset, scores=antagonists)
    stranger = RobotScores(**{**vars(antagonists), "run_id": antagonists.run_id + 1000})
    with pytest.raises(InputError, match="holds no robot"):
        calibrate_detector(tiny_model(), {}, dataset, scores=stranger)


class _Exploit:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return os.mkdir, (str(self.marker),)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_bad_detector_files_are_refused(datasets: dict[str, Path], tmp_path: Path) -> None:
    tuning = read_dataset(datasets["tuning"])
    path = save_detector(
        tmp_path / "d.detector", calibrate_detector(tiny_model(), {}, tuning, fpr=0.1)
    )
    payload = torch.load(path, weights_only=True)
    header = json.loads(payload["header"])
    for change, message in (
        ({"format": "other"}, "format"),
        ({"file_version": 9, "swarmguard_version": "9.0"}, "version 9 .written by swarmguard"),
        ({"hyperparameters": {"bins": 9}}, "d.detector"),
    ):
        torch.save({**payload, "header": json.dumps({**header, **change})}, path)
        with pytest.raises(ModelFileError, match=message):
            load_detector(path)
    path.write_bytes(b"corrupt")
    with pytest.raises(ModelFileError, match="not a readable detector"):
        load_detector(path)
    marker = tmp_path / "pwned"
    path.write_bytes(pickle.dumps(_Exploit(marker)))
    with pytest.raises(ModelFileError):
        load_detector(path)
    assert not marker.exists()
    with pytest.raises(ModelFileError):
        load_detector(tmp_path / "missing.detector")


def test_scoring_one_run_from_arrays_equals_scoring_it_in_its_dataset(
    datasets: dict[str, Path],
) -> None:
    dataset = read_dataset(datasets["spoofing"])
    model = tiny_model()
    run = dataset.arrays(3)
    single = score_run(model, run.polygon, run.broadcast, run_id=3)
    whole = score_dataset(model, dataset, runs=[3])
    np.testing.assert_allclose(
        single.log_likelihood, whole.log_likelihood[:, : run.broadcast.shape[0] - 1], rtol=1e-5
    )
    assert np.array_equal(single.run_id, whole.run_id)
    assert np.array_equal(single.robot, whole.robot)
    with pytest.raises(InputError, match="broadcast"):
        score_run(model, run.polygon, run.broadcast[0])


@pytest.fixture(scope="module")
def sized_tuning(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two tuning datasets of other swarm sizes: 3-5 and 8-9 robots."""
    root = tmp_path_factory.mktemp("sized")
    large = ScenarioPreset(name="large", robots=(8, 9), max_steps=6, dynamics="kinematic")
    jobs = {
        "small-swarms": DatasetJob(12, SMALL, seed=21, shard_size=12),
        "large-swarms": DatasetJob(6, large, seed=22, shard_size=6),
    }
    return {name: generate_dataset(root / name, job, workers=1) for name, job in jobs.items()}


def test_several_tuning_datasets_and_size_bands_make_strata(sized_tuning: dict[str, Path]) -> None:
    model = tiny_model()
    tuning = [read_dataset(path) for path in sized_tuning.values()]
    detector = calibrate_detector(model, {}, tuning, fpr=0.1, size_bands=[5], by_swarm_size=True)
    calibration = detector.calibration
    names = [stratum.name for stratum in calibration.strata]
    assert names == ["small-swarms/1-5 robots", "large-swarms/>5 robots"]
    assert [s.swarm_sizes for s in calibration.strata] == [(1, 5), (6, None)]
    counts = [int(dataset.runs.n_robots.sum()) for dataset in tuning]
    assert [s.robots for s in calibration.strata] == counts
    assert detector.tuning["runs"] == 18 and detector.tuning["robots"] == sum(counts)
    assert [part["name"] for part in detector.tuning["datasets"]] == list(sized_tuning)
    assert detector.envelopes["tuning"].robots == (3, 9)
    # each robot is decided at its band's threshold, in decide() as in the calibration
    scores = score_dataset(model, tuning[1])
    large_threshold = calibration.strata[1].threshold
    decisions = detector.decide(scores)
    expected = calibration.statistic(scores.log_likelihood, scores.valid) < large_threshold
    np.testing.assert_array_equal(decisions.flags, expected)
    loaded = load_detector(
        save_detector(sized_tuning["small-swarms"].parent / "s.detector", detector)
    )
    assert loaded.calibration == calibration


def test_strata_refuse_bad_bands_and_a_repeated_folder(sized_tuning: dict[str, Path]) -> None:
    model, tuning = tiny_model(), read_dataset(sized_tuning["small-swarms"])
    with pytest.raises(InputError, match="size_bands: expected ascending sizes >= 1"):
        calibrate_detector(model, {}, tuning, size_bands=[20, 10])
    with pytest.raises(InputError, match="by_swarm_size: decides by the swarm-size bands"):
        calibrate_detector(model, {}, tuning, by_swarm_size=True)
    with pytest.raises(InputError, match="tuning: dataset folder names must differ"):
        calibrate_detector(model, {}, [tuning, tuning])
