"""Which real normal robots the lab's detectors flag, seed after seed:
``python -m benchmarks.lab_false_positives DIR [DIR ...]``.

Each DIR is a finished ``swarmguard experiment lab --out DIR`` (its seed read from its report).
Each fold's saved detectors (``fold-*/detectors/<name>.detector``, the recipe's rows) judge the
fold's runs again, as the experiment judged them, and the normal robots they flag are counted
over the experiments. A robot flagged on every seed is one the rate is spent on whatever the
folds, identifications and training; the rest is the scatter of calibration. Prints, per
detector, ``<detector>_false_positives`` (flags summed over the experiments),
``<detector>_normal_robots_flagged`` (distinct robots), ``<detector>_flagged_every_seed``, and
one ``<detector>_run<R>_robot<B>`` line per robot flagged (seeds it was flagged on).
"""

from __future__ import annotations

import argparse
import collections
import json
from pathlib import Path

from benchmarks.lab_physics import SHARED_LAB_RUNS, fold_folders, imported_lab
from swarmguard.data import robot_truth
from swarmguard.detection import load_detector, score_dataset
from swarmguard.experiments.lab import assign_folds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiments", type=Path, nargs="+", help="experiment lab --out folders")
    parser.add_argument("--reference", type=Path, default=SHARED_LAB_RUNS)
    parser.add_argument(
        "--detector",
        action="append",
        help="a fold's detector file stem (default: sim-joint-5% and lab-joint-5%)",
    )
    args = parser.parse_args()
    names = args.detector or ["sim-joint-5%", "lab-joint-5%"]
    flagged: dict[str, collections.Counter[tuple[int, int]]] = {
        name: collections.Counter() for name in names
    }
    with imported_lab(args.reference) as lab:
        for experiment in args.experiments:
            fold_dirs = fold_folders(experiment)
            report = experiment / "report" / "metrics.json"
            if not report.exists():
                raise SystemExit(f"experiments: {experiment} is not finished (no {report})")
            metrics = json.loads(report.read_text())
            seed = int(next(iter(metrics["detectors"].values()))["seed"])
            fold_of = assign_folds(lab, len(fold_dirs), seed)
            for fold, folder in enumerate(fold_dirs):
                runs = sorted(run for run, k in fold_of.items() if k == fold)
                for name in names:
                    detector = load_detector(folder / "detectors" / f"{name}.detector")
                    scores = score_dataset(detector.model, lab, runs=runs, name="lab")
                    kinds = robot_truth(lab, scores.run_id, scores.robot).behaviour
                    false_positive = detector.decide(scores).verdict & (kinds == "normal")
                    for run, robot in zip(
                        scores.run_id[false_positive], scores.robot[false_positive], strict=True
                    ):
                        flagged[name][(int(run), int(robot))] += 1
    seeds = len(args.experiments)
    for name, counts in flagged.items():
        print(f"{name}_false_positives: {sum(counts.values())} flags over {seeds} seeds")
        print(f"{name}_normal_robots_flagged: {len(counts)} robots")
        every = sum(1 for times in counts.values() if times == seeds)
        print(f"{name}_flagged_every_seed: {every} robots")
        for (run, robot), times in counts.most_common():
            print(f"{name}_run{run}_robot{robot}: {times} seeds")


if __name__ == "__main__":
    main()
