"""Per-step p-values of normal robots: ``python -m benchmarks.step_calibration``.

A normal robot's action at one step gets the conformal p-value of its log-likelihood among the
normal robot-steps of reference runs drawn as the detector's tuning runs were (its preset, a
seed of their own; the first action of each robot left out, as the joint criterion does).
Inside the envelope these p-values are uniform by construction; where the model is off they are
not, and no criterion over them can hold its rate. For each case the benchmark prints the share
of normal robot-steps at p <= 0.05 and <= 0.01 and the ten deciles' shares (each 0.1 when
calibrated), writes the histograms to ``--figure``, and prints the false-positive rate of the
product e-process over those p-values (the mixture calibrator, flagged by Ville's inequality at
1/0.05): valid at any horizon only if a robot's steps were independent.

It prints the same shares for the model's own exact p-values, read in its flow's base space
(:meth:`~swarmguard.models.MotionModel.latent_p_value`: no reference runs, no sampling): uniform
where the model is right, so their histogram shows where and how it is off.

    in_envelope      sim as tuned (3-20 robots, at most 50 steps)
    100_robots       sim, 100 robots
    200_steps        sim, runs of 200 steps (no early stop)
    lab              --lab DIR: the real normal robots of a published clone (or
                     ../shared/lab-runs) against the hera-lab detector's hera-lab-cautious runs
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from numpy.typing import NDArray

from swarmguard.data import Dataset, read_dataset, robot_truth
from swarmguard.data.importers.reference import import_reference
from swarmguard.detection import Detector, OutsideEnvelopeWarning
from swarmguard.features import samples_from_dataset
from swarmguard.models import ModelInput
from swarmguard.pretrained import load_named_detector
from swarmguard.simulation import PRESETS
from swarmguard.simulation.generate import DatasetJob, generate_dataset
from swarmguard.simulation.presets import override_preset
from swarmguard.viz.scenario import save_figure

LONG = ["max_steps=200", "convergence_threshold=1e-9"]
CASES = {"in_envelope": [], "100_robots": ["robots=[100, 100]"], "200_steps": LONG}


def normal_step_scores(detector: Detector, dataset: Dataset) -> NDArray[np.float64]:
    """(robots, steps - 1) log-likelihoods of the normal robots, first action left out; NaN
    where a robot made no action."""
    scores = detector.score(dataset)
    normal = robot_truth(dataset, scores.run_id, scores.robot).normal
    return scores.log_likelihood[normal][:, 1:]


def step_p_values(
    log_likelihood: NDArray[np.float64], reference: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Conformal p-values of each log-likelihood among the sorted finite ``reference`` ones."""
    ranks = np.searchsorted(reference, log_likelihood, side="right")
    return np.where(np.isfinite(log_likelihood), (1 + ranks) / (reference.size + 1), np.nan)


def product_e_process_flags(p_values: NDArray[np.float64], alpha: float = 0.05) -> NDArray:
    """(robots,) bool: the running product of mixture e-values ``(1 - p + p ln p) / (p ln² p)``
    (the power calibrators ``k p^(k-1)`` averaged over k in [0, 1]) ever reaches ``1/alpha``."""
    p = np.clip(p_values, 1e-12, 1.0 - 1e-12)
    log_p = np.log(p)
    e_values = np.where(np.isfinite(p_values), (1 - p + p * log_p) / (p * log_p**2), 1.0)
    return (np.cumsum(np.log(e_values), axis=1) >= np.log(1 / alpha)).any(axis=1)


def latent_step_p_values(detector: Detector, dataset: Dataset) -> NDArray[np.float64]:
    """(samples,) the model's latent p-values of the normal robots' actions, first action of
    each robot left out."""
    samples = samples_from_dataset(dataset, behaviours=("normal",), encoder=detector.model.encoder)
    later = np.flatnonzero(samples.steps >= 1)
    inputs = ModelInput.from_context(samples.context)
    actions = torch.as_tensor(samples.actions, dtype=torch.float32)
    return np.concatenate(
        [
            detector.model.latent_p_value(inputs[chunk], actions[chunk]).numpy()
            for chunk in np.array_split(later, max(1, later.size // 8192))
        ]
    )


def shares(name: str, p_values: NDArray[np.float64], kind: str = "step_p") -> NDArray:
    """Print the shares of ``p_values`` at most 0.05 and 0.01 and by decile; return those."""
    finite = p_values[np.isfinite(p_values)]
    deciles = np.histogram(finite, bins=10, range=(0.0, 1.0))[0] / finite.size
    print(
        f"{kind}_at_most_0.05_{name}: {np.mean(finite <= 0.05):.3f} fraction ({finite.size} steps)"
    )
    print(f"{kind}_at_most_0.01_{name}: {np.mean(finite <= 0.01):.4f} fraction")
    print(f"{kind}_deciles_{name}: {' '.join(f'{share:.3f}' for share in deciles)} fraction")
    return deciles


def report(name: str, p_values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Print a case's figures; return its decile shares."""
    deciles = shares(name, p_values)
    flagged = product_e_process_flags(p_values)
    print(f"product_e_process_fpr_{name}: {flagged.mean():.3f} fraction ({flagged.size} robots)")
    return deciles


def simulated(preset_name: str, settings: list[str], runs: int, seed: int, work: Path) -> Dataset:
    preset = override_preset(PRESETS[preset_name], settings)
    folder = work / f"{preset_name}-{seed}-{'-'.join(settings) or 'as-is'}"
    return read_dataset(generate_dataset(folder, DatasetJob(runs, preset, seed=seed)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector", default="default", help="a shipped detector (sim cases)")
    parser.add_argument("--runs", type=int, default=300, help="reference runs; cases take fewer")
    parser.add_argument("--seed", type=int, default=2001)
    parser.add_argument("--lab", type=Path, default=None, help="a published clone's real runs")
    parser.add_argument("--figure", type=Path, default=Path("step-calibration.png"))
    args = parser.parse_args()
    warnings.simplefilter("ignore", OutsideEnvelopeWarning)  # leaving it is what is measured
    histograms = {}
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        detector = load_named_detector(args.detector)
        preset = detector.envelopes["tuning"].presets[0]
        reference = normal_step_scores(detector, simulated(preset, [], args.runs, args.seed, work))
        reference = np.sort(reference[np.isfinite(reference)])
        for index, (name, settings) in enumerate(CASES.items(), start=1):
            runs = max(5, args.runs // (10 if "robots" in name else 3))
            dataset = simulated(preset, settings, runs, args.seed + index, work)
            p = step_p_values(normal_step_scores(detector, dataset), reference)
            histograms[name] = report(name, p)
            histograms[f"latent {name}"] = shares(
                name, latent_step_p_values(detector, dataset), "latent_p"
            )
        if args.lab is not None:
            lab_detector = load_named_detector("hera-lab")
            tuning = lab_detector.envelopes["tuning"].presets[0]
            lab_reference = normal_step_scores(
                lab_detector, simulated(tuning, [], args.runs, args.seed, work)
            )
            lab_reference = np.sort(lab_reference[np.isfinite(lab_reference)])
            real = read_dataset(import_reference(args.lab, work / "lab").datasets["hardware"])
            p = step_p_values(normal_step_scores(lab_detector, real), lab_reference)
            histograms["lab"] = report("lab", p)
            histograms["latent lab"] = shares(
                "lab", latent_step_p_values(lab_detector, real), "latent_p"
            )
    save_histograms(histograms, args.figure)
    print(f"figure: {args.figure}")


def save_histograms(histograms: dict[str, NDArray[np.float64]], path: Path) -> None:
    """One bar chart per case of its decile shares against the uniform 0.1: conformal
    p-values in the top row, the model's latent ones below."""
    cases = [name for name in histograms if not name.startswith("latent ")]
    fig = Figure(figsize=(3.2 * len(cases), 6.0))
    grid = fig.subplots(2, len(cases), squeeze=False)
    for ax in grid[1]:
        ax.set_xlabel("p-value", fontsize=8)
    panels = [(grid[0][i], name) for i, name in enumerate(cases)]
    panels += [(grid[1][i], f"latent {name}") for i, name in enumerate(cases)]
    for ax, name in panels:
        deciles = histograms[name]
        ax.bar(np.arange(10) / 10 + 0.05, deciles, width=0.09)
        ax.axhline(0.1, color="grey", lw=0.8, ls="--")
        ax.set_title(name.replace("_", " "), fontsize=9)
        ax.set_ylim(0, max(0.35, float(deciles.max()) * 1.1))
    grid[0][0].set_ylabel("conformal: share of normal robot-steps", fontsize=8)
    grid[1][0].set_ylabel("latent: share of normal robot-steps", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    main()
