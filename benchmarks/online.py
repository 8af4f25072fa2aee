"""Online detection figures: ``python -m benchmarks.online [--detector NAME] [--swarm-runs N]``.

1. The time of one :meth:`~swarmguard.detection.OnlineDetector.update` (encode the contexts,
   the Lloyd targets included, score every robot's action and decide) for a swarm of 100, 1,000
   and 10,000 robots spread over a square at 10 m² a robot, moving a few centimetres a step,
   the median of several steps, and the ratio of the 10,000-robot step to the 1,000-robot one;
   the 1,000-robot step again after 500 steps (a step's cost must not grow with the run); and,
   for contrast, the same detector reading every robot of a 1,000-robot swarm.
2. Whether reading only the nearest robots costs detection: ``--swarm-runs`` simulated runs
   of 40-60 robots (the ``sim`` preset's scenes, one antagonist each of the five types, seed
   ``--seed``), judged by the detector reading every robot and by the same detector reading its
   nearest ones: FPR (normal robots ever flagged) and TPR per type, with 95 % intervals.
   ``--swarm-runs 0`` skips it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from swarmguard.data import read_dataset
from swarmguard.detection import Detector, OnlineDetector, OutsideEnvelopeWarning
from swarmguard.evaluation import evaluate
from swarmguard.models import ResidualModel
from swarmguard.pretrained import load_named_detector
from swarmguard.simulation import PRESETS
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.simulation.presets import override_preset

#: The antagonist types of the large-swarm runs.
ANTAGONISTS = ("brute_force", "sneaky", "weibull", "aggressive_weibull", "spoofing")


def online_step_milliseconds(
    detector: Detector, robots: int, steps: int = 5, after: int = 0
) -> float:
    """Median milliseconds of one online update of a spread swarm of ``robots``, timed after
    ``after`` untimed steps."""
    rng = np.random.default_rng(0)
    side = np.sqrt(robots * 10.0)
    square = [[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]]
    positions = rng.uniform(0.5, side - 0.5, size=(robots, 2))
    ids = np.arange(robots)
    online = OnlineDetector(detector)
    with warnings.catch_warnings():  # a swarm this large is outside the envelope: timed only
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        online.update(0, ids, positions, square)
    times = []
    for step in range(1, after + steps + 1):
        positions = np.clip(positions + rng.normal(0.0, 0.05, positions.shape), 0.1, side - 0.1)
        start = time.perf_counter()
        online.update(step, ids, positions, square)
        if step > after:
            times.append(time.perf_counter() - start)
    return 1000.0 * float(np.median(times))


def large_swarm_rates(detectors: dict[str, Detector], runs: int, seed: int, work: Path) -> None:
    """Print FPR and TPR per type of each detector on ``runs`` runs of 40-60 robots."""
    preset = override_preset(PRESETS["sim"], ["robots=[40, 60]"])
    job = DatasetJob(runs=runs, preset=preset, antagonists=ANTAGONISTS, seed=seed)
    dataset = read_dataset(generate_dataset(work / f"swarms-{runs}-{seed}", job))
    print(f"large_swarm_runs: {runs} runs")
    for label, metrics in evaluate(detectors, {"large": dataset}, seed=seed).items():
        rates = {"fpr": metrics.fpr} | {f"tpr_{name}": metrics.tpr[name] for name in ANTAGONISTS}
        for name, rate in rates.items():
            print(
                f"large_swarm_{name}_{label}: {rate.value:.3f} fraction "
                f"[{rate.low:.3f}, {rate.high:.3f}] ({rate.count}/{rate.total})"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector", default="default", help="a shipped detector or a file")
    parser.add_argument("--swarm-runs", type=int, default=100)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--work", type=Path, default=None, help="keep the simulated runs here")
    args = parser.parse_args()
    detector = load_named_detector(args.detector)
    residual = isinstance(detector.model, ResidualModel)  # its robots are predicted, not read
    nearest = None if residual else detector.model.encoder.neighbours
    if not residual:
        print(f"detector_neighbours: {nearest if nearest is not None else 'all'} robots")
    milliseconds = {}
    for robots in (100, 1000, 10000):
        milliseconds[robots] = online_step_milliseconds(detector, robots)
        print(f"online_step_ms_{robots}_robots: {milliseconds[robots]:.1f} ms")
    print(f"online_step_ratio_10000_to_1000: {milliseconds[10000] / milliseconds[1000]:.1f} x")
    late = online_step_milliseconds(detector, 1000, after=500)
    print(f"online_step_ms_1000_robots_after_500_steps: {late:.1f} ms")
    if residual:
        return
    everyone = detector.reading(None)
    print(
        f"online_step_ms_1000_robots_reading_all: {online_step_milliseconds(everyone, 1000):.1f} ms"
    )
    if args.swarm_runs > 0:
        detectors = {"all": everyone, f"nearest_{nearest}": detector}
        if args.work is not None:
            large_swarm_rates(detectors, args.swarm_runs, args.seed, args.work)
        else:
            with tempfile.TemporaryDirectory() as folder:
                large_swarm_rates(detectors, args.swarm_runs, args.seed, Path(folder))


if __name__ == "__main__":
    main()
