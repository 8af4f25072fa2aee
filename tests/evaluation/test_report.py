"""The report writes its JSON, Markdown and (with viz) figures atomically, states each
detector's decision mode, and sets ours beside the paper."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from swarmguard.errors import InputError
from swarmguard.evaluation import Metrics, RobotOutcomes, summarise, write_report
from swarmguard.viz import save_report

PUBLISHED = {"tpr": {"brute_force": 1.0, "sneaky": 0.96}, "fpr": 0.048}


def metrics(
    verdict: list[bool], behaviour: list[str] | None = None, mode: str = "anytime"
) -> Metrics:
    """3 runs of 2 robots, 2 steps: normal, brute force, normal, brute force, normal, sneaky."""
    flagged = np.array(verdict)
    outcomes = RobotOutcomes(
        run_id=np.array([0, 0, 1, 1, 2, 2]),
        behaviour=behaviour or ["normal", "brute_force"] * 2 + ["normal", "sneaky"],
        antagonist_succeeded=np.array([False, True, False, True, False, False]),
        verdict=flagged,
        flagged_at_end=flagged,
        flagged_per_step=np.stack([np.zeros(6, bool), flagged], axis=1),
        valid=np.ones((6, 2), dtype=bool),
        run_statistic=np.array([-1.0, -3.0, 0.0, 0.0, 2.0, -5.0]),
        dataset=["sim"] * 4 + ["hardware"] * 2,
        mode=mode,
    )
    return summarise(outcomes, target_fpr=0.05, resamples=100)


def test_writes_every_file_and_json_round_trips(tmp_path: Path) -> None:
    detectors = {
        "mean 5 %": metrics([True, True, False, False, False, True]),
        "naive 5 %": metrics([False, True, False, True, False, True]),
    }
    out = tmp_path / "report"
    assert [p.name for p in write_report(detectors, tmp_path / "tables", title="x")] == [
        "metrics.json",
        "report.md",
    ]  # the tables alone draw nothing
    paths = save_report(detectors, out, title="Simulation", published=PUBLISHED)
    names = ["metrics.json", "report.md", "rates.png", "per_step.png", "roc.png"]
    assert [path.name for path in paths] == names
    assert sorted(path.name for path in out.iterdir()) == sorted(names)  # no temporary files
    for path in paths[2:]:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    stored = json.loads((out / "metrics.json").read_text())
    assert stored["title"] == "Simulation"
    assert stored["published"] == PUBLISHED
    for name, value in detectors.items():
        assert stored["detectors"][name] == value.to_dict()


def _cell_text(rate: object) -> str:
    return f"{rate.value:.3f} [{rate.low:.3f}, {rate.high:.3f}]"


def test_markdown_tables_hold_the_numbers(tmp_path: Path) -> None:
    mean = metrics([True, True, False, False, False, True])
    final = metrics([True, True, False, False, False, True], mode="final")
    report = {"mean": mean, "mean final": final}
    save_report(report, tmp_path, title="Simulation", published=PUBLISHED)
    text = (tmp_path / "report.md").read_text()
    assert text.startswith("# Simulation\n")
    header = (
        "| detector | decision | TPR brute force | TPR sneaky | FPR | PPV | FDR per swarm | "
        "target FPR |"
    )
    assert header in text and "| mean | anytime | " in text and "| mean final | final | " in text
    at_end = text.split("## End of run (anytime detectors)")[1].split("##")[0]
    assert "| mean |" in at_end and "| mean final |" not in at_end  # its verdict is the end
    fpr = mean.fpr
    assert f"| {fpr.value:.3f} [{fpr.low:.3f}, {fpr.high:.3f}] |" in text
    assert "| mean | 0.500 [" in text  # brute force: 1 of 2
    assert "| mean | hardware |" in text and "| mean | sim |" in text
    assert "## Per step" in text and "| step | FPR | TPR brute force | TPR sneaky |" in text
    assert "## Ours beside the paper" in text
    assert "| detector | tpr brute force (paper 1.000) |" in text and "fpr (paper 0.048)" in text
    beside = text.split("## Ours beside the paper")[1]
    assert f"| mean | {_cell_text(mean.tpr['brute_force'])}" in beside
    assert "![roc](roc.png)" in text


def test_report_without_normal_robots_has_no_roc(tmp_path: Path) -> None:
    only_antagonists = metrics([True] * 6, behaviour=["brute_force"] * 4 + ["sneaky"] * 2)
    paths = save_report({"mean": only_antagonists}, tmp_path, title="No normal robots")
    assert "roc.png" not in [path.name for path in paths]
    assert (
        "| mean | anytime | 1.000 [1.000, 1.000] | 1.000 [1.000, 1.000] | — |"
        in (tmp_path / "report.md").read_text()
    )


def test_refuses_bad_arguments_before_writing(tmp_path: Path) -> None:
    good = {"mean": metrics([True, True, False, False, False, True])}
    file = tmp_path / "taken"
    file.write_text("")
    with pytest.raises(InputError, match="out_dir"):
        write_report(good, file, title="x")
    with pytest.raises(InputError, match="unknown key 'auc'"):
        write_report(good, tmp_path / "a", title="x", published={"auc": 0.9})
    with pytest.raises(InputError, match="published\\['tpr'\\]"):
        write_report(good, tmp_path / "b", title="x", published={"tpr": 0.9})
    with pytest.raises(InputError, match="metrics_by_detector"):
        write_report({}, tmp_path / "c", title="x")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["taken"]


def test_roc_figure_draws_coinciding_curves_once_with_one_legend() -> None:
    """The ROC depends on the statistic, not the rate: "mean 5 %" and "mean 1 %" are one curve."""
    from swarmguard.viz.metrics import _roc_figure

    same = metrics([True, True, False, False, False, True])
    other = metrics([True, True, False, False, False, True])
    other.roc["sneaky"] = other.roc["brute_force"]
    figure = _roc_figure({"mean 5 %": same, "mean 1 %": same, "naive": other}, "ROC")
    panels = [ax for ax in figure.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == ["brute force", "sneaky"]
    for ax in panels:  # the diagonal, then one line per distinct detector
        assert [line.get_label() for line in ax.get_lines()[1:]] == [
            "mean 5 % = mean 1 %",
            "naive",
        ]
        assert ax.get_legend() is None
    (legend,) = figure.legends
    assert [text.get_text() for text in legend.get_texts()] == ["mean 5 % = mean 1 %", "naive"]
