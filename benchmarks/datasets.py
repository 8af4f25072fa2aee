"""Dataset generation speed: ``python -m benchmarks.datasets [--runs-per-type N] [--workers W]``.

Prints runs per second for the paper's test mix (one antagonist per run, every type in equal
numbers, the ``sim`` preset, HERA dynamics) written as Parquet datasets with all cores; process
start-up and the writing of every shard are included.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from swarmguard.simulation import PRESETS
from swarmguard.simulation.generate import (
    PAPER_PROTOCOL,
    DatasetJob,
    generate_dataset,
    worker_pool,
)


def paper_mix_runs_per_second(runs_per_type: int, workers: int) -> float:
    """Runs per second of the paper's test mix."""
    kinds = [antagonists for _, _, antagonists, _ in PAPER_PROTOCOL if antagonists]
    with tempfile.TemporaryDirectory() as folder, worker_pool(workers) as pool:
        start = time.perf_counter()
        for index, antagonists in enumerate(kinds):
            job = DatasetJob(runs_per_type, PRESETS["sim"], antagonists, seed=index)
            generate_dataset(Path(folder) / antagonists[0], job, workers=workers, pool=pool)
        elapsed = time.perf_counter() - start
    return runs_per_type * len(kinds) / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs-per-type", type=int, default=100)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    rate = paper_mix_runs_per_second(args.runs_per_type, args.workers)
    print(f"runs_per_s_paper_mix: {rate:.1f} runs/s")


if __name__ == "__main__":
    main()
