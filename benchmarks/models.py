"""Model figures: ``python -m benchmarks.models [--data DIR] [--work DIR] [--models ...]``.

Trains each model with its recommended settings (``swarmguard.training.RECOMMENDED_TRAINING``)
on the normal runs of a training dataset (by default the paper's 475 training runs, simulated
here with ``--scale``; split 350/125 by run), then prints per model the mean validation
log-likelihood of the 2-D action (m⁻², the same runs for every model), the number of weights,
the training time (the sum of its epochs' times, so a model already trained in ``--work``, e.g.
by ``swarmguard experiment paper``, is reported as it was trained, not retrained), the batched
scoring speed on all cores and the time to score one step of a 1000-robot swarm.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from swarmguard.models import ModelInput, MotionModel, build_model, load_model
from swarmguard.simulation.generate import generate_dataset, paper_jobs
from swarmguard.training import (
    RECOMMENDED_TRAINING,
    load_training_data,
    train,
    training_data_for,
)
from swarmguard.training.loop import evaluate

#: Nearest robots read by the set model's neighbour-restricted variant.
NEIGHBOURS = 16


def scoring_speed(model_path: Path, data: Path) -> tuple[float, float]:
    """Robot-steps scored per second (validation samples, batched) and milliseconds for one
    step of a 1000-robot swarm."""
    model, _ = load_model(model_path)
    samples = load_training_data(data, model.encoder)
    start = time.perf_counter()
    evaluate(model, samples.validation_inputs, samples.validation_actions)
    rate = len(samples.validation_actions) / (time.perf_counter() - start)
    return rate, swarm_step_milliseconds(model)


def swarm_step_milliseconds(model: MotionModel, robots: int = 1000) -> float:
    """Milliseconds to encode and score one step of a swarm of ``robots`` in a square."""
    rng = np.random.default_rng(0)
    side = np.sqrt(robots * 10.0)
    positions = rng.uniform(0, side, size=(1, robots, 2))
    square = np.array([[[0, 0], [side, 0], [side, side], [0, side]]], dtype=np.float64)
    start = time.perf_counter()
    context = model.encoder.encode(positions, np.ones((1, robots), bool), square, np.array([4]))
    with torch.no_grad():
        model.log_prob(ModelInput.from_context(context), torch.zeros(robots, 2))
    return 1000 * (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data", type=Path, help="training dataset (default: simulate one)")
    parser.add_argument("--scale", type=float, default=1.0, help="of the simulated training set")
    parser.add_argument("--models", default="paper,set,lloyd,baseline")
    parser.add_argument("--work", type=Path, help="folder for the models (default: temporary)")
    parser.add_argument("--max-minutes", type=float, help="override the training time limit")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        data = args.data or generate_dataset(
            Path(folder) / "training", paper_jobs(0, args.scale)["training"]
        )
        work = args.work or Path(folder)
        for name in args.models.split(","):
            config = RECOMMENDED_TRAINING[name]
            if args.max_minutes is not None:
                config = dataclasses.replace(config, max_minutes=args.max_minutes)
            samples = training_data_for(name, data, seed=config.seed)
            result = train(samples, name, work / f"{name}.pt", config)
            minutes = sum(record.seconds for record in result.history) / 60
            rate, milliseconds = scoring_speed(result.model_path, data)
            print(f"val_loglik_2d_{name}: {result.best_validation_loglik:.4f} nats/m^2")
            print(f"weights_{name}: {result.weights} weights")
            print(f"train_minutes_{name}: {minutes:.1f} min")
            print(f"best_epoch_{name}: {result.best_epoch} of {len(result.history)} epochs")
            print(f"score_robot_steps_per_s_{name}: {rate:.0f} robot-steps/s")
            print(f"score_ms_1000_robots_{name}: {milliseconds:.1f} ms")
        nearest = build_model("set", neighbours=NEIGHBOURS).eval()
        print(
            f"score_ms_1000_robots_set_{NEIGHBOURS}_neighbours: "
            f"{swarm_step_milliseconds(nearest):.1f} ms (speed only: weights untrained)"
        )


if __name__ == "__main__":
    main()
