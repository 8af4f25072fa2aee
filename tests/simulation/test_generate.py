"""The dataset factory: tables that match the runs, worker-count independence, resume."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarmguard.data import read_dataset, read_tables
from swarmguard.errors import ConfigurationError, DatasetError
from swarmguard.simulation import PRESETS, ScenarioPreset, SimulationConfig, simulate
from swarmguard.simulation.export import result_tables
from swarmguard.simulation.generate import DatasetJob, generate_dataset, paper_jobs

SMALL = ScenarioPreset(name="small", robots=(3, 5), max_steps=6, dynamics="kinematic")


def assert_same_tables(first: Path, second: Path) -> None:
    a, b = read_tables(first), read_tables(second)
    for name in ("runs", "robots", "steps"):
        assert getattr(a, name).to_pandas().equals(getattr(b, name).to_pandas()), name


def test_tables_hold_exactly_the_simulated_runs() -> None:
    scenarios = [PRESETS["sim"].sample(seed, antagonists=["spoofing"]) for seed in range(3)]
    result = simulate(scenarios, SimulationConfig(max_steps=8))
    tables = result_tables(result, first_run_id=10, preset="sim", split="test")
    runs, robots, steps = (t.to_pandas() for t in (tables.runs, tables.robots, tables.steps))
    assert runs.run_id.tolist() == [10, 11, 12]
    assert len(steps) == int(np.sum(result.n_robots * (result.n_steps + 1)))
    for index in range(3):
        run = result.run(index)
        rows = steps[steps.run_id == 10 + index].sort_values(["step", "robot"])
        broadcast = rows[["broadcast_x", "broadcast_y"]].to_numpy().reshape(run.n_steps + 1, -1, 2)
        np.testing.assert_array_equal(broadcast, run.broadcast_positions)
        targets = rows[["target_x", "target_y"]].to_numpy().reshape(run.n_steps + 1, -1, 2)
        np.testing.assert_array_equal(targets[:-1], run.targets)
        assert np.isnan(targets[-1]).all()
        spoofers = robots[(robots.run_id == 10 + index) & (robots.behaviour == "spoofing")]
        assert len(spoofers) == 1 and spoofers.label.iloc[0] == 5
        np.testing.assert_allclose(rows.time_s.unique(), 3.0 * np.arange(run.n_steps + 1))
    assert json.loads(runs.parameters_json[0])["simulation"]["max_steps"] == 8


def test_the_dataset_is_the_same_for_any_number_of_workers(tmp_path: Path) -> None:
    job = DatasetJob(
        runs=8, preset=SMALL, antagonists=("sneaky", "brute_force"), seed=3, shard_size=2
    )
    generate_dataset(tmp_path / "one", job, workers=1)
    generate_dataset(tmp_path / "two", job, workers=2)
    assert_same_tables(tmp_path / "one", tmp_path / "two")
    dataset = read_dataset(tmp_path / "two")
    assert dataset.runs.run_id.tolist() == list(range(8))
    assert (dataset.robots.groupby("run_id").is_antagonist.sum() == 1).all()


def test_a_rerun_resumes_and_a_different_job_is_refused(tmp_path: Path) -> None:
    job = DatasetJob(runs=6, preset=SMALL, seed=1, shard_size=2)
    generate_dataset(tmp_path / "whole", job, workers=1)
    seen: list[int] = []
    generate_dataset(tmp_path / "whole", job, workers=1, progress=seen.append)
    assert seen == [6]  # nothing left to do
    with pytest.raises(DatasetError, match="different dataset"):
        generate_dataset(tmp_path / "whole", DatasetJob(runs=6, preset=SMALL, seed=2), workers=1)


#: ``python DIES_AT.py K ARGS...`` runs ``swarmguard ARGS...`` and kills itself with SIGKILL as
#: its K-th Parquet file (1-based, three a shard: runs, robots, steps) is about to be written:
#: a crash at a known point, however fast the simulation.
DIES_AT = """
import os, signal, sys
import swarmguard.data.store as store
from swarmguard.cli import main
kill_at, written = int(sys.argv[1]), []
write = store._write_parquet

def write_or_die(path, table):
    written.append(path)
    if len(written) == kill_at:
        os.kill(os.getpid(), signal.SIGKILL)
    write(path, table)

store._write_parquet = write_or_die
sys.argv = ["swarmguard", *sys.argv[2:]]
main()
"""


#: 110 runs: shards of 50, 50 and 10 runs.
SIMULATE = ["simulate", "--runs", "110", "--preset", "hardware", "--antagonists", "sneaky,spoofing",
            "--seed", "5", "--workers", "1", "--set", "max_steps=8"]  # fmt: skip
ENV = {**os.environ, "PYTHONHASHSEED": "0"}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The dataset of :data:`SIMULATE`, written in one go."""
    out = tmp_path_factory.mktemp("uninterrupted") / "whole"
    subprocess.run([sys.executable, "-m", "swarmguard", *SIMULATE, "--out", str(out)], env=ENV,
                   check=True, capture_output=True)  # fmt: skip
    return out


@pytest.mark.parametrize(
    ("kill_at", "finished"), [(4, 1), (8, 2)], ids=["between-shards", "inside-a-shard"]
)
def test_resume_after_a_kill_gives_the_uninterrupted_dataset(
    uninterrupted: Path, tmp_path: Path, kill_at: int, finished: int
) -> None:
    (tmp_path / "dies_at.py").write_text(DIES_AT)
    interrupted = tmp_path / "interrupted"
    killed = subprocess.run(
        [sys.executable, str(tmp_path / "dies_at.py"), str(kill_at), *SIMULATE,
         "--out", str(interrupted)],
        env=ENV, capture_output=True, check=False,
    )  # fmt: skip
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()
    status = json.loads((interrupted / "manifest.json").read_text())
    assert status["status"] == "incomplete" and len(status["shards"]) == finished
    with pytest.raises(DatasetError, match="incomplete"):
        read_dataset(interrupted)
    kept = {path: _identity(path) for path in interrupted.glob("*/part-*.parquet")}
    assert len(kept) == kill_at - 1  # every file written before the kill, and no other
    subprocess.run([sys.executable, "-m", "swarmguard", *SIMULATE, "--out", str(interrupted)],
                   env=ENV, check=True, capture_output=True)  # fmt: skip
    assert_same_tables(interrupted, uninterrupted)
    finished_files = {path for path in kept if int(path.stem[5:]) < finished}
    assert len(finished_files) == 3 * finished
    for path in finished_files:  # resumed: the finished shards' files were kept, not rewritten
        assert _identity(path) == kept[path], path


def _identity(path: Path) -> tuple[int, int]:
    """A file's inode and modification time: both change when it is written anew."""
    stat = path.stat()
    return stat.st_ino, stat.st_mtime_ns


def test_paper_protocol_counts_scale() -> None:
    full = paper_jobs(seed=0)
    assert {name: job.runs for name, job in full.items()} == {
        "training": 475,
        "tuning": 100,
        "test-brute_force": 1000,
        "test-sneaky": 1000,
        "test-weibull": 1000,
        "test-aggressive_weibull": 1000,
        "test-spoofing": 1000,
    }
    assert full["training"].splits == (("train", 350), ("validation", 125))
    assert len({job.seed for job in full.values()}) == 7
    assert full["test-sneaky"].antagonists == ("sneaky",)
    small = paper_jobs(seed=0, scale=0.01)
    assert small["training"].splits == (("train", 4), ("validation", 1))
    more = paper_jobs(seed=0, scale=0.5, train_runs=1400)
    assert more["training"].splits == (("train", 700), ("validation", 62))
    assert more["training"].runs == 762 and more["tuning"].runs == 50
    calibrated = paper_jobs(seed=0, scale=0.5, tuning_runs=400)
    assert calibrated["tuning"].splits == (("tuning", 200),)
    assert calibrated["tuning"].seed == more["tuning"].seed  # the same runs, more of them
    assert calibrated["training"] == paper_jobs(seed=0, scale=0.5)["training"]
    with pytest.raises(ConfigurationError, match="train_runs"):
        paper_jobs(train_runs=0)
    with pytest.raises(ConfigurationError, match="tuning_runs"):
        paper_jobs(tuning_runs=0)


def test_paper_training_runs_take_the_published_training_layout() -> None:
    """SPEC §2: training runs stop after 10 steps or a 5 cm step; the others as the preset."""
    jobs = paper_jobs(seed=0)
    training, sim = jobs["training"].preset, PRESETS["sim"]
    assert (training.max_steps, training.convergence_threshold) == (10, 0.05)
    assert training.name == "sim+paper-training"
    assert (
        dataclasses.replace(training, name="sim", max_steps=50, convergence_threshold=0.075) == sim
    )
    assert all(job.preset == sim for name, job in jobs.items() if name != "training")
    short = dataclasses.replace(sim, max_steps=4)
    assert paper_jobs(seed=0, preset=short)["training"].preset.max_steps == 4


def test_a_script_read_from_stdin_can_generate(tmp_path: Path) -> None:
    script = (
        "from swarmguard.simulation import ScenarioPreset\n"
        "from swarmguard.simulation.generate import DatasetJob, generate_dataset\n"
        "preset = ScenarioPreset(robots=(3, 4), max_steps=3, dynamics='kinematic')\n"
        f"generate_dataset({str(tmp_path / 'out')!r}, DatasetJob(4, preset, shard_size=2),"
        " workers=2)\n"
    )
    subprocess.run(
        [sys.executable, "-"], input=script, text=True, check=True, capture_output=True, timeout=120
    )
    assert len(read_dataset(tmp_path / "out").runs) == 4
