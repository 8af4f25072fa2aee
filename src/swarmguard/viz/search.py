"""A model search's figures: the optimisation history and the parameters' importances."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from swarmguard.viz.scenario import save_figure

__all__ = ["save_search_figures"]


def save_search_figures(study: Any, folder: str | Path) -> list[Path]:
    """Write ``history.png`` (each finished trial's value and the best so far, pruned trials at
    their last reported epoch) and, with two or more complete trials, ``importance.png``
    (Optuna's fANOVA importances) into ``folder``; returns their paths.
    """
    import optuna

    target = Path(folder)
    complete = optuna.trial.TrialState.COMPLETE
    pruned = optuna.trial.TrialState.PRUNED
    fig = Figure(figsize=(7, 3.6))
    ax = fig.add_subplot()
    done = [t for t in study.get_trials() if t.state == complete]
    numbers = np.array([t.number for t in done])
    values = np.array([t.value for t in done])
    ax.plot(numbers, values, "o", label="complete")
    if len(values):
        ax.plot(numbers, np.maximum.accumulate(values), "-", label="best so far")
    cut = [t for t in study.get_trials() if t.state == pruned and t.intermediate_values]
    if cut:
        last = [t.intermediate_values[max(t.intermediate_values)] for t in cut]
        ax.plot([t.number for t in cut], last, "x", color="grey", label="pruned (last epoch)")
    ax.set_xlabel("trial")
    ax.set_ylabel("validation log-likelihood (m⁻²)")
    ax.legend(fontsize=8)
    ax.set_title("Optimisation history")
    paths = [save_figure(fig, target / "history.png")]
    if len(done) >= 2:
        importances = optuna.importance.get_param_importances(study)
        fig = Figure(figsize=(7, 0.4 * max(len(importances), 3) + 1))
        ax = fig.add_subplot()
        names = list(importances)[::-1]
        ax.barh(names, [importances[name] for name in names])
        ax.set_xlabel("importance (fANOVA)")
        ax.set_title("Which settings mattered")
        fig.tight_layout()
        paths.append(save_figure(fig, target / "importance.png"))
    return paths
