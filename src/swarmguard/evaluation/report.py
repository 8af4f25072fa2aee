"""Reports of detector metrics: ``metrics.json`` and ``report.md``.

:func:`write_report` sets several detectors (or criteria) side by side, one row each, and beside
published values when given; it embeds figures that :mod:`swarmguard.viz` draws beside it
(:func:`swarmguard.viz.save_report` writes both). Every file goes through
:func:`~swarmguard.atomic.write_atomic`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from swarmguard.atomic import write_atomic
from swarmguard.behaviours import BEHAVIOURS
from swarmguard.errors import InputError
from swarmguard.evaluation.metrics import Metrics, Rate, RocCurve

__all__ = ["PUBLISHABLE", "write_report"]

#: The keys of ``published`` and what they hold: one rate, or rates by behaviour or dataset.
PUBLISHABLE = {
    "tpr": "by behaviour",
    "tpr_successful": "by behaviour",
    "fpr": "one",
    "ppv": "one",
    "tpr_at_end": "by behaviour",
    "fpr_at_end": "one",
    "fpr_by_dataset": "by dataset",
    "ppv_by_dataset": "by dataset",
    "fpr_at_end_by_dataset": "by dataset",
}
#: Most rows of each per-step table (steps are subsampled evenly; metrics.json has all).
_STEP_ROWS = 20
#: What each decision mode's verdict is, for the report.
_VERDICTS = {
    "anytime": "flagged after some step (a flag stands)",
    "final": "flagged by the decision after the robot's last action",
}


def write_report(
    metrics_by_detector: Mapping[str, Metrics],
    out_dir: str | Path,
    *,
    title: str,
    published: Mapping[str, float | Mapping[str, float]] | None = None,
    figures: Sequence[str] = (),
) -> list[Path]:
    """Write ``metrics.json`` and ``report.md`` into ``out_dir``.

    Args:
        metrics_by_detector: the metrics of each detector or criterion, by its name.
        out_dir: the report's folder, created if missing.
        title: heading of the report.
        published: values of the paper to compare with, keyed as :data:`PUBLISHABLE`, e.g.
            ``{"tpr": {"brute_force": 1.0}, "fpr": 0.048}``.
        figures: file names of figures beside the report, embedded at its end.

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
        ...     verdict=np.array([False, True, True, True]),
        ...     flagged_at_end=np.array([False, True, True, True]),
        ...     flagged_per_step=np.array([[0], [1], [1], [1]], dtype=bool),
        ...     valid=np.ones((4, 1), dtype=bool),
        ...     run_statistic=np.array([-1.0, -5.0, -3.0, -4.0]), dataset=["test"] * 4,
        ...     mode="anytime"), resamples=100)
        >>> paths = write_report({"mean": metrics}, tempfile.mkdtemp(), title="Example",
        ...                      published={"fpr": 0.05})
        >>> [path.name for path in paths]
        ['metrics.json', 'report.md']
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
    markdown = _markdown(metrics_by_detector, title, paper, tuple(figures))
    paths.append(write_atomic(folder / "report.md", lambda handle: handle.write(markdown.encode())))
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
        f"Rates of the detectors' verdicts, with {level} bootstrap intervals over runs. TPR: "
        "robots of a behaviour whose verdict is flagged; FPR: normal robots whose verdict is "
        "flagged; PPV: flagged robots that are not normal; FDR per swarm: over runs, the mean "
        "share of normal robots among a run's flagged ones. The verdict depends on the "
        "detector's decision mode: "
        + "; ".join(f"{mode}, {meaning}" for mode, meaning in _VERDICTS.items())
        + ".",
        "",
    ]
    lines += _verdict_section(detectors)
    lines += _at_end_section(detectors)
    lines += _dataset_section(detectors)
    lines += _per_step_section(detectors)
    if paper is not None:
        lines += _published_section(detectors, paper)
    lines += [f"![{Path(figure).stem}]({figure})" for figure in figures]
    return "\n".join([*lines, ""])


def _verdict_section(detectors: list[tuple[str, Metrics]]) -> list[str]:
    behaviours = _ordered({name for _, metrics in detectors for name in metrics.tpr})
    header = ["detector", "decision", *(f"TPR {_label(name)}" for name in behaviours)]
    header += ["FPR", "PPV", "FDR per swarm", "target FPR"]
    rows = []
    for name, metrics in detectors:
        target = "—" if metrics.target_fpr is None else f"{metrics.target_fpr:.3f}"
        if metrics.target_in_interval is False:
            target += " (outside)"
        tprs = [_cell(metrics.tpr.get(behaviour)) for behaviour in behaviours]
        rates = [_cell(metrics.fpr), _cell(metrics.ppv), _cell(metrics.swarm_fdr)]
        rows.append([name, metrics.mode, *tprs, *rates, target])
    lines = ["## Verdicts", "", *_table(header, rows)]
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


def _at_end_section(detectors: list[tuple[str, Metrics]]) -> list[str]:
    """The anytime detectors' decisions after each robot's last action (a final detector's
    verdict is that decision already)."""
    anytime = [(name, metrics) for name, metrics in detectors if metrics.fpr_at_end is not None]
    if not anytime:
        return []
    behaviours = _ordered({name for _, metrics in anytime for name in metrics.tpr_at_end})
    header = ["detector", *(f"TPR {_label(name)}" for name in behaviours), "FPR"]
    rows = [
        [
            name,
            *(_cell(metrics.tpr_at_end.get(behaviour)) for behaviour in behaviours),
            _cell(metrics.fpr_at_end),
        ]
        for name, metrics in anytime
    ]
    intro = (
        "Anytime detectors, decided only after each robot's last action: what they would say "
        "of a robot at the end of its run, had earlier flags not stood."
    )
    return ["## End of run (anytime detectors)", "", intro, "", *_table(header, rows)]


def _auroc_cell(curve: RocCurve | None) -> str:
    if curve is None:
        return "—"
    return f"{_number(curve.auroc)} [{_number(curve.low)}, {_number(curve.high)}]"


def _dataset_section(detectors: list[tuple[str, Metrics]]) -> list[str]:
    rows = []
    for name, metrics in detectors:
        for dataset, fpr in metrics.fpr_by_dataset.items():
            at_end = metrics.fpr_at_end_by_dataset.get(dataset)
            rates = (fpr, metrics.ppv_by_dataset[dataset], at_end)
            rows.append([name, dataset, *map(_cell, rates)])
    header = ["detector", "dataset", "FPR", "PPV", "FPR at end (anytime)"]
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
