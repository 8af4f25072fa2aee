"""Importing the published sample (the reference_sample fixture) and replaying it."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.data import read_dataset
from swarmguard.data.importers.reference import find_sources, import_reference
from swarmguard.errors import DatasetError
from swarmguard.simulation.replay import replay_dataset

runner = CliRunner()


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory, reference_sample: Path) -> Path:
    out = tmp_path_factory.mktemp("imported")
    report = import_reference(reference_sample, out)
    assert report.errors == {}
    return out


def test_every_sample_run_imports_with_its_counts(imported: Path) -> None:
    expected = {"training": 5, "tuning": 10, "hardware": 6, "test-brute_force": 2,
                "test-sneaky": 2, "test-weibull": 2, "test-aggressive_weibull": 2,
                "test-spoofing": 2}  # fmt: skip
    for name, count in expected.items():
        dataset = read_dataset(imported / name)
        assert len(dataset.runs) == count, name
        per_run = dataset.robots.groupby("run_id").size()
        assert (per_run == dataset.runs.set_index("run_id").n_robots).all()
        steps = dataset.steps.groupby("run_id").step.max()
        assert (steps == dataset.runs.set_index("run_id").n_steps).all()


def test_settings_come_from_the_folder_configs(imported: Path) -> None:
    training = read_dataset(imported / "training").runs
    assert (training.control_intervals_per_step == 14).all()
    assert (training.max_steps == 10).all() and (training.convergence_threshold_m == 0.05).all()
    tuning = read_dataset(imported / "tuning").runs
    assert (tuning.control_intervals_per_step == 15).all()
    assert (tuning.max_steps == 50).all() and (tuning.convergence_threshold_m == 0.075).all()
    hardware = read_dataset(imported / "hardware").runs
    assert (hardware.max_steps == 15).all() and (hardware.convergence_threshold_m == 0.05).all()


def test_test_and_hardware_runs_hold_one_antagonist_identified_by_class(imported: Path) -> None:
    for name, kind in [("test-brute_force", "brute_force"), ("test-sneaky", "sneaky"),
                       ("test-weibull", "weibull"), ("test-aggressive_weibull",
                       "aggressive_weibull"), ("test-spoofing", "spoofing")]:  # fmt: skip
        robots = read_dataset(imported / name).robots
        antagonists = robots[robots.is_antagonist]
        assert antagonists.groupby("run_id").size().eq(1).all(), name
        assert (antagonists.behaviour == kind).all(), name
        assert np.isfinite(antagonists[["roi_x", "roi_y"]].to_numpy()).all()
    hardware = read_dataset(imported / "hardware")
    antagonists = hardware.robots[hardware.robots.is_antagonist]
    assert antagonists.groupby("run_id").size().eq(1).all()
    legacy_sneaky = antagonists[antagonists.run_id < 48]
    assert (legacy_sneaky.behaviour == "sneaky").all() and (legacy_sneaky.label == 1).all()


def test_spoofing_broadcast_differs_from_the_truth_while_it_spoofs(imported: Path) -> None:
    dataset = read_dataset(imported / "test-spoofing")
    for run_id in dataset.runs.run_id:
        arrays = dataset.arrays(int(run_id))
        spoofer = int(np.flatnonzero(arrays.behaviours == "spoofing")[0])
        gap = np.hypot(*(arrays.broadcast[:, spoofer] - arrays.true[:, spoofer]).T)
        assert gap[0] == 0.0 and gap[1:4].min() > 0.05
        normal = np.flatnonzero(arrays.behaviours == "normal")
        np.testing.assert_array_equal(arrays.broadcast[:, normal], arrays.true[:, normal])


def test_hardware_runs_keep_ids_time_stamps_and_intermediate_positions(imported: Path) -> None:
    dataset = read_dataset(imported / "hardware")
    full = dataset.runs[dataset.runs.preset == "published-hardware-full"].run_id
    assert len(full) == 3
    robots = dataset.robots[dataset.robots.run_id.isin(full)]
    assert (robots.hardware_id >= 0).all()
    steps = dataset.steps[dataset.steps.run_id.isin(full)]
    assert steps.intermediate_x.map(len).max() >= 2
    first = dataset.arrays(int(full.iloc[0])).time_s
    assert np.all(np.diff(first) > 2.0) and not np.allclose(first, 3 * np.arange(len(first)))


def test_replay_reproduces_the_published_runs(imported: Path) -> None:
    targets = {"normal", "brute_force", "sneaky", "spoofing"}
    for name in ("tuning", "training", "test-brute_force", "test-sneaky", "test-spoofing"):
        summary = replay_dataset(read_dataset(imported / name)).summary()
        for group, stats in summary.items():
            kind = group.removeprefix("normal (in ").split(" ")[0]
            assert kind in targets or group.startswith("normal"), group
            assert stats["median"] < 1e-3 and stats["p99"] < 1e-2, (name, group, stats)
    weibull = replay_dataset(read_dataset(imported / "test-weibull")).summary()
    assert weibull["weibull"]["max"] < 0.05  # reported without a target; published quadrature


def test_replay_refuses_real_robot_runs(imported: Path) -> None:
    with pytest.raises(DatasetError, match="no simulated run"):
        replay_dataset(read_dataset(imported / "hardware"))


def test_bad_files_are_reported_and_the_rest_imported(
    reference_sample: Path, tmp_path: Path
) -> None:
    source = tmp_path / "test_data" / "sneaky"
    source.mkdir(parents=True)
    published = reference_sample / "simulation_data/test_data/sneaky"
    shutil.copy(published / "rs_0", source / "rs_0")
    shutil.copy(published / "config", source / "config")
    (source / "rs_1").write_bytes((published / "rs_1").read_bytes()[:500])

    class Hostile:
        def __reduce__(self) -> tuple:
            return (shutil.rmtree, (str(tmp_path / "victim"),))

    (tmp_path / "victim").mkdir()
    (source / "rs_2").write_bytes(pickle.dumps({"swarm_robots": [Hostile()]}))
    result = runner.invoke(
        app, ["import-reference", str(tmp_path / "test_data"), str(tmp_path / "out")]
    )
    assert result.exit_code == 1
    assert "rs_1" in result.output and "rs_2" in result.output
    assert "2 file(s) could not be imported" in result.output
    assert (tmp_path / "victim").is_dir()  # the hostile file ran nothing
    assert len(read_dataset(tmp_path / "out" / "test-sneaky").runs) == 1


def test_cli_import_and_replay(reference_sample: Path, tmp_path: Path) -> None:
    published = reference_sample / "simulation_data/test_data/brute_force"
    result = runner.invoke(app, ["import-reference", str(published), str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert f"dataset: {tmp_path / 'test-brute_force'} (2 runs)" in result.output
    replayed = runner.invoke(
        app, ["replay", str(tmp_path / "test-brute_force"), "--figure", str(tmp_path / "worst.png")]
    )
    assert replayed.exit_code == 0, replayed.output
    assert "brute_force" in replayed.output
    assert (tmp_path / "worst.png").stat().st_size > 10_000


def test_sources_are_refused_when_they_hold_no_runs(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no published run file"):
        find_sources(tmp_path)
    with pytest.raises(DatasetError, match="does not exist"):
        find_sources(tmp_path / "missing")
