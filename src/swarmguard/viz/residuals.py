"""The residual figure: real robots' one-step residuals beside an identified simulation's."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from swarmguard.viz.scenario import save_figure

__all__ = ["save_residual_figure"]


def save_residual_figure(
    comparisons: Mapping[str, Sequence[Mapping[str, object]]], path: str | Path, *, title: str
) -> Path:
    """Draw median, p90 and p99 of the residual length per stratum, real against simulated.

    Args:
        comparisons: per panel (e.g. a cross-validation fold), rows as
            :meth:`swarmguard.identification.Identification.comparison` gives them.
        path: the PNG to write (atomically).
        title: the figure's title.

    Returns:
        ``path``.
    """
    panels = list(comparisons.items())
    fig = Figure(figsize=(6.5 * len(panels), 4.6), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    styles = {"real": ("black", "o"), "identified": ("tab:blue", "s"), "base": ("tab:grey", "x")}
    for ax, (name, rows) in zip(axes, panels, strict=True):
        strata = [str(row["stratum"]) for row in rows]
        x = np.arange(len(strata))
        for source, (colour, marker) in styles.items():
            values = np.array([row[source] for row in rows], dtype=float) * 100
            values = np.where(values > 0, values, np.nan)
            for q, (offset, alpha) in enumerate(((-0.2, 1.0), (0.0, 0.7), (0.2, 0.45))):
                label = f"{source} (p50, p90, p99)" if q == 0 else None
                ax.scatter(
                    x + offset, values[:, q], color=colour, marker=marker, alpha=alpha, label=label
                )
        ax.set_yscale("log")
        ax.set_xticks(x, strata, rotation=30, ha="right")
        ax.set_ylabel("one-step residual |real - model|, cm")
        ax.set_title(name)
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(title)
    return save_figure(fig, path)
