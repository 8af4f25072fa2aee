"""The dataset factory: many seeded runs, simulated in parallel, written as resumable shards.

A :class:`DatasetJob` fixes everything about a dataset (preset, counts, antagonists, seed); its
runs are cut into fixed shards, each simulated as one batch and written atomically, so the
result is the same for any number of worker processes, and a rerun of an interrupted job
resumes where it stopped and ends with exactly the dataset an uninterrupted run writes.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import zlib
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import ExitStack
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from swarmguard.checks import check_count, check_positive
from swarmguard.data import DatasetTables, DatasetWriter
from swarmguard.errors import ConfigurationError
from swarmguard.simulation.deployment import simulate
from swarmguard.simulation.export import result_tables
from swarmguard.simulation.presets import PRESETS, ScenarioPreset

__all__ = [
    "PAPER_PROTOCOL",
    "PAPER_TRAINING_LAYOUT",
    "PAPER_TRAIN_RUNS",
    "PAPER_TUNING_RUNS",
    "DatasetJob",
    "generate_dataset",
    "paper_jobs",
    "simulate_shard",
    "worker_pool",
]

#: The paper's data protocol (SPEC §7): dataset name, runs, antagonist types, splits.
PAPER_PROTOCOL: tuple[tuple[str, int, tuple[str, ...], tuple[tuple[str, int], ...]], ...] = (
    ("training", 475, (), (("train", 350), ("validation", 125))),
    ("tuning", 100, (), (("tuning", 100),)),
    *(
        (f"test-{kind}", 1000, (kind,), (("test", 1000),))
        for kind in ("brute_force", "sneaky", "weibull", "aggressive_weibull", "spoofing")
    ),
)

#: Runs the paper trains on (the ``train`` split of its training dataset).
PAPER_TRAIN_RUNS = 350

#: Normal runs the paper calibrates its criteria on (its tuning dataset).
PAPER_TUNING_RUNS = 100

#: How the published training runs differ from its other runs (SPEC §2): at most 10 steps and a
#: 5 cm stop. (Their steps had 14 control intervals; ours keep the preset's, so the training
#: runs move as the tuning and test runs do.)
PAPER_TRAINING_LAYOUT = {"max_steps": 10, "convergence_threshold": 0.05}


@dataclass(frozen=True)
class DatasetJob:
    """Everything that defines a simulated dataset.

    Args:
        runs: number of runs.
        preset: how runs are drawn.
        antagonists: behaviour names each antagonist's type is drawn from; () for normal runs.
        per_run: antagonists per run.
        seed: the dataset's seed; run i's seed is derived from (seed, i).
        splits: (name, count) pairs labelling consecutive runs (counts sum to ``runs``);
            all runs unlabelled if empty.
        shard_size: runs per shard (one batch, one set of files).

    Example:
        >>> job = DatasetJob(runs=60, preset=PRESETS["sim"], shard_size=25)
        >>> job.n_shards, list(job.shard_runs(2))
        (3, [50, 51, 52, 53, 54, 55, 56, 57, 58, 59])
    """

    runs: int
    preset: ScenarioPreset = field(default_factory=lambda: PRESETS["sim"])
    antagonists: tuple[str, ...] = ()
    per_run: int = 1
    seed: int = 0
    splits: tuple[tuple[str, int], ...] = ()
    shard_size: int = 50

    def __post_init__(self) -> None:
        check_count("runs", self.runs)
        check_count("per_run", self.per_run)
        check_count("shard_size", self.shard_size)
        check_count("seed", self.seed, minimum=0)
        object.__setattr__(self, "antagonists", tuple(self.antagonists))
        for name in self.antagonists:
            self.preset.behaviour(name)
        if self.splits and sum(count for _, count in self.splits) != self.runs:
            raise ConfigurationError(
                f"splits: counts add up to {sum(c for _, c in self.splits)}, not runs={self.runs}"
            )

    @property
    def n_shards(self) -> int:
        """Number of shards."""
        return -(-self.runs // self.shard_size)

    def shard_runs(self, index: int) -> range:
        """The run indices of shard ``index``."""
        return range(index * self.shard_size, min((index + 1) * self.shard_size, self.runs))

    def run_seed(self, run: int) -> int:
        """The seed of run ``run``: a 63-bit integer derived from (seed, run)."""
        state = np.random.SeedSequence([self.seed, run]).generate_state(1, np.uint64)[0]
        return int(state >> np.uint64(1))

    def split_of(self, run: int) -> str:
        """The split label of run ``run``."""
        end = 0
        for name, count in self.splits:
            end += count
            if run < end:
                return name
        return ""

    def describe(self) -> dict:
        """The job as JSON-able values (what a dataset's manifest records)."""
        return {
            "runs": self.runs,
            "preset": self.preset.to_dict(),
            "antagonists": list(self.antagonists),
            "per_run": self.per_run,
            "seed": self.seed,
            "splits": [[name, count] for name, count in self.splits],
            "shard_size": self.shard_size,
        }


def simulate_shard(job: DatasetJob, index: int) -> DatasetTables:
    """Simulate shard ``index`` of a job as one batch and return its tables."""
    runs = job.shard_runs(index)
    scenarios = [job.preset.sample(job.run_seed(run), job.antagonists, job.per_run) for run in runs]
    result = simulate(scenarios, job.preset.simulation_config())
    splits = [job.split_of(run) for run in runs]
    return result_tables(result, runs.start, job.preset.name, splits)


def generate_dataset(
    out: str | Path,
    job: DatasetJob,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    overwrite: bool = False,
    pool: Executor | None = None,
) -> Path:
    """Simulate a job's runs and write them as a dataset, resuming what is already there.

    Args:
        out: the dataset folder.
        job: what to simulate.
        workers: processes (default: all cores); the dataset is the same for any number. A
            script run from standard input simulates in its own process.
        progress: called with the number of runs finished each time some finish (first with
            those already on disk).
        overwrite: replace a different dataset already in ``out``.
        pool: worker processes to use (see :func:`worker_pool`), e.g. shared by several
            datasets; one of ``workers`` processes is started for this dataset if None.

    Returns:
        The dataset folder.

    Raises:
        DatasetError: ``out`` holds something else (and ``overwrite`` is off).
    """
    writer = DatasetWriter(out, job.describe(), overwrite=overwrite, expected_shards=job.n_shards)
    done = writer.completed_shards()
    todo = [index for index in range(job.n_shards) if index not in done]
    if progress is not None:
        progress(sum(len(job.shard_runs(index)) for index in done))
    n_workers = min(workers or os.cpu_count() or 1, len(todo))
    if pool is None and (n_workers <= 1 or not _workers_can_start()):
        for index in todo:
            writer.write_shard(index, simulate_shard(job, index))
            if progress is not None:
                progress(len(job.shard_runs(index)))
        return writer.finish(job.n_shards)
    with ExitStack() as stack:
        if pool is None:
            pool = stack.enter_context(worker_pool(n_workers))
        futures = {pool.submit(simulate_shard, job, index): index for index in todo}
        for future in as_completed(futures):
            index = futures[future]
            writer.write_shard(index, future.result())
            if progress is not None:
                progress(len(job.shard_runs(index)))
    return writer.finish(job.n_shards)


def _workers_can_start() -> bool:
    """Whether worker processes can re-create ``__main__``: not when it was read from a
    stream (``python - < script``), whose file name is not a file."""
    main_file = getattr(sys.modules["__main__"], "__file__", None)
    return main_file is None or Path(main_file).is_file()


def worker_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """Worker processes for :func:`generate_dataset` (default: one per core), forked from a
    server that has imported swarmguard once, so they start in milliseconds. As with any
    multiprocessing, a script that uses them must guard its work with
    ``if __name__ == "__main__":``."""
    context = get_context("forkserver")
    context.set_forkserver_preload([__name__])
    return ProcessPoolExecutor(workers or os.cpu_count() or 1, mp_context=context)


def paper_jobs(
    seed: int = 0,
    scale: float = 1.0,
    preset: ScenarioPreset | None = None,
    train_runs: int = PAPER_TRAIN_RUNS,
    tuning_runs: int = PAPER_TUNING_RUNS,
) -> dict:
    """The paper's data protocol (SPEC §7) as one job per dataset, each with its own seed.

    Args:
        seed: the protocol's seed.
        scale: multiplies every count (at least one run per split), for quick work.
        preset: how runs are drawn; ``sim`` by default. The training runs take the published
            training layout (:data:`PAPER_TRAINING_LAYOUT`, never more steps than the
            preset's).
        train_runs: runs of the training dataset's ``train`` split before scaling (the paper:
            350); its validation split keeps the paper's 125.
        tuning_runs: runs of the tuning dataset before scaling (the paper: 100).

    Returns:
        dict of dataset name → :class:`DatasetJob`.

    Raises:
        ConfigurationError: a scale that is not positive, or ``train_runs`` or ``tuning_runs``
            below 1.

    Example:
        >>> jobs = paper_jobs(scale=0.01)
        >>> {name: job.runs for name, job in jobs.items()}["training"], len(jobs)
        (5, 7)
        >>> jobs["training"].preset.max_steps, jobs["tuning"].preset.max_steps
        (10, 50)
        >>> paper_jobs(train_runs=1400)["training"].splits
        (('train', 1400), ('validation', 125))
        >>> paper_jobs(tuning_runs=400)["tuning"].runs
        400
    """
    check_positive("scale", scale)
    check_count("train_runs", train_runs)
    check_count("tuning_runs", tuning_runs)
    runs_by_split = {"train": train_runs, "tuning": tuning_runs}
    preset = preset or PRESETS["sim"]
    training = dataclasses.replace(
        preset,
        name=f"{preset.name}+paper-training",
        max_steps=min(preset.max_steps, PAPER_TRAINING_LAYOUT["max_steps"]),
        convergence_threshold=PAPER_TRAINING_LAYOUT["convergence_threshold"],
    )
    jobs = {}
    for name, _, antagonists, splits in PAPER_PROTOCOL:
        counts = ((s, runs_by_split.get(s, count)) for s, count in splits)
        scaled = tuple((split, max(1, round(count * scale))) for split, count in counts)
        jobs[name] = DatasetJob(
            runs=sum(count for _, count in scaled),
            preset=training if name == "training" else preset,
            antagonists=antagonists,
            seed=int(
                np.random.SeedSequence([seed, zlib.crc32(name.encode())]).generate_state(1)[0]
            ),
            splits=scaled,
        )
    return jobs
