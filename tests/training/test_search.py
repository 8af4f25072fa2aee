"""`swarmguard search`: a tiny Optuna study, resumed; its best config trained (`train --config`)."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.models import load_model
from swarmguard.simulation import ScenarioPreset
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.training import TrainingConfig
from swarmguard.training.search import (
    TrainingPlan,
    default_parameters,
    load_training_plan,
    load_training_plan_text,
    run_search,
    training_plan_toml,
)

runner = CliRunner()


@pytest.fixture(scope="module")
def dataset(small_training_data: Path) -> Path:
    return small_training_data


def test_a_tiny_study_writes_its_best_config_and_resumes(dataset: Path, tmp_path: Path) -> None:
    study = tmp_path / "study"
    args = ["search", "--data", str(dataset), "--model", "set", "--study", str(study)]
    result = runner.invoke(app, [*args, "--trials", "3", "--max-epochs", "2"])
    assert result.exit_code == 0, result.output
    assert "3 trials" in result.output
    plan = load_training_plan(study / "best.toml")
    assert plan.model == "set" and 1 <= plan.training.epochs <= 2
    report = (study / "report.md").read_text()
    assert "Best: trial" in report and "figures/history.png" in report
    assert (study / "figures" / "history.png").stat().st_size > 0
    again = runner.invoke(app, [*args, "--trials", "3", "--max-epochs", "2"])
    assert "3 trials" in again.output  # resumed: nothing left to run
    more = runner.invoke(app, [*args, "--trials", "4", "--max-epochs", "2"])
    assert more.exit_code == 0 and "4 trials" in more.output
    assert (study / "figures" / "importance.png").exists()
    out = tmp_path / "best.pt"
    trained = runner.invoke(
        app, ["train", "--data", str(dataset), "--config", str(study / "best.toml"),
              "--out", str(out), "--epochs", "1"]
    )  # fmt: skip
    assert trained.exit_code == 0, trained.output
    model, _ = load_model(out)
    for key, value in plan.hyperparameters.items():
        assert model.hyperparameters[key] == value


def test_every_epoch_reaches_the_pruner_and_pruned_trials_stop_early(
    dataset: Path, tmp_path: Path
) -> None:
    found = run_search(dataset, "set", tmp_path / "s", 8, pruner="median", max_epochs=4)
    assert found.trials == 8
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(tmp_path / "s" / "journal.log"))
    )
    trials = optuna.load_study(study_name="swarmguard-search", storage=storage).get_trials()
    # a study starts from the model's defaults and recommended training
    assert trials[0].params == default_parameters("set", 4)
    assert trials[0].params["learning_rate"] == 0.005 and trials[0].params["epochs"] == 4
    for trial in trials:
        reported = sorted(trial.intermediate_values)
        drawn = trial.params["epochs"]
        if trial.state == optuna.trial.TrialState.PRUNED:
            assert reported == list(range(1, len(reported) + 1)) and len(reported) <= drawn
        else:
            assert reported == list(range(1, drawn + 1))
    assert found.pruned == sum(t.state == optuna.trial.TrialState.PRUNED for t in trials)


def test_a_training_config_round_trips_and_bad_ones_are_named(tmp_path: Path) -> None:
    plan = TrainingPlan("lloyd", {"row_hidden": [32, 32], "bins": 8}, TrainingConfig(epochs=3))
    again = load_training_plan_text(training_plan_toml(plan))
    assert again == plan
    with pytest.raises(InputError, match="does not know"):
        load_training_plan_text('model = "set"\n[training]\nepoch = 3\n')
    with pytest.raises(ConfigurationError, match="model: expected one of"):
        load_training_plan_text('model = "transformer"\n')
    with pytest.raises(ConfigurationError, match="pruner"):
        run_search(tmp_path, "set", tmp_path / "s", 1, pruner="sometimes")


def test_two_workers_share_one_study(dataset: Path, tmp_path: Path) -> None:
    args = ["search", "--data", str(dataset), "--model", "set", "--study", str(tmp_path / "s")]
    result = runner.invoke(app, [*args, "--trials", "2", "--workers", "2", "--max-epochs", "1"])
    assert result.exit_code == 0, result.output
    assert result.output.startswith("2 trials")
    assert sorted(p.name for p in (tmp_path / "s" / "trials").glob("*.pt")) == [
        "trial-0.pt",
        "trial-1.pt",
    ]


def test_a_study_can_judge_trials_by_their_auroc_against_antagonists(
    dataset: Path, small_preset: ScenarioPreset, tmp_path: Path
) -> None:
    job = DatasetJob(6, small_preset, ("brute_force", "spoofing"), seed=9)
    validation = generate_dataset(tmp_path / "validation", job, workers=1)
    args = ["search", "--data", str(dataset), "--model", "set", "--study", str(tmp_path / "s")]
    judged = ["--objective", "auroc", "--validation-data", str(validation)]
    result = runner.invoke(app, [*args, "--trials", "2", "--max-epochs", "1", *judged])
    assert result.exit_code == 0, result.output
    best = float(result.output.split("best ")[1].split()[0])
    assert 0.0 <= best <= 1.0
    assert "| AUROC |" in (tmp_path / "s" / "report.md").read_text()
    with pytest.raises(ConfigurationError, match="validation: the auroc objective needs"):
        run_search(dataset, "set", tmp_path / "t", 1, objective="auroc")
