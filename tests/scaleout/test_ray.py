"""Scale-out on Ray: a local instance bound to 127.0.0.1 gives the local backend's results."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from swarmguard.data import read_dataset
from swarmguard.errors import ConfigurationError
from swarmguard.scaleout import RayExecutor, executor_for
from swarmguard.simulation import PRESETS
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.training import TrainingConfig
from swarmguard.training.ablation import run_ablation
from swarmguard.training.search import run_search

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # Ray on 127.0.0.1 only
ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def pool() -> Iterator[RayExecutor]:
    executor = RayExecutor(cpus=2)  # no traffic leaves this machine
    assert {node["NodeManagerAddress"] for node in ray.nodes()} == {"127.0.0.1"}
    yield executor
    executor.shutdown()


@pytest.fixture(scope="module")
def dataset(small_training_data: Path) -> Path:
    return small_training_data


def test_a_simulation_on_ray_is_the_local_one(pool: RayExecutor, tmp_path: Path) -> None:
    job = DatasetJob(30, PRESETS["sim"], ("sneaky", "spoofing"), seed=3, shard_size=10)
    local = read_dataset(generate_dataset(tmp_path / "local", job, workers=1))
    remote = read_dataset(generate_dataset(tmp_path / "ray", job, pool=pool))
    assert remote.fingerprint == local.fingerprint
    assert remote.steps.equals(local.steps) and remote.robots.equals(local.robots)


def test_an_ablation_on_ray_gives_the_local_figures(
    pool: RayExecutor, dataset: Path, tmp_path: Path
) -> None:
    config = TrainingConfig(epochs=1, batch_size=128, learning_rate=0.005, patience=1)
    settings = {"ablations": ["lloyd-target"], "networks": 2, "config": config}
    local = run_ablation(dataset, tmp_path / "local", **settings)
    remote = run_ablation(dataset, tmp_path / "ray", pool=pool, **settings)
    for mine, theirs in zip(local[0].figures, remote[0].figures, strict=True):
        np.testing.assert_array_equal(mine, theirs)


def test_a_search_on_ray_finds_what_the_local_one_finds(
    pool: RayExecutor, dataset: Path, tmp_path: Path
) -> None:
    settings = {"trials": 2, "max_epochs": 1, "pruner": "none"}
    local = run_search(dataset, "set", tmp_path / "local", **settings)
    remote = run_search(dataset, "set", tmp_path / "ray", backend="ray", **settings)
    assert remote.best_value == local.best_value and remote.best == local.best


def test_backends_are_named_and_ray_missing_is_explained(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ConfigurationError, match="backend"):
        executor_for("slurm", None, 1)
    with pytest.raises(ConfigurationError, match="address: only with backend 'ray'"):
        executor_for("local", "10.0.0.1:6379", 1)
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ConfigurationError, match=r"pip install -e \"\.\[ray\]\""):
        RayExecutor()
