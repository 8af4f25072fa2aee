"""Physics beside the flow on real robots: ``python -m benchmarks.lab_physics --experiment DIR``.

Does the exact one-step residual (``benchmarks.separability``: the recorded next position
against our HERA simulator's prediction from the broadcasts) find antagonists that the learned
detector misses, and does deciding on both beat either alone? It reads the folds of a finished
``swarmguard experiment lab --out DIR`` run (the same folds by run, seed ``--seed``), and for
each fold judges the fold's real runs with what the other folds allow:

- ``flow_sim``: the fold's ``sim joint 5%`` detector as it is (simulation only);
- ``flow_lab``: its anytime statistic, thresholded at ``--fpr`` on the other folds' real normal
  robots (split-conformal, as a lab calibrating on its own normal runs would);
- ``residual_lab``: the residual's worst running mean relative error, thresholded the same way;
- ``both_lab``: each robot's smaller of the two conformal p-values (each ranked among the other
  folds' real normal robots), thresholded at ``--fpr`` on those robots' own smaller p-values
  (each ranked among the others), so the pair spends the same false-positive budget as one.

``--shipped NAME|FILE`` judges every fold with that one detector instead (its own threshold for
``flow_sim``; the folds still set the others). Every threshold comes from the other folds; the
fold judged sets nothing. It prints, pooled
over the folds, ``<detector>_fpr`` and ``<detector>_tpr_<type>`` with 95 % bootstrap intervals
over runs, and ``<detector>_fpr_fold<k>`` (the spread over folds).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from benchmarks.separability import ANTAGONISTS, SHARED_LAB_RUNS, anytime_errors
from swarmguard.data import Dataset, read_dataset, robot_truth
from swarmguard.data.importers.reference import import_reference
from swarmguard.detection import OutsideEnvelopeWarning, load_detector
from swarmguard.evaluation import rate_with_interval
from swarmguard.experiments.lab import assign_folds
from swarmguard.identification import one_step_residuals
from swarmguard.pretrained import load_named_detector


def conformal_p(scores: NDArray[np.float64], reference: NDArray[np.float64]) -> NDArray:
    """(M,) split-conformal p-values of ``scores`` among ``reference`` (higher = more
    anomalous): (1 + #{reference ≥ score}) / (len(reference) + 1)."""
    ordered = np.sort(reference)
    at_least = ordered.size - np.searchsorted(ordered, scores, side="left")
    return (1.0 + at_least) / (ordered.size + 1.0)


def leave_one_out_p(scores: NDArray[np.float64]) -> NDArray[np.float64]:
    """(M,) each score's conformal p-value among the others (higher = more anomalous)."""
    ordered = np.sort(scores)
    at_least = ordered.size - np.searchsorted(ordered, scores, side="left") - 1
    return (1.0 + at_least) / ordered.size


def threshold_flags(
    test: NDArray[np.float64], calibration: NDArray[np.float64], fpr: float
) -> NDArray[np.bool_]:
    """Flags of ``test`` scores (higher = more anomalous) at the split-conformal threshold of
    ``calibration`` for a rate of ``fpr``: at least the k-th largest, k = ⌊fpr (n + 1)⌋."""
    ordered = np.sort(calibration)[::-1]
    rank = math.floor(fpr * (ordered.size + 1))
    if rank < 1:
        raise ValueError(f"--fpr {fpr}: {ordered.size} calibration robots are too few")
    return test >= ordered[rank - 1]


def fold_flags(
    flow: NDArray[np.float64],
    residual: NDArray[np.float64],
    flow_verdict: NDArray[np.bool_],
    calibrate: NDArray[np.bool_],
    judged: NDArray[np.bool_],
    fpr: float,
) -> dict[str, NDArray[np.bool_]]:
    """Each detector's flags on the ``judged`` robots, its thresholds set on the ``calibrate``
    ones (real normal robots of the other folds). Scores: higher = more anomalous."""
    p_flow = conformal_p(flow[judged], flow[calibrate])
    p_residual = conformal_p(residual[judged], residual[calibrate])
    own_smaller = np.minimum(leave_one_out_p(flow[calibrate]), leave_one_out_p(residual[calibrate]))
    return {
        "flow_sim": flow_verdict[judged],
        "flow_lab": threshold_flags(flow[judged], flow[calibrate], fpr),
        "residual_lab": threshold_flags(residual[judged], residual[calibrate], fpr),
        "both_lab": threshold_flags(-np.minimum(p_flow, p_residual), -own_smaller, fpr),
    }


def add_experiment_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that name a finished experiment: ``--experiment``, ``--reference``,
    ``--seed``."""
    parser.add_argument("--experiment", type=Path, required=True, help="experiment lab --out")
    parser.add_argument("--reference", type=Path, default=SHARED_LAB_RUNS)
    parser.add_argument("--seed", type=int, default=0, help="of the experiment's folds")


def fold_folders(experiment: Path) -> list[Path]:
    """The ``fold-*`` folders of a finished ``experiment lab --out`` run, in order."""
    fold_dirs = sorted(experiment.glob("fold-*"))
    if not fold_dirs:
        raise SystemExit(f"{experiment}: no fold-* folders (not an experiment lab --out folder)")
    return fold_dirs


@contextlib.contextmanager
def imported_lab(reference: Path) -> Iterator[Dataset]:
    """The real runs of ``reference``, imported into a temporary folder removed on exit."""
    with tempfile.TemporaryDirectory() as folder:
        yield read_dataset(import_reference(reference, Path(folder)).datasets["hardware"])


@contextlib.contextmanager
def experiment_folds(
    experiment: Path, reference: Path, seed: int
) -> Iterator[tuple[Dataset, list[Path], dict[int, int]]]:
    """The real runs (:func:`imported_lab`), the ``fold-*`` folders of a finished
    ``experiment lab --out`` run, and each run's fold (seed ``seed``)."""
    fold_dirs = fold_folders(experiment)
    with imported_lab(reference) as lab:
        yield lab, fold_dirs, assign_folds(lab, len(fold_dirs), seed)


def pool_fold_flags(
    pooled: dict[str, list[NDArray[np.bool_]]],
    flags: dict[str, NDArray[np.bool_]],
    normal: NDArray[np.bool_],
    fold: int,
) -> None:
    """Add one fold's flags of each detector to ``pooled`` and print the fold's FPR
    (``normal``: which of the fold's robots are normal)."""
    for name, fold_flagged in flags.items():
        pooled.setdefault(name, []).append(fold_flagged)
        print(f"{name}_fpr_fold{fold}: {fold_flagged[normal].mean():.3f} fraction")


def print_pooled_rates(
    pooled: dict[str, list[NDArray[np.bool_]]],
    kinds: NDArray[np.str_],
    run_ids: NDArray[np.int64],
    seed: int,
) -> None:
    """Print each detector's FPR and TPR per antagonist type over the folds' robots pooled
    (``pooled``: each fold's flags, in the order of ``kinds`` and ``run_ids``), with 95 %
    bootstrap intervals over runs (seeded) and counts."""
    rng = np.random.default_rng(seed)
    for name, parts in pooled.items():
        flagged = np.concatenate(parts)
        for label, members in [("fpr", kinds == "normal")] + [
            (f"tpr_{kind}", kinds == kind) for kind in ANTAGONISTS
        ]:
            rate = rate_with_interval(flagged & members, members, run_ids, rng)
            print(
                f"{name}_{label}: {rate.value:.3f} fraction [{rate.low:.3f}, {rate.high:.3f}] "
                f"({rate.count}/{rate.total})"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_experiment_arguments(parser)
    parser.add_argument("--detector", default="sim-joint-5%", help="each fold's detector file")
    parser.add_argument(
        "--shipped", default=None, help="judge every fold with this detector (a name or file)"
    )
    parser.add_argument("--fpr", type=float, default=0.05)
    args = parser.parse_args()
    with experiment_folds(args.experiment, args.reference, args.seed) as (
        lab,
        fold_dirs,
        fold_of_run,
    ):
        run_id, robot, _, residual = anytime_errors(one_step_residuals(lab, behaviours=None))
        residual_of = {(int(r), int(b)): s for r, b, s in zip(run_id, robot, residual, strict=True)}
        pooled: dict[str, list[NDArray[np.bool_]]] = {}
        truth, runs = [], []
        for fold, fold_dir in enumerate(fold_dirs):
            detector = (
                load_detector(fold_dir / "detectors" / f"{args.detector}.detector")
                if args.shipped is None
                else load_named_detector(args.shipped)
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", OutsideEnvelopeWarning)
                scores = detector.score(lab)
                decisions = detector.decide(scores)
            robots = zip(scores.run_id.tolist(), scores.robot.tolist(), strict=True)
            kinds = robot_truth(lab, scores.run_id, scores.robot).behaviour
            flow = np.nan_to_num(-decisions.run_statistic, nan=-np.inf)
            physics = np.array([residual_of.get(key, -np.inf) for key in robots])
            in_fold = np.array([fold_of_run[int(r)] == fold for r in scores.run_id])
            flags = fold_flags(
                flow, physics, decisions.verdict, ~in_fold & (kinds == "normal"), in_fold, args.fpr
            )
            pool_fold_flags(pooled, flags, kinds[in_fold] == "normal", fold)
            truth.append(kinds[in_fold])
            runs.append(scores.run_id[in_fold])
    print_pooled_rates(pooled, np.concatenate(truth), np.concatenate(runs), args.seed)


if __name__ == "__main__":
    main()
