"""Fixtures several test modules share."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmguard.simulation import ScenarioPreset
from swarmguard.simulation.generate import DatasetJob, generate_dataset

#: Tiny kinematic swarms: what the training, search, ablation and Ray tests train on.
SMALL = ScenarioPreset(name="small", robots=(3, 5), max_steps=6, dynamics="kinematic")


@pytest.fixture(scope="session")
def small_preset() -> ScenarioPreset:
    """:data:`SMALL`."""
    return SMALL


@pytest.fixture(scope="session")
def small_training_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Eight normal runs of :data:`SMALL`, split 6 train / 2 validation (seed 4)."""
    folder = tmp_path_factory.mktemp("data") / "normal"
    job = DatasetJob(8, SMALL, seed=4, splits=(("train", 6), ("validation", 2)), shard_size=4)
    return generate_dataset(folder, job, workers=1)
