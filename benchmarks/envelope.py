"""Does the 5 % hold outside the tuning envelope? ``python -m benchmarks.envelope``.

Each case simulates seeded runs that no training or calibration used and judges them with the
detector (anytime decisions, as ``swarmguard evaluate``), printing its realised FPR (normal
robots ever flagged) with a 95 % bootstrap interval over runs; the last case also prints the
TPR per antagonist type. Swarms keep the area per robot the ``sim`` preset draws.

    fpr_3_20_robots            sim as tuned: 3-20 robots, at most 50 steps
    fpr_40_60_robots           40-60 robots
    fpr_100_robots             100 robots
    fpr_1000_robots            1,000 robots
    fpr_200_steps              3-20 robots, runs of 200 steps (no early stop)
    fpr_1000_steps             3-20 robots, runs of 1,000 steps
    three_per_100_robots       100 robots with three antagonists each: fpr and tpr_<type>
    fpr_3000_steps             3-20 robots, runs of 3,000 steps (longer than any tuning run)

``--runs N`` sets the first case's runs; the others take fewer, as their swarms or runs are
larger (``--cases`` picks some). Expect minutes: the 1,000-robot and 1,000-step runs dominate.
``--swarm-fdr Q`` judges with the robots of a swarm decided together (Benjamini–Hochberg at Q);
the case with antagonists then also prints ``three_per_100_robots_swarm_fdr``, the realised
false discovery rate per swarm.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

from benchmarks.online import ANTAGONISTS
from swarmguard.data import read_dataset
from swarmguard.detection import Detector, OutsideEnvelopeWarning
from swarmguard.evaluation import evaluate
from swarmguard.pretrained import load_named_detector
from swarmguard.simulation import PRESETS
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.simulation.presets import override_preset

LONG = ["convergence_threshold=1e-9"]


@dataclass(frozen=True)
class Case:
    """One row of the table: how its runs are drawn and what share of ``--runs`` it takes."""

    name: str
    settings: tuple[str, ...]
    share: float
    per_run: int = 0


CASES = (
    Case("3_20_robots", (), 1.0),
    Case("40_60_robots", ("robots=[40, 60]",), 1 / 3),
    Case("100_robots", ("robots=[100, 100]",), 1 / 10),
    Case("1000_robots", ("robots=[1000, 1000]",), 1 / 100),
    Case("200_steps", ("max_steps=200", *LONG), 1 / 3),
    Case("1000_steps", ("max_steps=1000", *LONG), 1 / 30),
    Case("three_per_100_robots", ("robots=[100, 100]",), 1 / 5, per_run=3),
    Case("3000_steps", ("max_steps=3000", *LONG), 1 / 100),
)


def measure(detector: Detector, case: Case, runs: int, seed: int, work: Path) -> None:
    """Simulate ``runs`` runs of ``case`` and print its rates."""
    preset = override_preset(PRESETS["sim"], list(case.settings))
    antagonists = ANTAGONISTS if case.per_run else ()
    job = DatasetJob(runs, preset, antagonists, max(case.per_run, 1), seed)
    start = time.perf_counter()
    dataset = read_dataset(generate_dataset(work / case.name, job))
    with warnings.catch_warnings():  # outside the envelope is what this measures
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        metrics = evaluate({"detector": detector}, {case.name: dataset}, seed=seed)["detector"]
    rates = {"fpr": metrics.fpr}
    if case.per_run:
        rates |= {f"tpr_{kind}": metrics.tpr[kind] for kind in antagonists if kind in metrics.tpr}
        rates["swarm_fdr"] = metrics.swarm_fdr
    for name, rate in rates.items():
        label = f"{name}_{case.name}" if not case.per_run else f"{case.name}_{name}"
        counts = (
            f"{rate.count} false flags, {rate.total} runs"
            if name == "swarm_fdr"
            else f"{rate.count}/{rate.total} robots, {runs} runs"
        )
        print(
            f"{label}: {rate.value:.3f} fraction [{rate.low:.3f}, {rate.high:.3f}] ({counts})",
            flush=True,
        )
    print(f"seconds_{case.name}: {time.perf_counter() - start:.0f} s", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector", default="default", help="a shipped detector or a file")
    parser.add_argument("--runs", type=int, default=300, help="runs of the first case")
    parser.add_argument("--seed", type=int, default=1001, help="seed of the runs (not tuned on)")
    parser.add_argument("--cases", default=",".join(c.name for c in CASES))
    parser.add_argument("--work", type=Path, default=None, help="keep the simulated runs here")
    parser.add_argument("--swarm-fdr", type=float, default=None, help="decide each swarm by BH")
    args = parser.parse_args()
    chosen = {name.strip() for name in args.cases.split(",") if name.strip()}
    unknown = chosen - {case.name for case in CASES}
    if unknown:
        parser.error(f"--cases: unknown {sorted(unknown)}; known: {[c.name for c in CASES]}")
    detector = load_named_detector(args.detector)
    if args.swarm_fdr is not None:
        detector = detector.controlling_swarm_fdr(args.swarm_fdr)
    with tempfile.TemporaryDirectory() as folder:
        work = args.work or Path(folder)
        for index, case in enumerate(CASES):
            if case.name in chosen:
                runs = max(2, round(args.runs * case.share))
                measure(detector, case, runs, args.seed + index, work)


if __name__ == "__main__":
    main()
