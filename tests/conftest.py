"""Fixtures several test modules share.

The published data (``../shared/lab-runs``, ``../shared/reference-sample``) lies beside the
repository in CI and on the developers' machines, never in a user's clone. Tests reach it only
through :func:`shared_folder` (or the fixtures built on it), which skips a test, naming the
folder, when it is absent; ``pytest --shared EMPTY_FOLDER`` shows what a user's clone runs.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmguard.simulation import ScenarioPreset
from swarmguard.simulation.generate import DatasetJob, generate_dataset

#: Where the shared folder lies unless ``--shared`` says otherwise: beside the repository.
DEFAULT_SHARED = Path(__file__).resolve().parents[2] / "shared"
#: Files of the reference sample that are not pickles.
NOT_PICKLES = ("README.md", "LICENSE", "hw_config.yaml")

#: Tiny kinematic swarms: what the training, search, ablation and Ray tests train on.
SMALL = ScenarioPreset(name="small", robots=(3, 5), max_steps=6, dynamics="kinematic")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--shared",
        type=Path,
        default=DEFAULT_SHARED,
        help="The shared folder with lab-runs/ and reference-sample/ (default: ../shared "
        "beside the repository); tests that need a missing part of it skip.",
    )


def shared_folder(config: pytest.Config, name: str) -> Path | None:
    """``name`` (e.g. ``"lab-runs"``) in the shared folder, or None where it is absent."""
    folder = config.getoption("shared") / name
    return folder if folder.is_dir() else None


def _missing(name: str) -> str:
    return f"needs ../shared/{name}, which a user's clone does not have"


def _require_shared(config: pytest.Config, name: str) -> Path:
    folder = shared_folder(config, name)
    if folder is None:
        pytest.skip(_missing(name))
    return folder


@pytest.fixture(scope="session")
def lab_runs(pytestconfig: pytest.Config) -> Path:
    """``../shared/lab-runs``: the 72 development runs; the test skips where it is absent."""
    return _require_shared(pytestconfig, "lab-runs")


@pytest.fixture(scope="session")
def reference_sample(pytestconfig: pytest.Config) -> Path:
    """``../shared/reference-sample``: a few published pickles; skips where it is absent."""
    return _require_shared(pytestconfig, "reference-sample")


def _pickles(sample: Path) -> list[Path]:
    return sorted(p for p in sample.rglob("*") if p.is_file() and p.name not in NOT_PICKLES)


@pytest.fixture(scope="session")
def sample_pickles(reference_sample: Path) -> list[Path]:
    """Every pickle of the reference sample: its files less the README, LICENSE and YAML."""
    return _pickles(reference_sample)


#: The fixtures that reach the shared folder; a test using one is marked ``needs_shared``.
SHARED_FIXTURES = frozenset({"lab_runs", "reference_sample", "sample_pickles", "sample_pickle"})


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "needs_shared: reads the shared folder (set by conftest)")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if SHARED_FIXTURES.intersection(getattr(item, "fixturenames", ())):
            item.add_marker("needs_shared")


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """A test taking ``sample_pickle`` runs once per pickle of the reference sample (its path
    relative to the sample as the id), or is skipped once, with the reason, without it."""
    if "sample_pickle" not in metafunc.fixturenames:
        return
    sample = shared_folder(metafunc.config, "reference-sample")
    if sample is None:
        skipped = pytest.param(None, marks=pytest.mark.skip(reason=_missing("reference-sample")))
        metafunc.parametrize("sample_pickle", [skipped])
        return
    pickles = _pickles(sample)
    metafunc.parametrize(
        "sample_pickle", pickles, ids=[str(p.relative_to(sample)) for p in pickles]
    )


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
