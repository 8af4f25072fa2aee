"""The countermeasure experiment's figures: success with and without it, coverage, delays."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from swarmguard.errors import InputError
from swarmguard.viz.scenario import save_figure

__all__ = ["save_countermeasure_figures"]

#: The columns each kind's outcomes hold, one value per run.
COLUMNS = ("success_without", "success_with", "cost_ratio_without", "cost_ratio_with",
           "delay_steps")  # fmt: skip


def save_countermeasure_figures(
    outcomes: Mapping[str, Mapping[str, ArrayLike]], folder: str | Path
) -> list[Path]:
    """Write ``folder/figures/success.png`` (the antagonists' success rate without and with
    the countermeasure, per type), ``coverage.png`` (the honest robots' coverage cost relative
    to the honest robots alone, per kind) and ``delay.png`` (detection delays, per type).

    Args:
        outcomes: per kind (an antagonist type, or ``"normal"``), one array per run of each
            of :data:`COLUMNS`: ``success_without``, ``success_with`` (runs,) bool, the
            antagonist won its region; ``cost_ratio_without``, ``cost_ratio_with`` (runs,)
            float, the honest robots' coverage cost relative to them alone; ``delay_steps``
            (runs,) int, steps from the onset to the first flag (-1: never flagged).
        folder: the figures go to ``folder/figures``.

    Returns:
        The figures' paths.

    Raises:
        InputError: a kind lacks one of the columns.
    """
    for kind, columns in outcomes.items():
        missing = [name for name in COLUMNS if name not in columns]
        if missing:
            raise InputError(f"outcomes[{kind!r}]: missing {', '.join(missing)}")
    outcomes = {
        kind: {name: np.asarray(columns[name]) for name in COLUMNS}
        for kind, columns in outcomes.items()
    }
    figures = Path(folder) / "figures"
    kinds = [kind for kind in outcomes if kind != "normal"]
    paths = []

    fig = Figure(figsize=(7.5, 3.6))
    ax = fig.add_subplot()
    where = np.arange(len(kinds))
    for offset, label, field in (
        (-0.2, "without", "success_without"),
        (0.2, "with", "success_with"),
    ):
        rates = [outcomes[kind][field].mean() for kind in kinds]
        ax.bar(where + offset, rates, width=0.4, label=f"{label} the countermeasure")
    ax.set_xticks(where, [kind.replace("_", " ") for kind in kinds], fontsize=8)
    ax.set_ylabel("antagonist's success rate")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8)
    ax.set_title("Does the antagonist get its ROI?")
    paths.append(save_figure(fig, figures / "success.png"))

    fig = Figure(figsize=(7.5, 3.6))
    ax = fig.add_subplot()
    names = list(outcomes)
    without = [outcomes[kind]["cost_ratio_without"] for kind in names]
    with_ = [outcomes[kind]["cost_ratio_with"] for kind in names]
    where = np.arange(len(names))
    ax.boxplot(without, positions=where - 0.2, widths=0.35, showfliers=False)
    boxes = ax.boxplot(
        with_, positions=where + 0.2, widths=0.35, showfliers=False, patch_artist=True
    )
    for box in boxes["boxes"]:
        box.set_facecolor("tab:green")
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.axhline(1.05, color="grey", lw=0.8, ls="--")
    ax.set_xticks(where, [kind.replace("_", " ") for kind in names], fontsize=8)
    ax.set_ylabel("coverage cost / honest robots alone")
    ax.set_title("Honest robots' coverage: without (white) and with (green) the countermeasure")
    paths.append(save_figure(fig, figures / "coverage.png"))

    fig = Figure(figsize=(7.5, 3.6))
    ax = fig.add_subplot()
    delays = [outcomes[kind]["delay_steps"][outcomes[kind]["delay_steps"] >= 0] for kind in kinds]
    top = max([int(d.max()) for d in delays if len(d)] + [1])
    bins = np.arange(min([int(d.min()) for d in delays if len(d)] + [0]), top + 2) - 0.5
    for kind, delay in zip(kinds, delays, strict=True):
        ax.hist(delay, bins=bins, histtype="step", label=kind.replace("_", " "))
    ax.set_xlabel("steps from the attack's onset to the first flag")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    ax.set_title("Detection delay")
    paths.append(save_figure(fig, figures / "delay.png"))
    return paths
