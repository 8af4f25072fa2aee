"""The ablation's box plots: each arm's networks' validation log-likelihoods, side by side."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.figure import Figure

from swarmguard.viz.scenario import save_figure

if TYPE_CHECKING:
    from swarmguard.training.ablation import AblationResult

__all__ = ["save_ablation_figure"]


def save_ablation_figure(results: Sequence[AblationResult], path: str | Path) -> Path:
    """One panel per ablation: a box of each arm's figures, the p-value in the title."""
    fig = Figure(figsize=(3.4 * max(len(results), 1), 3.6))
    axes = fig.subplots(1, max(len(results), 1), squeeze=False)[0]
    for ax, result in zip(axes, results, strict=False):
        labels = [arm.label for arm in result.ablation.arms]
        ax.boxplot(list(result.figures), tick_labels=labels)
        ax.tick_params(axis="x", labelsize=7)
        ax.set_title(f"{result.ablation.name}\np = {result.p_value:.3g}", fontsize=9)
        ax.set_ylabel("validation log-likelihood (m⁻²)", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
