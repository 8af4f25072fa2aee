"""Figures of detector metrics, and the full report: ``metrics.json``, ``report.md`` and the
figures beside them.

Only matplotlib's object-oriented :class:`~matplotlib.figure.Figure` is used (PNG through the
Agg canvas), imported when a figure is drawn: no pyplot state.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarmguard.behaviours import BEHAVIOURS
from swarmguard.evaluation import Metrics, Rate, RateSeries, write_report
from swarmguard.viz.scenario import save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["save_report"]

#: Panels per row of the per-step and ROC figures.
_PANEL_COLUMNS = 3
#: Detectors per row of the bar chart.
_GROUPS_PER_ROW = 7
_COLOURS = {name: f"C{index}" for index, name in enumerate(BEHAVIOURS)}


def save_report(
    metrics_by_detector: Mapping[str, Metrics],
    out_dir: str | Path,
    *,
    title: str,
    published: Mapping[str, float | Mapping[str, float]] | None = None,
) -> list[Path]:
    """Write :func:`swarmguard.evaluation.write_report`'s ``metrics.json`` and ``report.md``
    with the figures it embeds: ``rates.png`` (specificity, sensitivity per behaviour and
    precision, one group per detector), ``per_step.png`` and, when any detector has a ROC curve,
    ``roc.png``.

    Returns:
        The paths written, the report's first.

    Raises:
        InputError: as :func:`~swarmguard.evaluation.write_report`.

    Usage: ``save_report(swarmguard.evaluation.evaluate(detectors, tests), "out", title="t")``
    writes ``metrics.json``, ``report.md``, ``rates.png``, ``per_step.png`` and ``roc.png``
    (``tests/evaluation/test_report.py`` checks every file).
    """
    has_roc = any(metrics.roc for metrics in metrics_by_detector.values())
    drawers = {"rates.png": _rates_figure, "per_step.png": _per_step_figure}
    if has_roc:
        drawers["roc.png"] = _roc_figure
    paths = write_report(
        metrics_by_detector, out_dir, title=title, published=published, figures=list(drawers)
    )
    folder = Path(out_dir)
    for name, draw in drawers.items():
        paths.append(save_figure(draw(metrics_by_detector, title), folder / name))
    return paths


def _label(name: str) -> str:
    return name.replace("_", " ")


def _ordered(names: set[str]) -> list[str]:
    """Behaviour names in the order of :data:`BEHAVIOURS`."""
    return [name for name in BEHAVIOURS if name in names]


def _error_bars(rates: list[Rate]) -> np.ndarray:
    """(2, len(rates)) distances from each value down to its low and up to its high bound."""
    spans = np.array([[rate.value - rate.low, rate.high - rate.value] for rate in rates]).T
    return np.maximum(spans, 0.0)  # a percentile interval may miss its point estimate


def _rates_figure(metrics_by_detector: Mapping[str, Metrics], title: str) -> Figure:
    """The paper's bar chart: specificity, sensitivity per behaviour and precision of each
    detector, :data:`_GROUPS_PER_ROW` detectors to a row of panels."""
    from matplotlib.figure import Figure

    detectors = list(metrics_by_detector.items())
    behaviours = _ordered({name for _, metrics in detectors for name in metrics.tpr})
    bars = ["specificity", *behaviours, "precision"]
    colours = ["#bbbbbb", *(_COLOURS[name] for name in behaviours), "#333333"]
    width = 0.8 / len(bars)
    rows = [detectors[i : i + _GROUPS_PER_ROW] for i in range(0, len(detectors), _GROUPS_PER_ROW)]
    groups = len(rows[0])
    fig = Figure(figsize=(max(6.0, 1.2 + groups * len(bars) * 0.3), 3.6 * len(rows)))
    axes = fig.subplots(len(rows), 1, squeeze=False).ravel()
    for ax, row in zip(axes, rows, strict=True):
        for index, (bar, colour) in enumerate(zip(bars, colours, strict=True)):
            positions, rates = [], []
            for group, (_, metrics) in enumerate(row):
                if bar == "specificity":
                    fpr = metrics.fpr
                    rate = Rate(1 - fpr.value, 1 - fpr.high, 1 - fpr.low, fpr.count, fpr.total)
                else:
                    rate = metrics.ppv if bar == "precision" else metrics.tpr.get(bar)
                if rate is not None and rate.total:
                    positions.append(group + (index - (len(bars) - 1) / 2) * width)
                    rates.append(rate)
            label = bar if bar in ("specificity", "precision") else f"sensitivity {_label(bar)}"
            if rates:
                values = [rate.value for rate in rates]
                ax.bar(positions, values, width, color=colour, label=label, yerr=_error_bars(rates))
        ax.set_xticks(range(len(row)), [name for name, _ in row], fontsize=8)
        ax.set_xlim(-0.5, groups - 0.5)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("rate of the verdicts")
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    axes[0].set_title(title)
    fig.set_layout_engine("constrained")
    return fig


def _draw_series(ax: Axes, series: RateSeries, colour: str, label: str, style: str) -> None:
    steps = np.arange(1, len(series.value) + 1)
    shown = series.total > 0
    ax.plot(steps[shown], series.value[shown], color=colour, linestyle=style, label=label)
    ax.fill_between(steps[shown], series.low[shown], series.high[shown], color=colour, alpha=0.2)


def _panels(fig: Figure, count: int, width: float, height: float) -> list[Axes]:
    """``count`` axes of ``width`` × ``height`` inches in rows of :data:`_PANEL_COLUMNS`."""
    columns = min(count, _PANEL_COLUMNS)
    rows = -(-count // columns)
    fig.set_size_inches(width * columns + 1.5, height * rows)
    grid = fig.subplots(rows, columns, sharey=True, squeeze=False).ravel()
    for ax in grid[count:]:
        ax.remove()
    return list(grid[:count])


def _per_step_figure(metrics_by_detector: Mapping[str, Metrics], title: str) -> Figure:
    from matplotlib.figure import Figure

    detectors = list(metrics_by_detector.items())
    fig = Figure()
    axes = _panels(fig, len(detectors), width=4.5, height=4.0)
    for ax, (name, metrics) in zip(axes, detectors, strict=True):
        for behaviour in _ordered(set(metrics.tpr_per_step)):
            series = metrics.tpr_per_step[behaviour]
            _draw_series(ax, series, _COLOURS[behaviour], f"TPR {_label(behaviour)}", "-")
        _draw_series(ax, metrics.fpr_per_step, "black", "FPR", "--")
        ax.set_title(name)
        ax.set_xlabel("step")
        ax.set_ylim(0, 1.05)
    for ax in axes[::_PANEL_COLUMNS]:
        ax.set_ylabel("flagged after the step")
    axes[-1].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    fig.suptitle(title)
    fig.set_layout_engine("constrained")
    return fig


def _roc_figure(metrics_by_detector: Mapping[str, Metrics], title: str) -> Figure:
    """One panel per behaviour and one legend: detectors whose curves coincide in every panel
    (the same criterion calibrated for another rate) are drawn once, named together."""
    from matplotlib.figure import Figure

    detectors = list(metrics_by_detector.items())
    behaviours = _ordered({name for _, metrics in detectors for name in metrics.roc})
    groups: dict[tuple[bytes, ...], list[str]] = {}
    for name, metrics in detectors:
        curves = [metrics.roc.get(behaviour) for behaviour in behaviours]
        key = tuple(
            b"" if curve is None else curve.fpr.tobytes() + b"|" + curve.tpr.tobytes()
            for curve in curves
        )
        groups.setdefault(key, []).append(name)
    fig = Figure()
    axes = _panels(fig, len(behaviours), width=3.8, height=4.0)
    styles = _roc_styles(len(groups))
    for ax, behaviour in zip(axes, behaviours, strict=True):
        ax.plot([0, 1], [0, 1], color="#bbbbbb", linewidth=0.8)
        for (colour, style), names in zip(styles, groups.values(), strict=True):
            curve = metrics_by_detector[names[0]].roc.get(behaviour)
            if curve is not None:
                label = " = ".join(names)
                ax.plot(curve.fpr, curve.tpr, color=colour, linestyle=style, label=label)
        ax.set_title(_label(behaviour))
        ax.set_xlabel("FPR")
        ax.set_aspect("equal")
    for ax in axes[::_PANEL_COLUMNS]:
        ax.set_ylabel("TPR")
    handles, labels = _legend_entries(axes)
    legend = {"loc": "outside right upper", "fontsize": 7, "title": "AUROC values: report.md"}
    fig.legend(handles, labels, **legend)
    fig.suptitle(title)
    fig.set_layout_engine("constrained")
    return fig


def _roc_styles(count: int) -> list[tuple[str, str]]:
    """``count`` distinguishable (colour, line style) pairs: matplotlib's ten colours, solid,
    then dashed, then dotted."""
    return [(f"C{index % 10}", ("-", "--", ":")[index // 10 % 3]) for index in range(count)]


def _legend_entries(axes: Sequence[Axes]) -> tuple[list[object], list[str]]:
    """Each label once, in the order the panels first drew it."""
    entries: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    return list(entries.values()), list(entries)
