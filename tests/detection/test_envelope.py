"""A detector's envelope: recorded at training and calibration, and said once when left."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from swarmguard.bridge import ObeyedFlagsWarning
from swarmguard.cli import app
from swarmguard.cli.app import ENVELOPE_WARNINGS_SHOWN, _exit_on_error
from swarmguard.data import read_dataset
from swarmguard.detection import (
    Envelope,
    OnlineDetector,
    OutsideEnvelopeWarning,
    calibrate_detector,
    load_detector,
    save_detector,
    score_dataset,
)
from swarmguard.errors import InputError
from swarmguard.evaluation import judge
from swarmguard.models import build_model, load_model
from swarmguard.simulation import ScenarioPreset
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.training import TrainingConfig, load_training_data, train

SMALL = ScenarioPreset(name="small", robots=(3, 5), max_steps=6, dynamics="kinematic")
LARGER = dataclasses.replace(SMALL, name="larger", robots=(8, 9))


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("envelope")
    jobs = {
        "tuning": DatasetJob(24, SMALL, seed=5, shard_size=24),
        "inside": DatasetJob(4, SMALL, seed=6),
        "larger": DatasetJob(4, LARGER, seed=7),
    }
    return {name: generate_dataset(root / name, job, workers=1) for name, job in jobs.items()}


@pytest.fixture(scope="module")
def detector(folders: dict[str, Path]):
    torch.manual_seed(0)
    model = build_model("set", row_hidden=[8], embedding=4, transforms=1, bins=4, hidden=[8])
    tuning = read_dataset(folders["tuning"])
    return calibrate_detector(model, {}, tuning, criterion="mean", fpr=0.1)


def test_the_envelope_of_runs_and_how_a_run_leaves_it(folders: dict[str, Path]) -> None:
    runs = read_dataset(folders["tuning"]).runs
    envelope = Envelope.of_runs(runs)
    assert envelope.robots == (runs.n_robots.min(), runs.n_robots.max())
    assert envelope.steps[1] == runs.n_steps.max() <= 6 and envelope.presets == ("small",)
    assert Envelope.from_dict(envelope.to_dict()) == envelope
    low, high = envelope.area_per_robot_m2
    inside = {"n_robots": 4, "n_steps": 3, "area_m2": 4 * (low + high) / 2}
    assert envelope.departures(**inside) == {}
    assert set(envelope.departures(n_robots=40, n_steps=200, area_m2=40 * high * 2)) == {
        "robots",
        "steps",
        "area",
    }
    assert envelope.runs_outside(runs) is None
    assert envelope.runs_outside(read_dataset(folders["larger"]).runs).startswith("4 of 4 runs")
    with pytest.raises(InputError, match="envelope"):
        Envelope.from_dict({"robots": [3]})
    with pytest.raises(InputError, match="runs: expected a runs table"):
        Envelope.of_runs(runs.iloc[:0])


def test_calibration_and_training_record_their_envelopes(
    folders: dict[str, Path], detector, small_training_data: Path, tmp_path: Path
) -> None:
    tuning = Envelope.of_runs(read_dataset(folders["tuning"]).runs)
    assert detector.envelopes == {"tuning": tuning}
    again = load_detector(save_detector(tmp_path / "d.detector", detector))
    assert again.envelopes == {"tuning": tuning}
    model = build_model("set", row_hidden=[8], embedding=4, transforms=1, bins=4, hidden=[8])
    samples = load_training_data(small_training_data, model.encoder)
    result = train(samples, "set", tmp_path / "m.pt", TrainingConfig(epochs=1, batch_size=64),
                   {"row_hidden": [8], "embedding": 4, "transforms": 1, "bins": 4,
                    "hidden": [8]})  # fmt: skip
    training = read_dataset(small_training_data).runs
    recorded = Envelope.from_dict(load_model(result.model_path)[1]["envelope"])
    assert recorded == Envelope.of_runs(training[training.split == "train"])


def test_evaluation_warns_once_per_dataset_that_leaves_it(
    folders: dict[str, Path], detector
) -> None:
    datasets = {name: read_dataset(folders[name]) for name in ("inside", "larger")}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        judge({"tiny": detector}, datasets)
    said = [str(w.message) for w in caught if issubclass(w.category, OutsideEnvelopeWarning)]
    assert len(said) == 1 and said[0].startswith("detector 'tiny' on larger: calibrated on 3-5")
    assert "4 of 4 runs" in said[0] and "robots (3-5)" in said[0]


def test_the_online_detector_warns_once_per_way_a_swarm_leaves_it(detector) -> None:
    online = OnlineDetector(detector)
    steps = detector.envelopes["tuning"].steps[1]
    square = [[0, 0], [6, 0], [6, 6], [0, 6]]
    rng = np.random.default_rng(0)
    positions = rng.uniform(1, 5, size=(8, 2))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for step in range(steps + 4):
            online.update(step, np.arange(8), positions + 0.01 * step, square)
    said = [str(w.message) for w in caught if issubclass(w.category, OutsideEnvelopeWarning)]
    assert [line.split(": ")[-1].split(" (")[0] for line in said].count("8 robots") == 1
    assert sum(f"{steps + 1} steps (at most {steps})" in line for line in said) == 1
    assert all(line.startswith("swarm 0 at step") for line in said)


def test_a_swarm_inside_it_is_not_warned_of(folders: dict[str, Path], detector) -> None:
    run = read_dataset(folders["inside"]).arrays(0)
    online = OnlineDetector(detector)
    with warnings.catch_warnings():
        warnings.simplefilter("error", OutsideEnvelopeWarning)
        for step, positions in enumerate(run.broadcast):
            online.update(step, np.arange(len(positions)), positions, run.polygon)


def test_evaluate_prints_the_warning_as_a_line(
    folders: dict[str, Path], detector, tmp_path: Path
) -> None:
    path = save_detector(tmp_path / "tiny.detector", detector)
    arguments = ["evaluate", "--detector", str(path), "--data", str(folders["larger"])]
    result = CliRunner().invoke(app, [*arguments, "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert "warning: detector" in result.output and "not promised there" in result.output


def test_evaluation_counts_only_the_runs_it_judges(folders: dict[str, Path], detector) -> None:
    larger = read_dataset(folders["larger"])
    chosen = larger.runs.run_id.tolist()[:2]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        judge(  # as evaluate calls it: the scorer picks the runs
            {"tiny": detector},
            {"larger": larger},
            scorer=lambda model, name, dataset: score_dataset(model, dataset, runs=chosen),
        )
    said = [str(w.message) for w in caught if issubclass(w.category, OutsideEnvelopeWarning)]
    assert len(said) == 1 and "2 of 2 runs" in said[0]


def test_a_command_prints_the_first_envelope_warnings_then_how_many_more(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with _exit_on_error("evaluate"):
        for swarm in range(ENVELOPE_WARNINGS_SHOWN + 3):
            warnings.warn(f"swarm {swarm} at step 0: outside", OutsideEnvelopeWarning, stacklevel=1)
    printed = capsys.readouterr().err
    assert f"swarm {ENVELOPE_WARNINGS_SHOWN - 1} at step 0" in printed
    assert f"swarm {ENVELOPE_WARNINGS_SHOWN} at step 0" not in printed
    assert "3 more like these" in printed


def test_a_command_prints_the_inferred_countermeasure_as_a_warning_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with _exit_on_error("watch"):
        warnings.warn("step 8: the robots moved as if", ObeyedFlagsWarning, stacklevel=1)
    assert "warning: step 8: the robots moved as if" in capsys.readouterr().err
