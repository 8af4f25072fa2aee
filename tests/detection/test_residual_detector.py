"""A detector of the one-step residual: calibrated, saved, judging offline and online alike, a
restart that goes on with the wheels' state, and the places that refuse it; and the CLI's
``train --model residual`` end to end."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from typer.testing import CliRunner

from swarmguard.bridge import Broadcast
from swarmguard.bridge.bus import LogRecorder
from swarmguard.cli import app
from swarmguard.cli.bridge import area_toml
from swarmguard.data import DatasetWriter, read_dataset, read_tables
from swarmguard.detection import (
    OnlineDetector,
    OutsideEnvelopeWarning,
    calibrate_detector,
    load_detector,
    sample_actions,
    save_detector,
    score_residuals,
    score_run,
)
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.models import ResidualModel, load_residual_model
from swarmguard.simulation import load_preset
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.training import train_residual_model

runner = CliRunner()


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Runs of the identified lab, a residual model fitted to some and a detector of it."""
    root = tmp_path_factory.mktemp("residual-detector")
    jobs = {
        "train": DatasetJob(30, load_preset("hera-lab"), seed=1),
        "tuning": DatasetJob(30, load_preset("hera-lab-cautious"), seed=2),
        "test": DatasetJob(6, load_preset("hera-lab"), antagonists=("weibull",), seed=3),
    }
    paths = {name: generate_dataset(root / name, job, workers=1) for name, job in jobs.items()}
    paths["model"] = root / "residual.pt"
    train_residual_model(paths["train"], paths["model"], epochs=4)
    model, metadata = load_residual_model(paths["model"])
    detector = calibrate_detector(
        model, metadata, read_dataset(paths["tuning"]), criterion="joint", fpr=0.2
    )
    paths["detector"] = save_detector(root / "residual.detector", detector)
    return paths


def test_a_residual_detector_is_saved_and_scores_as_the_model(lab: dict[str, Path]) -> None:
    detector = load_detector(lab["detector"])
    assert isinstance(detector.model, ResidualModel)
    assert detector.model.hyperparameters["prediction"]["dynamics"] == "hera"
    test = read_dataset(lab["test"])
    scores = detector.score(test)
    direct = score_residuals(detector.model, test)
    np.testing.assert_array_equal(scores.log_likelihood, direct.log_likelihood)
    assert detector.decide(scores).verdict.shape == (len(scores),)
    with pytest.raises(InputError, match="trained on this data"):
        model, metadata = load_residual_model(lab["model"])
        calibrate_detector(model, metadata, read_dataset(lab["train"]), criterion="joint")


def _online_run(online: OnlineDetector, run, steps: range) -> list[np.ndarray]:
    ids = np.arange(run.broadcast.shape[1])
    return [
        online.update(step, ids, run.broadcast[step], run.polygon).log_likelihood for step in steps
    ]


def test_online_scores_equal_offline_ones_and_survive_a_restart(lab: dict[str, Path]) -> None:
    detector = load_detector(lab["detector"])
    test = read_dataset(lab["test"])
    offline = detector.score(test)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        for run_id in test.runs["run_id"].tolist():
            run = test.arrays(run_id)
            steps = run.broadcast.shape[0]
            online = OnlineDetector(detector)
            updates = _online_run(online, run, range(steps))
            rows = np.flatnonzero(offline.run_id == run_id)[
                np.argsort(offline.robot[offline.run_id == run_id])
            ]
            for step in range(1, steps):
                np.testing.assert_allclose(
                    updates[step], offline.log_likelihood[rows, step - 1], atol=1e-3
                )
            half = steps // 2
            first = OnlineDetector(detector)
            _online_run(first, run, range(half))
            restarted = OnlineDetector(detector)
            restarted.restore(first.state())
            np.testing.assert_array_equal(
                _online_run(restarted, run, range(half, steps))[-1], updates[-1]
            )


def test_what_cannot_take_a_residual_detector_says_so(lab: dict[str, Path]) -> None:
    detector = load_detector(lab["detector"])
    with pytest.raises(ConfigurationError, match="no context of neighbours"):
        detector.reading(4)
    unknowing = dataclasses.replace(detector, model=ResidualModel())
    with pytest.raises(InputError, match="no prediction settings"):
        OnlineDetector(unknowing)


def test_pictures_draw_the_predicted_step_plus_residuals(lab: dict[str, Path]) -> None:
    detector = load_detector(lab["detector"])
    square = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]]
    drawn = sample_actions(detector.model, square, [[0.5, 0.5], [2.5, 2.0]], n=200, seed=1)
    assert drawn.shape == (200, 2, 2)
    towards_centroid = np.array([[1.0, 0.9], [-0.9, -0.4]])  # each cell's centroid is that way
    assert (np.einsum("nrk,rk->nr", drawn, towards_centroid).mean(axis=0) > 0).all()


def test_the_cli_trains_calibrates_and_evaluates_a_residual_detector(
    lab: dict[str, Path], tmp_path: Path
) -> None:
    model, detector = tmp_path / "r.pt", tmp_path / "r.detector"
    train = f"train --model residual --data {lab['train']} --out {model}".split()
    trained = runner.invoke(app, [*train, "--epochs", "2"])
    assert trained.exit_code == 0, trained.output
    assert "one-step residual" in trained.output and model.is_file()
    calibrate = f"calibrate --model {model} --data {lab['tuning']} --criterion joint --fpr 0.2"
    calibrated = runner.invoke(app, [*calibrate.split(), "--out", str(detector)])
    assert calibrated.exit_code == 0, calibrated.output
    evaluate = f"evaluate --detector {detector} --data {lab['test']} --out {tmp_path / 'report'}"
    evaluated = runner.invoke(app, evaluate.split())
    assert evaluated.exit_code == 0, evaluated.output
    assert (tmp_path / "report" / "report.md").is_file()
    refused = runner.invoke(app, [*train, "--patience", "3"])
    assert refused.exit_code != 0 and "--patience" in refused.output


def test_one_run_scores_as_online_bit_for_bit_and_the_watcher_replays_it(
    lab: dict[str, Path], tmp_path: Path
) -> None:
    detector = load_detector(lab["detector"])
    run = read_dataset(lab["test"]).arrays(0)
    offline = score_run(detector.model, run.polygon, run.broadcast)
    online = OnlineDetector(detector)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        updates = _online_run(online, run, range(run.broadcast.shape[0]))
    for step in range(1, run.broadcast.shape[0]):
        np.testing.assert_array_equal(updates[step], offline.log_likelihood[:, step - 1])
    log = tmp_path / "run.lcmlog"
    with LogRecorder(log) as recorder:
        for step, positions in enumerate(run.broadcast):
            for robot, (x, y) in enumerate(positions.tolist()):
                message = Broadcast(robot + 1, step, x, y).encode()
                recorder.write("/robot/euler", message, 1e9 + 3 * step)
    area = tmp_path / "area.toml"
    area.write_text(area_toml(run.polygon, list(range(1, run.broadcast.shape[1] + 1)), 3.0))
    replayed = runner.invoke(
        app,
        [
            "watch",
            "--log",
            str(log),
            "--area",
            str(area),
            "--detector",
            str(lab["detector"]),
            "--out",
            str(tmp_path / "replayed"),
        ],
    )
    assert replayed.exit_code == 0, replayed.output
    decided = detector.decide(detector.score(read_dataset(tmp_path / "replayed")))
    np.testing.assert_array_equal(decided.first_flag_step, detector.decide(offline).first_flag_step)


def test_online_it_takes_lost_broadcasts_late_robots_and_exclusions(lab: dict[str, Path]) -> None:
    """A robot silent at one boundary has no action into or out of it, one that joins late is
    scored from its second boundary, and one the swarm leaves out is not scored (those it
    displaced settle), while the others go on being scored."""
    detector = load_detector(lab["detector"])
    run = read_dataset(lab["test"]).arrays(1)
    ids = np.arange(run.broadcast.shape[1])
    online = OnlineDetector(detector)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        late = ids[-1]
        first = online.update(0, ids[:-1], run.broadcast[0, :-1], run.polygon)
        assert late not in first.robot_ids
        joined = online.update(1, ids, run.broadcast[1], run.polygon)
        assert np.isnan(joined.log_likelihood[-1]) and np.isfinite(joined.log_likelihood[:-1]).all()
        silent = online.update(2, ids[1:], run.broadcast[2, 1:], run.polygon)
        assert np.isfinite(silent.log_likelihood).all()  # the late robot is scored now
        back = online.update(3, ids, run.broadcast[3], run.polygon)
        assert np.isnan(back.log_likelihood[0])  # no action out of a boundary it missed
        left_out = online.update(4, ids, run.broadcast[4], run.polygon, excluded_ids=[ids[1]])
        assert np.isnan(left_out.log_likelihood[1]) and np.isfinite(left_out.log_likelihood).any()


def test_a_watched_run_with_lost_broadcasts_scores_offline_as_it_scored_live(
    lab: dict[str, Path], tmp_path: Path
) -> None:
    """Offline, a lost broadcast is held as the watcher holds it (up to three boundaries):
    the robot still drives and takes its cell, and only actions with a broadcast at both ends
    are scored."""
    detector = load_detector(lab["detector"])
    tables = read_tables(lab["test"])
    steps = tables.steps.to_pandas()
    run_id = int(steps["run_id"].min())
    lost = (steps["run_id"] == run_id) & (
        ((steps["robot"] == 0) & (steps["step"] == 2))
        | ((steps["robot"] == 1) & steps["step"].between(1, 5))  # past the hold
    )
    for axis in ("broadcast_x", "broadcast_y"):
        column = tables.steps.schema.get_field_index(axis)
        values = np.where(lost, np.nan, steps[axis].to_numpy())
        tables = dataclasses.replace(
            tables, steps=tables.steps.set_column(column, axis, pa.array(values))
        )
    writer = DatasetWriter(tmp_path / "watched", {"command": "test"})
    writer.write_shard(0, tables)
    watched = read_dataset(writer.finish())
    offline = score_residuals(detector.model, watched, runs=[run_id])
    run = watched.arrays(run_id)
    online = OnlineDetector(detector)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        for step, positions in enumerate(run.broadcast):
            arrived = np.flatnonzero(np.isfinite(positions).all(axis=1))
            update = online.update(step, arrived, positions[arrived], run.polygon)
            if step == 0:
                continue
            live = np.full(len(positions), np.nan)
            live[update.robot_ids] = update.log_likelihood
            np.testing.assert_allclose(offline.log_likelihood[:, step - 1], live, atol=1e-4)
            np.testing.assert_array_equal(offline.valid[:, step - 1], np.isfinite(live))
    assert not offline.valid[0, 1:3].any() and not offline.valid[1, :6].any()
    assert offline.valid[1, 6:].any() and offline.valid[0, 3:].all()


def test_asking_for_exclusion_evidence_changes_nothing_the_detector_remembers(
    lab: dict[str, Path],
) -> None:
    detector = load_detector(lab["detector"])
    run = read_dataset(lab["test"]).arrays(2)
    ids = np.arange(run.broadcast.shape[1])
    plain, asked = OnlineDetector(detector), OnlineDetector(detector)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        for step, positions in enumerate(run.broadcast):
            evidence = asked.exclusion_evidence(step, ids, positions, [0])
            assert np.isnan(evidence) if step == 0 else np.isfinite(evidence)
            expected = plain.update(step, ids, positions, run.polygon)
            got = asked.update(step, ids, positions, run.polygon)
            np.testing.assert_array_equal(got.log_likelihood, expected.log_likelihood)
    assert asked.state() == plain.state()
