"""The ablation's box plots: each arm's networks' validation log-likelihoods, side by side."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from swarmguard.viz.scenario import save_figure

__all__ = ["save_ablation_figure"]


def save_ablation_figure(
    arms: Mapping[str, Mapping[str, ArrayLike]], p_values: Mapping[str, float], path: str | Path
) -> Path:
    """One panel per ablation: a box of each arm's figures, the p-value in the title.

    Args:
        arms: per ablation's name, each arm's label and its networks' figures,
            (networks,) validation log-likelihoods, m⁻².
        p_values: per ablation's name, the p-value of its arms' test.
        path: the PNG to write.

    Example:
        >>> import tempfile
        >>> arms = {"bidirectional": {"on": [5.8, 5.9, 5.85], "off": [5.6, 5.7, 5.65]}}
        >>> path = Path(tempfile.mkdtemp()) / "ablation.png"
        >>> save_ablation_figure(arms, {"bidirectional": 0.01}, path).stat().st_size > 0
        True
    """
    fig = Figure(figsize=(3.4 * max(len(arms), 1), 3.6))
    axes = fig.subplots(1, max(len(arms), 1), squeeze=False)[0]
    for ax, (name, figures) in zip(axes, arms.items(), strict=False):
        ax.boxplot([np.asarray(values) for values in figures.values()], tick_labels=list(figures))
        ax.tick_params(axis="x", labelsize=7)
        ax.set_title(f"{name}\np = {p_values[name]:.3g}", fontsize=9)
        ax.set_ylabel("validation log-likelihood (m⁻²)", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
