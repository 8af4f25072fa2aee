"""Scoring speed: ``python -m benchmarks.scoring [--runs N] [--work DIR] [--check FILE]``.

Simulates a fixed set of normal runs of the ``sim`` preset (swarms of 3-20 robots, seed 29,
200 runs by default; kept in ``--work`` so a rerun reuses them) and scores every robot's every
action with ``swarmguard.detection.score_dataset``, encoding included, on all cores, for the
shipped ``default`` and ``hera-lab`` detectors and for the paper's model (untrained: its speed
does not depend on its weights). Prints ``score_robot_steps_per_s_<name>`` for each, the best of
``--repeats`` passes (the machine is shared and noisy).

``--check FILE`` compares every score with those in FILE (written there by an earlier run if
FILE does not exist yet) and prints ``score_max_abs_difference_<name>``: a change to scoring
that is meant to leave scores as they are is checked run by run against today's.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from swarmguard.data import read_dataset
from swarmguard.detection import score_dataset
from swarmguard.models import MotionModel, build_model
from swarmguard.pretrained import load_named_detector
from swarmguard.simulation import PRESETS
from swarmguard.simulation.generate import DatasetJob, generate_dataset


def scoring_models() -> dict[str, MotionModel]:
    """The models scored: the shipped detectors' and the paper's architecture."""
    torch.manual_seed(0)
    return {
        "default": load_named_detector("default").model,
        "hera-lab": load_named_detector("hera-lab").model,
        "paper": build_model("paper"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--work", type=Path, default=None)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--check", type=Path, default=None)
    parser.add_argument("--models", nargs="*", default=None)
    arguments = parser.parse_args()
    work = arguments.work or Path(tempfile.mkdtemp(prefix="swarmguard-scoring-"))
    data = work / f"sim-normal-{arguments.runs}"
    generate_dataset(data, DatasetJob(arguments.runs, PRESETS["sim"], seed=29))
    dataset = read_dataset(data)
    robot_steps = int((dataset.runs["n_robots"] * dataset.runs["n_steps"]).sum())
    print(f"score_set_robot_steps: {robot_steps} robot-steps")
    print(f"score_threads: {torch.get_num_threads()} threads")
    earlier = dict(np.load(arguments.check)) if arguments.check and arguments.check.exists() else {}
    scores = {}
    for name, model in scoring_models().items():
        if arguments.models and name not in arguments.models:
            continue
        best = np.inf
        for _ in range(arguments.repeats):
            started = time.perf_counter()
            scored = score_dataset(model, dataset)
            best = min(best, time.perf_counter() - started)
        scores[name] = scored.log_likelihood
        print(f"score_robot_steps_per_s_{name}: {robot_steps / best:.0f} robot-steps/s")
        if name in earlier:
            difference = np.nanmax(np.abs(earlier[name] - scored.log_likelihood))
            same_nan = np.array_equal(np.isnan(earlier[name]), np.isnan(scored.log_likelihood))
            print(f"score_max_abs_difference_{name}: {difference:.3g} nats")
            print(f"score_same_actions_scored_{name}: {int(same_nan)} bool")
    if arguments.check and not earlier:
        np.savez(arguments.check, **scores)
        print(f"scores written: {arguments.check}")


if __name__ == "__main__":
    main()
