"""Training speed and what it allows: ``python -m benchmarks.training [--work DIR]``.

Simulates the training dataset of ``swarmguard experiment paper`` (1,400 training and 125
validation runs of the paper's training layout, seed 0; kept in ``--work`` so a rerun reuses
it), then times each model's training steps (Adam at its recommended learning rate, batches of
512 from the length buckets training draws) on ``--batches`` batches, with one torch thread
and with every core, the passes interleaved and the best of ``--repeats`` kept (the machine is
shared and noisy), and one pass over the validation runs. From them it prints, per model:

- ``train_step_ms_<model>_1_thread`` and ``_<n>_threads``: one batch, forward, backward and
  Adam's step;
- ``train_epoch_s_<model>_1_thread``: the epoch those steps make, validation included;
- ``train_core_minutes_<model>``: its recommended epochs (``RECOMMENDED_TRAINING``) on one
  thread, without a time limit;

and for the experiment's four models together:

- ``train_core_minutes_all``: the sum, what the cores must do between them;
- ``train_floor_minutes``: the least wall time in which these cores can train all four at these
  speeds: the larger of the sum shared evenly over the cores and the slowest model trained
  alone on every core (its epochs follow one another). Two models side by side slow each other
  down, so a real run takes longer.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import torch

from swarmguard.data import read_dataset
from swarmguard.experiments.paper import EXPERIMENT_TRAIN_RUNS
from swarmguard.models import build_model
from swarmguard.simulation.generate import generate_dataset, paper_jobs
from swarmguard.training import RECOMMENDED_TRAINING, TrainingData, training_data_for
from swarmguard.training.loop import evaluate, length_buckets

MODELS = ("paper", "baseline", "set", "lloyd")


def step_milliseconds(
    name: str, samples: TrainingData, batches: int, repeats: int, threads: tuple[int, ...]
) -> dict[int, float]:
    """The best milliseconds per training step of a fresh ``name`` model, per thread count."""
    torch.manual_seed(0)
    model = build_model(name).train()
    optimiser = torch.optim.Adam(model.parameters(), lr=RECOMMENDED_TRAINING[name].learning_rate)
    generator = torch.Generator().manual_seed(0)
    drawn = length_buckets(samples.train_inputs.lengths(), 512, generator)[:batches]
    best = {count: float("inf") for count in threads}
    for repeat in range(repeats + 1):
        for count in threads:
            torch.set_num_threads(count)
            started = time.perf_counter()
            for batch in drawn:
                log_density, _ = model.log_prob(
                    samples.train_inputs[batch], samples.train_actions[batch]
                )
                optimiser.zero_grad()
                (-log_density.mean()).backward()
                optimiser.step()
            if repeat:  # the first pass warms up
                best[count] = min(best[count], (time.perf_counter() - started) / len(drawn))
    return {count: 1000 * seconds for count, seconds in best.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=None)
    parser.add_argument("--batches", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--models", nargs="*", default=list(MODELS), choices=MODELS)
    arguments = parser.parse_args()
    work = arguments.work or Path(tempfile.mkdtemp(prefix="swarmguard-training-"))
    data = work / "training"
    generate_dataset(data, paper_jobs(seed=0, train_runs=EXPERIMENT_TRAIN_RUNS)["training"])
    dataset = read_dataset(data)
    cores = os.cpu_count() or 1
    threads = (1,) if cores == 1 else (1, cores)
    print(f"train_cores: {cores} cores")
    core_minutes, alone_minutes = {}, {}
    for name in arguments.models:
        samples = training_data_for(name, dataset, seed=0)
        batches_per_epoch = len(
            length_buckets(samples.train_inputs.lengths(), 512, torch.Generator())
        )
        step = step_milliseconds(name, samples, arguments.batches, arguments.repeats, threads)
        torch.set_num_threads(1)
        started = time.perf_counter()
        evaluate(build_model(name), samples.validation_inputs, samples.validation_actions)
        validation_s = time.perf_counter() - started
        epochs = RECOMMENDED_TRAINING[name].epochs
        epoch_s = {
            count: ms * batches_per_epoch / 1000 + validation_s for count, ms in step.items()
        }
        core_minutes[name] = epochs * epoch_s[1] / 60
        alone_minutes[name] = epochs * epoch_s[threads[-1]] / 60
        print(f"train_samples_{name}: {len(samples.train_actions)} samples")
        for count, ms in step.items():
            print(f"train_step_ms_{name}_{count}_thread{'s' if count > 1 else ''}: {ms:.1f} ms")
        print(f"train_epoch_s_{name}_1_thread: {epoch_s[1]:.1f} s")
        print(f"train_core_minutes_{name}: {core_minutes[name]:.1f} core-minutes ({epochs} epochs)")
    total = sum(core_minutes.values())
    print(f"train_core_minutes_all: {total:.1f} core-minutes")
    print(f"train_floor_minutes: {max(total / cores, max(alone_minutes.values())):.1f} minutes")


if __name__ == "__main__":
    main()
