"""Training: the best model kept, curves logged, deterministic, resumable after an interrupt."""

from __future__ import annotations

import csv
import dataclasses
import time
from pathlib import Path

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.data import read_dataset
from swarmguard.detection import calibrate_detector
from swarmguard.errors import ConfigurationError, DatasetError, InputError
from swarmguard.features import KIND_ROBOT, PAPER_ENCODER
from swarmguard.models import load_model, training_datasets
from swarmguard.simulation import ScenarioPreset
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.training import (
    TrainingConfig,
    load_training_data,
    scheduled_learning_rate,
    train,
    training_data_for,
)
from swarmguard.training.data import TrainingData
from swarmguard.training.loop import evaluate, length_buckets

CONFIG = TrainingConfig(epochs=3, batch_size=64, learning_rate=0.003, seed=1, patience=5)


@pytest.fixture(scope="module")
def dataset(small_training_data: Path) -> Path:
    return small_training_data


@pytest.fixture(scope="module")
def samples(dataset: Path) -> TrainingData:
    return training_data_for("set", dataset, seed=CONFIG.seed)


@pytest.fixture(scope="module")
def other_dataset(small_preset: ScenarioPreset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four normal runs of another seed, bigger swarms: a second dataset to learn from."""
    preset = dataclasses.replace(small_preset, robots=(6, 7))
    job = DatasetJob(4, preset, seed=11, splits=(("train", 3), ("validation", 1)))
    return generate_dataset(tmp_path_factory.mktemp("other") / "normal", job, workers=1)


def test_several_datasets_are_split_each_and_joined(dataset: Path, other_dataset: Path) -> None:
    one = load_training_data(dataset, PAPER_ENCODER)
    two = load_training_data(other_dataset, PAPER_ENCODER)
    both = load_training_data([dataset, other_dataset], PAPER_ENCODER)
    assert len(both.train_actions) == len(one.train_actions) + len(two.train_actions)
    assert torch.equal(
        both.validation_actions, torch.cat([one.validation_actions, two.validation_actions])
    )
    assert both.train_runs == (*range(6), 10**9, 10**9 + 1, 10**9 + 2)
    assert both.sources == (one.fingerprint, two.fingerprint)
    assert both.fingerprint not in both.sources
    assert both.envelope.robots == (3, 7)
    widest = max(one.train_inputs.rows.shape[1], two.train_inputs.rows.shape[1])
    assert both.train_inputs.rows.shape[1] == widest
    assert torch.equal(both.train_inputs[: len(one.train_actions)].rows, one.train_inputs.rows)
    with pytest.raises(DatasetError, match="the same dataset twice"):
        load_training_data([dataset, dataset], PAPER_ENCODER)
    with pytest.raises(DatasetError, match="at least one"):
        load_training_data([], PAPER_ENCODER)


def test_training_goes_on_from_a_model_and_remembers_what_it_learned_from(
    dataset: Path, other_dataset: Path, samples: TrainingData, tmp_path: Path
) -> None:
    first = train(samples, "set", tmp_path / "first.pt", dataclasses.replace(CONFIG, epochs=1))
    more = training_data_for("set", other_dataset, seed=CONFIG.seed)
    frozen = dataclasses.replace(CONFIG, epochs=1, learning_rate=1e-12)
    second = train(more, "set", tmp_path / "second.pt", frozen, init_from=first.model_path)
    start, start_metadata = load_model(first.model_path)
    went_on, metadata = load_model(second.model_path)
    for (name, a), (_, b) in zip(
        start.state_dict().items(), went_on.state_dict().items(), strict=True
    ):
        assert torch.allclose(a, b, rtol=0, atol=1e-9), name  # a tiny step: where it began
    assert (
        training_datasets(metadata)
        == {more.fingerprint, *training_datasets(start_metadata)}
        == {more.fingerprint, samples.fingerprint}
    )
    assert metadata["training"]["init_from"]["file"] == "first.pt"
    with pytest.raises(InputError, match="trained on this data"):
        calibrate_detector(went_on, metadata, read_dataset(dataset), fpr=0.2)
    with pytest.raises(InputError, match="holds a 'set' model"):
        train(
            more, "set", tmp_path / "third.pt", CONFIG, {"embedding": 8}, init_from=first.model_path
        )
    with pytest.raises(InputError, match="neither a model nor a detector"):
        train(
            more, "set", tmp_path / "third.pt", CONFIG, init_from=tmp_path / "first.pt.history.csv"
        )


def test_runs_are_split_as_the_dataset_says(dataset: Path) -> None:
    data = load_training_data(dataset, PAPER_ENCODER)
    assert data.train_runs == tuple(range(6)) and data.validation_runs == (6, 7)
    assert len(data.train_actions) > len(data.validation_actions) > 0


def test_training_keeps_the_best_model_and_logs_the_curves(
    dataset: Path, samples: TrainingData, tmp_path: Path
) -> None:
    result = train(samples, "set", tmp_path / "set.pt", CONFIG)
    assert [r.epoch for r in result.history] == [1, 2, 3]
    best = max(result.history, key=lambda r: r.validation_loglik)
    assert (result.best_epoch, result.best_validation_loglik) == (
        best.epoch,
        best.validation_loglik,
    )
    model, metadata = load_model(result.model_path)
    assert metadata["epoch"] == best.epoch
    data = load_training_data(dataset, model.encoder, seed=CONFIG.seed)
    again, _ = evaluate(model, data.validation_inputs, data.validation_actions)
    assert again == pytest.approx(best.validation_loglik, rel=1e-6)
    assert result.best_validation_score == pytest.approx(best.validation_loglik, rel=1e-6)
    with open(tmp_path / "set.pt.history.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    assert result.history[-1].train_loglik > result.history[0].train_loglik - 1.0


def test_training_is_deterministic_and_resumes_to_the_same_model(
    samples: TrainingData, tmp_path: Path
) -> None:
    whole = train(samples, "set", tmp_path / "whole.pt", CONFIG)

    def interrupt(record: object, best: float) -> None:
        if record.epoch == 2:  # type: ignore[attr-defined]
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(samples, "set", tmp_path / "resumed.pt", CONFIG, on_epoch=interrupt)
    resumed = train(samples, "set", tmp_path / "resumed.pt", CONFIG)
    assert [r.validation_loglik for r in resumed.history] == [
        r.validation_loglik for r in whole.history
    ]
    first, _ = load_model(whole.model_path)
    second, _ = load_model(resumed.model_path)
    for (name, a), (_, b) in zip(
        first.state_dict().items(), second.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), name


def test_a_run_stopped_by_its_time_limit_stays_stopped_when_rerun(
    samples: TrainingData, tmp_path: Path
) -> None:
    config = dataclasses.replace(CONFIG, epochs=50, patience=50, max_minutes=1 / 60)

    def slow_bookkeeping(record: object, best: float) -> None:
        time.sleep(1.5)  # wall time the epochs' own seconds do not count

    first = train(samples, "set", tmp_path / "timed.pt", config, on_epoch=slow_bookkeeping)
    assert 1 <= len(first.history) < 50
    weights = (tmp_path / "timed.pt").read_bytes()
    again = train(samples, "set", tmp_path / "timed.pt", config)
    assert again.history == first.history and again.best_epoch == first.best_epoch
    assert (tmp_path / "timed.pt").read_bytes() == weights


def test_a_checkpoint_of_another_job_is_refused(samples: TrainingData, tmp_path: Path) -> None:
    train(samples, "set", tmp_path / "model.pt", TrainingConfig(epochs=1, batch_size=64))
    with pytest.raises(InputError, match="another training job"):
        train(samples, "set", tmp_path / "model.pt", TrainingConfig(epochs=1, batch_size=32))


def test_training_leaves_torchs_global_random_state_alone(
    samples: TrainingData, tmp_path: Path
) -> None:
    torch.manual_seed(123)
    before = torch.get_rng_state()
    train(samples, "set", tmp_path / "model.pt", dataclasses.replace(CONFIG, epochs=1))
    assert torch.equal(torch.get_rng_state(), before)
    torch.manual_seed(999)  # another global state: the same model all the same
    train(samples, "set", tmp_path / "again.pt", dataclasses.replace(CONFIG, epochs=1))
    first, second = load_model(tmp_path / "model.pt")[0], load_model(tmp_path / "again.pt")[0]
    for (name, a), (_, b) in zip(
        first.state_dict().items(), second.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), name


def test_samples_of_another_context_are_refused(dataset: Path, tmp_path: Path) -> None:
    lloyd = training_data_for("lloyd", dataset)
    with pytest.raises(InputError, match="reads 'paper'"):
        train(lloyd, "set", tmp_path / "model.pt", CONFIG)
    with pytest.raises(InputError, match="reads 'lloyd, 3 nearest robots'"):
        train(lloyd, "lloyd", tmp_path / "model.pt", CONFIG, hyperparameters={"neighbours": 3})
    near = training_data_for("lloyd", dataset, hyperparameters={"neighbours": 3})
    assert near.encoder.neighbours == 3
    assert near.train_inputs.kinds.eq(KIND_ROBOT).sum(dim=1).max() <= 3


def test_cli_train_end_to_end(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "paper.pt"
    result = CliRunner().invoke(
        app,
        [
            "train",
            "--data",
            str(dataset),
            "--model",
            "paper",
            "--out",
            str(out),
            "--epochs",
            "2",
            "--batch-size",
            "64",
        ],
    )
    assert result.exit_code == 0, result.output
    assert f"model: {out}" in result.output
    model, _ = load_model(out)
    assert model.name == "paper"
    # the paper model is also judged where it scores, in its 3-D encoding
    data = load_training_data(dataset, model.encoder)
    encoded, _ = evaluate(model, data.validation_inputs, data.validation_actions, space="score")
    assert f"validation score, what detection thresholds: {encoded:.3f}" in result.output
    bad = CliRunner().invoke(
        app, ["train", "--data", str(tmp_path / "missing"), "--model", "paper", "--out", str(out)]
    )
    assert bad.exit_code == 2


def test_cli_trains_on_several_datasets_from_a_model(
    dataset: Path, other_dataset: Path, tmp_path: Path
) -> None:
    runner = CliRunner()
    base = ["train", "--model", "set", "--epochs", "1", "--batch-size", "64"]
    first = runner.invoke(app, [*base, "--data", str(dataset), "--out", str(tmp_path / "a.pt")])
    assert first.exit_code == 0, first.output
    args = [*base, "--data", str(dataset), "--data", str(other_dataset)]
    result = runner.invoke(
        app, [*args, "--init-from", str(tmp_path / "a.pt"), "--out", str(tmp_path / "b.pt")]
    )
    assert result.exit_code == 0, result.output
    _, metadata = load_model(tmp_path / "b.pt")
    fingerprints = {read_dataset(d).fingerprint for d in (dataset, other_dataset)}
    assert fingerprints <= training_datasets(metadata)
    assert metadata["envelope"]["robots"] == [3, 7]
    wrong = runner.invoke(app, [*args, "--init-from", "hera-lab", "--out", str(tmp_path / "c.pt")])
    assert wrong.exit_code == 2 and "holds a 'lloyd' model" in wrong.output


@given(
    lengths=st.lists(st.integers(0, 4), min_size=1, max_size=60),
    batch_size=st.integers(1, 7),
    seed=st.integers(0, 3),
)
@settings(max_examples=50, deadline=None)
def test_length_buckets_cover_every_sample_once_one_length_per_batch(
    lengths: list[int], batch_size: int, seed: int
) -> None:
    keys = torch.tensor(lengths)
    batches = length_buckets(keys, batch_size, torch.Generator().manual_seed(seed))
    assert sorted(torch.cat(batches).tolist()) == list(range(len(lengths)))
    assert all(len(torch.unique(keys[b])) == 1 and 0 < len(b) <= batch_size for b in batches)


def test_unknown_schedule_is_refused() -> None:
    with pytest.raises(ConfigurationError, match="schedule"):
        TrainingConfig(schedule="linear")


def test_the_cosine_anneals_by_the_clock_when_the_time_limit_comes_first() -> None:
    by_epochs = TrainingConfig(epochs=100, learning_rate=0.01)
    by_clock = dataclasses.replace(by_epochs, max_minutes=10.0)
    # ten minutes for 100 epochs: at 5 minutes and 10 epochs the clock says halfway
    assert scheduled_learning_rate(by_clock, 10, 300.0) == pytest.approx(0.00505)
    assert scheduled_learning_rate(by_epochs, 10, 300.0) > 0.009
    # when the epochs run ahead of the clock they set the pace, as without a limit
    assert scheduled_learning_rate(by_clock, 50, 60.0) == scheduled_learning_rate(by_epochs, 50, 0)
    assert scheduled_learning_rate(by_clock, 3, 900.0) == pytest.approx(1e-4)
    constant = dataclasses.replace(by_clock, schedule="constant")
    assert scheduled_learning_rate(constant, 99, 900.0) == 0.01
