"""Reports of detector metrics: ``metrics.json``, ``report.md`` and the figures beside them.

:func:`write_report` sets several detectors (or criteria) side by side, one row each, and beside
published values when given. Every file goes through :func:`~swarmguard.atomic.write_atomic`.
matplotlib is imported only when the figures are drawn, and only its object-oriented
:class:`~matplotlib.figure.Figure` is used (PNG through the Agg canvas): no pyplot state.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarmguard.atomic import write_atomic
from swarmguard.behaviours import BEHAVIOURS
from swarmguard.errors import InputError
from swarmguard.evaluation.metrics import Metrics, Rate, RateSeries, RocCurve
from swarmguard.viz import save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["PUBLISHABLE", "write_report"]

#: The keys of ``published`` and what they hold: one rate, or rates by behaviour or dataset.
PUBLISHABLE = {
    "tpr": "by behaviour",
    "tpr_successful": "by behaviour",
    "fpr": "one",
    "fpr_ever": "one",
    "ppv": "one",
    "fpr_by_dataset": "by dataset",
    "fpr_ever_by_dataset": "by dataset",
    "ppv_by_dataset": "by dataset",
}
#: Most rows of each per-step table (steps are subsampled evenly; metrics.json has all).
_STEP_ROWS = 20
#: Panels per row of the per-step and ROC figures.
_PANEL_COLUMNS = 3
#: Detectors per row of the bar chart.
_GROUPS_PER_ROW = 7
_COLOURS = {name: f"C{index}" for index, name in enumerate(BEHAVIOURS)}
_FIGURES = ("rates.png", "per_step.png", "roc.png")


def write_report(
    metrics_by_detector: Mapping[str, Metrics],
    out_dir: str | Path,
    *,
    title: str,
    published: Mapping[str, float | Mapping[str, float]] | None = None,
) -> list[Path]:
    """Write ``metrics.json``, ``report.md`` and the figures ``rates.png`` (specificity,
    sensitivity per behaviour and precision, one group per detector), ``per_step.png`` and,
    when any detector has a ROC curve, ``roc.png`` into ``out_dir``.

    Args:
        metrics_by_detector: the metrics of each detector or criterion, by its name.
        out_dir: the report's folder, created if missing.
        title: heading of the report and its figures.
        published: values of the paper to compare with, keyed as :data:`PUBLISHABLE`, e.g.
            ``{"tpr": {"brute_force": 1.0}, "fpr": 0.048}``.

    Returns:
        The paths written.

    Raises:
        InputError: no detectors, a value that is not a Metrics, a title that is not a string,
            ``out_dir`` is a file, or an unknown key or non-finite value in ``published``.

    Example:
        >>> import tempfile
        >>> from swarmguard.evaluation import RobotOutcomes, summarise
        >>> metrics = summarise(RobotOutcomes(
        ...     run_id=np.array([0, 0, 1, 1]), behaviour=["normal", "spoofing"] * 2,
        ...     antagonist_succeeded=np.array([False, True, False, True]),
        ...     flagged_final=np.array([False, True, True, True]),
        ...     flagged_per_step=np.array([[0], [1], [1], [1]], dtype=bool),
        ...     valid=np.ones((4, 1), dtype=bool),
        ...     run_statistic=np.array([-1.0, -5.0, -3.0, -4.0]), dataset=["test"] * 4),
        ...     resamples=100)
        >>> paths = write_report({"mean": metrics}, tempfile.mkdtemp(), title="Example",
        ...                      published={"fpr": 0.05})
        >>> [path.name for path in paths]
        ['metrics.json', 'report.md', 'rates.png', 'per_step.png', 'roc.png']
    """
    _check_metrics(metrics_by_detector)
    if not isinstance(title, str):
        raise InputError(f"title: expected a string, got {type(title).__name__}")
    paper = _check_published(published)
    folder = Path(out_dir)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"out_dir: expected a folder, got the file {folder}")
    folder.mkdir(parents=True, exist_ok=True)
    payload = {
        "title": title,
        "detectors": {name: metrics.to_dict() for name, metrics in metrics_by_detector.items()},
        "published": paper,
    }
    text = json.dumps(payload, indent=2, allow_nan=False) + "\n"
    paths = [write_atomic(folder / "metrics.json", lambda handle: handle.write(text.encode()))]
    has_roc = any(metrics.roc for metrics in metrics_by_detector.values())
    figures = _FIGURES if has_roc else _FIGURES[:2]
    markdown = _markdown(metrics_by_detector, title, paper, figures)
    paths.append(write_atomic(folder / "report.md", lambda handle: handle.write(markdown.encode())))
    paths.append(save_figure(_rates_figure(metrics_by_detector, title), folder / "rates.png"))
    paths.append(save_figure(_per_step_figure(metrics_by_detector, title), folder / "per_step.png"))
    if has_roc:
        paths.append(save_figure(_roc_figure(metrics_by_detector, title), folder / "roc.png"))
    return paths


def _check_metrics(metrics_by_detector: Mapping[str, Metrics]) -> None:
    if not isinstance(metrics_by_detector, Mapping) or not metrics_by_detector:
        raise InputError("metrics_by_detector: expected a non-empty mapping of name to Metrics")
    for name, metrics in metrics_by_detector.items():
        if not (isinstance(name, str) and name) or not isinstance(metrics, Metrics):
            raise InputError(
                f"metrics_by_detector: expected non-empty names and Metrics, got {name!r}: "
                f"{type(metrics).__name__}"
            )


def _finite(name: str, value: object) -> float:
    number = value if isinstance(value, float | int) and not isinstance(value, bool) else None
    if number is None or not math.isfinite(number):
        raise InputError(f"published[{name!r}]: expected a finite number, got {value!r}")
    return float(number)


def _check_published(
    published: Mapping[str, float | Mapping[str, float]] | None,
) -> dict[str, float | dict[str, float]] | None:
    """A plain, validated copy of ``published``."""
    if published is None:
        return None
    paper: dict[str, float | dict[str, float]] = {}
    for key, value in published.items():
        if key not in PUBLISHABLE:
            raise InputError(
                f"published: unknown key {key!r}; choose from: {', '.join(PUBLISHABLE)}"
            )
        if PUBLISHABLE[key] == "one":
            paper[key] = _finite(key, value)
        elif isinstance(value, Mapping):
            paper[key] = {str(item): _finite(f"{key}.{item}", rate) for item, rate in value.items()}
        else:
            raise InputError(
                f"published[{key!r}]: expected values {PUBLISHABLE[key]}, got {value!r}"
            )
    return paper


def _number(value: float) -> str:
    return "—" if math.isnan(value) else f"{value:.3f}"


def _cell(rate: Rate | None) -> str:
    if rate is None or rate.total == 0:
        return "—"
    return f"{rate.value:.3f} [{rate.low:.3f}, {rate.high:.3f}]"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    def line(cells: list[str]) -> str:
        return "| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |"

    return [line(header), line(["---"] * len(header)), *(line(row) for row in rows), ""]


def _label(name: str) -> str:
    return name.replace("_", " ")


def _ordered(names: set[str]) -> list[str]:
    """Behaviour names in the order of :data:`BEHAVIOURS`."""
    return [name for name in BEHAVIOURS if name in names]


def _markdown(
    metrics_by_detector: Mapping[str, Metrics],
    title: str,
    paper: dict[str, float | dict[str, float]] | None,
    figures: tuple[str, ...],
) -> str:
    detectors = list(metrics_by_detector.items())
    level = ", ".join(sorted({f"{metrics.level:.0%}" for _, metrics in detectors}))
    lines = [
        f"# {title}",
        "",
        f"Rates at the end of each run, with {level} bootstrap intervals over runs. TPR: flagged "
        "robots of a behaviour; FPR: flagged normal robots (ever: after some step); PPV: flagged "
        "robots that are not normal.",
        "",
    ]
    lines += _end_of_run_section(detectors)
    lines += _dataset_section(detectors)
    lines += _per_step_section(detectors)
    if paper is not None:
        lines += _published_section(detectors, paper)
    lines += [f"![{Path(figure).stem}]({figure})" for figure in figures]
    return "\n".join([*lines, ""])


def _end_of_run_section(detectors: list[tuple[str, Metrics]]) -> list[str]:
    behaviours = _ordered({name for _, metrics in detectors for name in metrics.tpr})
    header = ["detector", *(f"TPR {_label(name)}" for name in behaviours)]
    header += ["FPR", "FPR (ever)", "PPV", "target FPR"]
    rows = []
    for name, metrics in detectors:
        target = "—" if metrics.target_fpr is None else f"{metrics.target_fpr:.3f}"
        if metrics.target_in_interval is False:
            target += " (outside)"
        tprs = [_cell(metrics.tpr.get(behaviour)) for behaviour in behaviours]
        rates = (metrics.fpr, metrics.fpr_ever, metrics.ppv)
        rows.append([name, *tprs, *map(_cell, rates), target])
    lines = ["## End of run", "", *_table(header, rows)]
    successful = _ordered({name for _, metrics in detectors for name in metrics.tpr_successful})
    if successful:
        rows = [
            [name, *(_cell(metrics.tpr_successful.get(b)) for b in successful)]
            for name, metrics in detectors
        ]
        lines += ["## TPR counting only successful antagonists", ""]
        lines += _table(["detector", *map(_label, successful)], rows)
    roc = _ordered({name for _, metrics in detectors for name in metrics.roc})
    if roc:
        rows = []
        for name, metrics in detectors:
            curves = [metrics.roc.get(behaviour) for behaviour in roc]
            rows.append([name, *(_auroc_cell(curve) for curve in curves)])
        lines += ["## AUROC (each behaviour against all normal robots)", ""]
        lines += _table(["detector", *map(_label, roc)], rows)
    return lines


def _auroc_cell(curve: RocCurve | None) -> str:
    if curve is None:
        return "—"
    return f"{_number(curve.auroc)} [{_number(curve.low)}, {_number(curve.high)}]"


def _dataset_section(detectors: list[tuple[str, Metrics]]) -> list[str]:
    rows = []
    for name, metrics in detectors:
        for dataset, fpr in metrics.fpr_by_dataset.items():
            rates = (fpr, metrics.fpr_ever_by_dataset[dataset], metrics.ppv_by_dataset[dataset])
            rows.append([name, dataset, *map(_cell, rates)])
    header = ["detector", "dataset", "FPR", "FPR (ever)", "PPV"]
    return ["## By test dataset", "", *_table(header, rows)]


def _per_step_section(detectors: list[tuple[str, Metrics]]) -> list[str]:
    lines = [
        "## Per step",
        "",
        "At step t: robots flagged after step t among those that acted at step t (values only; "
        "intervals in metrics.json and per_step.png).",
        "",
    ]
    for name, metrics in detectors:
        steps = len(metrics.fpr_per_step.value)
        shown = np.unique(np.linspace(0, steps - 1, min(steps, _STEP_ROWS)).round().astype(int))
        behaviours = _ordered(set(metrics.tpr_per_step))
        header = ["step", "FPR", *(f"TPR {_label(behaviour)}" for behaviour in behaviours)]
        series = [metrics.fpr_per_step, *(metrics.tpr_per_step[b] for b in behaviours)]
        rows = [[str(step + 1), *(_number(s.value[step]) for s in series)] for step in shown]
        lines += [f"### {name}", "", *_table(header, rows)]
    return lines


def _published_section(
    detectors: list[tuple[str, Metrics]], paper: dict[str, float | dict[str, float]]
) -> list[str]:
    """One row per detector, one column per published quantity (its value in the header)."""
    quantities = [
        (key, item, reference)
        for key, value in paper.items()
        for item, reference in (value.items() if isinstance(value, dict) else [("", value)])
    ]
    header = ["detector"] + [
        f"{_label(key)} {_label(item)}".strip() + f" (paper {reference:.3f})"
        for key, item, reference in quantities
    ]
    rows, outside = [], False
    for name, metrics in detectors:
        cells = [name]
        for key, item, reference in quantities:
            attribute = getattr(metrics, key)
            rate = attribute.get(item) if isinstance(attribute, Mapping) else attribute
            cell = _cell(rate)
            if rate is not None and rate.total and not rate.low <= reference <= rate.high:
                cell += " *"
                outside = True
            cells.append(cell)
        rows.append(cells)
    lines = ["## Ours beside the paper", ""]
    lines += _table(header, rows)
    if outside:
        lines += ["\\* the paper's value lies outside our interval.", ""]
    return lines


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
        ax.set_ylabel("rate at the end of the run")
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
