"""The ablation: N networks per variant, each with its own seed, compared with Brunner–Munzel.

An :data:`ABLATIONS` entry names two arms, each a model and the hyper-parameters that differ.
Every arm trains ``networks`` networks (seeds ``seed .. seed + networks − 1``, the same seeds for
both arms) on the same training data with the same settings and records each network's best
2-D validation log-likelihood (m⁻²), so every model is judged in one space. The two arms'
figures are compared with the Brunner–Munzel test (``scipy.stats.brunnermunzel``, two-sided),
which needs neither normal figures nor equal variances. Each network's model file is kept in
the ablation's folder, so a rerun resumes where it stopped.
"""

from __future__ import annotations

import functools
import json
import math
import os
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.stats import brunnermunzel

from swarmguard.atomic import write_atomic
from swarmguard.errors import ConfigurationError
from swarmguard.features import ContextEncoder
from swarmguard.models import build_model
from swarmguard.models.base import JSON
from swarmguard.training.data import TrainingData, load_training_data
from swarmguard.training.loop import TrainingConfig, train

__all__ = ["ABLATIONS", "Ablation", "AblationResult", "Arm", "run_ablation"]


@dataclass(frozen=True)
class Arm:
    """One side of an ablation: a label, a model and its hyper-parameters."""

    label: str
    model: str
    hyperparameters: dict[str, JSON]


@dataclass(frozen=True)
class Ablation:
    """Two arms that differ in one thing, and what the comparison asks."""

    name: str
    question: str
    arms: tuple[Arm, Arm]


#: The paper's ablations (SPEC §7) and ours, by name.
ABLATIONS: dict[str, Ablation] = {
    ablation.name: ablation
    for ablation in (
        Ablation(
            "lloyd-target",
            "ours: does telling the set model the Lloyd target help?",
            (Arm("with the Lloyd target", "lloyd", {}), Arm("without", "set", {})),
        ),
        Ablation(
            "typed-lstm",
            "one typed LSTM over every row (the paper's) against two LSTMs (robots, vertices)",
            (Arm("one typed LSTM", "paper", {}), Arm("two LSTMs", "baseline", {})),
        ),
        Ablation(
            "bidirectional",
            "the paper's LSTM reading the rows both ways against forwards only",
            (
                Arm("bidirectional", "paper", {}),
                Arm("unidirectional", "paper", {"bidirectional": False}),
            ),
        ),
        Ablation(
            "action-encoding",
            "the paper's flow on the 3-D encoding of the action against on the raw 2-D action",
            (
                Arm("3-D encoding", "paper", {}),
                Arm("2-D action", "paper", {"action_encoding": "2d"}),
            ),
        ),
        Ablation(
            "row-order",
            "the paper's LSTM reading the rows nearest first against shuffled",
            (
                Arm("nearest first", "paper", {"row_order": "nearest_first"}),
                Arm("shuffled", "paper", {"row_order": "given"}),
            ),
        ),
    )
}


@dataclass(frozen=True)
class AblationResult:
    """One ablation's figures: each arm's networks' validation log-likelihoods and the test.

    Attributes:
        ablation: what was compared. figures: per arm, (networks,) float64, m⁻².
        statistic, p_value: the Brunner–Munzel test of the two arms (see
            :func:`_brunner_munzel`).
    """

    ablation: Ablation
    figures: tuple[np.ndarray, np.ndarray]
    statistic: float
    p_value: float


@functools.lru_cache(maxsize=4)
def _data(path: str, encoder: ContextEncoder, seed: int) -> TrainingData:
    """A training dataset's samples in ``encoder``'s context, read once per process."""
    return load_training_data(path, encoder, seed=seed)


def _network(arm: Arm, index: int, folder: Path, data: str, config: TrainingConfig) -> float:
    """Train (or read back) network ``index`` of ``arm``; its best validation log-likelihood."""
    samples = _data(data, build_model(arm.model, **arm.hyperparameters).encoder, config.seed)
    seeded = replace(config, seed=config.seed + index)
    slug = arm.model + "".join(f"-{k}={v}" for k, v in sorted(arm.hyperparameters.items()))
    result = train(samples, arm.model, folder / slug / f"network-{index}.pt", seeded,
                   arm.hyperparameters)  # fmt: skip
    return float(result.best_validation_loglik)


def _brunner_munzel(first: np.ndarray, second: np.ndarray) -> tuple[float, float]:
    """The two-sided Brunner-Munzel statistic and p-value; where the arms do not overlap at all
    the statistic is infinite and scipy gives no p-value, so the exact permutation p-value of
    complete separation, ``2 / C(n + m, n)``, is given instead (NaN with fewer than two
    networks an arm).

    Example:
        >>> _brunner_munzel(np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0]))
        (inf, 0.1)
    """
    if min(len(first), len(second)) < 2:
        return float("nan"), float("nan")
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # complete separation, handled below
        test = brunnermunzel(first, second)
    statistic, p_value = float(test.statistic), float(test.pvalue)
    if not np.isfinite(statistic):
        p_value = 2.0 / math.comb(len(first) + len(second), len(first))
    return statistic, p_value


def run_ablation(
    data: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    ablations: Sequence[str] = tuple(ABLATIONS),
    networks: int = 10,
    config: TrainingConfig | None = None,
    on_network: Callable[[str, int], None] | None = None,
    pool: Executor | None = None,
) -> list[AblationResult]:
    """Train every arm's networks, test the arms, write ``out/ablation.md`` (a table of
    p-values), ``out/ablation.json`` and ``out/figures/ablation.png`` (box plots).

    Args:
        data: a training dataset folder (its normal runs).
        out: the ablation's folder (networks, report); a rerun resumes.
        ablations: names from :data:`ABLATIONS`.
        networks: networks per arm, seeds ``config.seed ..``.
        config: every network's training settings (default: 20 epochs, batch 512, lr 0.005).
        on_network: called with (ablation name, networks done) after each network.
        pool: where the networks train (e.g. a :class:`~swarmguard.scaleout.RayExecutor`);
            None: here, one after another. The figures are the same either way.

    Raises:
        ConfigurationError: an unknown ablation or fewer than one network.
    """
    unknown = sorted(set(ablations) - set(ABLATIONS))
    if unknown:
        raise ConfigurationError(f"ablations: unknown {unknown}; known: {', '.join(ABLATIONS)}")
    if isinstance(networks, bool) or not isinstance(networks, int) or networks < 1:
        raise ConfigurationError(f"networks: expected an integer >= 1, got {networks!r}")
    settings = config or TrainingConfig(epochs=20, learning_rate=0.005, patience=20)
    folder = Path(out)
    networks_folder = folder / "networks"
    jobs = [
        (name, arm, index)
        for name in ablations
        for arm in ABLATIONS[name].arms
        for index in range(networks)
    ]
    figures: dict[tuple[str, str], list[float]] = {}
    if pool is None:
        outcomes = []
        for name, arm, index in jobs:
            outcomes.append(_network(arm, index, networks_folder, str(data), settings))
            if on_network is not None:
                on_network(name, 1)
    else:
        futures = [pool.submit(_network, arm, i, networks_folder, str(data), settings)
                   for _, arm, i in jobs]  # fmt: skip
        outcomes = []
        for (name, _, _), future in zip(jobs, futures, strict=True):
            outcomes.append(future.result())
            if on_network is not None:
                on_network(name, 1)
    for (name, arm, _), value in zip(jobs, outcomes, strict=True):
        figures.setdefault((name, arm.label), []).append(value)
    results = []
    for name in ablations:
        ablation = ABLATIONS[name]
        first, second = (np.array(figures[(name, arm.label)]) for arm in ablation.arms)
        statistic, p_value = _brunner_munzel(first, second)
        results.append(AblationResult(ablation, (first, second), statistic, p_value))
    _write_report(results, folder, networks, settings)
    return results


def _write_report(
    results: Sequence[AblationResult], folder: Path, networks: int, config: TrainingConfig
) -> None:
    from swarmguard.viz.ablation import save_ablation_figure

    arms = {
        result.ablation.name: {
            arm.label: figures
            for arm, figures in zip(result.ablation.arms, result.figures, strict=True)
        }
        for result in results
    }
    p_values = {result.ablation.name: result.p_value for result in results}
    figure = save_ablation_figure(arms, p_values, folder / "figures" / "ablation.png")
    rows = []
    for result in results:
        first, second = result.figures
        rows.append(
            f"| {result.ablation.name} | {result.ablation.arms[0].label}: "
            f"{first.mean():.3f} ± {first.std():.3f} | {result.ablation.arms[1].label}: "
            f"{second.mean():.3f} ± {second.std():.3f} | {result.statistic:.3f} | "
            f"{result.p_value:.3g} |"
        )
    text = "\n".join(
        [
            "# Ablation",
            "",
            f"{networks} networks per arm (seeds {config.seed}..{config.seed + networks - 1}), "
            f"{config.epochs} epochs each at batch {config.batch_size}, learning rate "
            f"{config.learning_rate}; the figure is each network's best 2-D validation "
            "log-likelihood (m⁻², mean ± standard deviation over networks). The test is "
            "Brunner-Munzel, two-sided; where the arms do not overlap at all its statistic is "
            "infinite and the p-value is the exact permutation one of complete separation.",
            "",
            "| ablation | first arm | second arm | statistic | p-value |",
            "|---|---|---|---|---|",
            *rows,
            "",
            f"![box plots](figures/{figure.name})",
            "",
        ]
    )
    write_atomic(folder / "ablation.md", lambda handle: handle.write(text.encode()))
    facts = [
        {
            "ablation": r.ablation.name,
            "arms": [a.label for a in r.ablation.arms],
            "figures": [f.tolist() for f in r.figures],
            "statistic": r.statistic if np.isfinite(r.statistic) else None,
            "p_value": None if np.isnan(r.p_value) else r.p_value,
        }
        for r in results
    ]
    write_atomic(
        folder / "ablation.json", lambda handle: handle.write(json.dumps(facts, indent=1).encode())
    )
