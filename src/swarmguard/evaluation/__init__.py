"""Measuring detectors the way the paper does: rates with bootstrap intervals, ROC, reports.

One pipeline (:func:`evaluate`, :func:`judge`) scores test datasets, decides, joins the
datasets' ground truth by (run, robot) and measures. It works on decision arrays
(:class:`RobotOutcomes`, made from a detector's scores, decisions and the truth by
:func:`robot_outcomes`): :func:`summarise` measures them, :func:`write_report` writes the
tables (figures are :mod:`swarmguard.viz`'s: ``viz.save_report`` writes both).
"""

from __future__ import annotations

from swarmguard.evaluation.metrics import (
    Metrics,
    Rate,
    RateSeries,
    RobotOutcomes,
    RocCurve,
    auroc,
    paired_difference_interval,
    rate_with_interval,
    summarise,
)
from swarmguard.evaluation.outcomes import concatenate_outcomes, robot_outcomes
from swarmguard.evaluation.pipeline import Judgement, Scorer, evaluate, judge
from swarmguard.evaluation.report import PUBLISHABLE, write_report

__all__ = [
    "PUBLISHABLE",
    "Judgement",
    "Metrics",
    "Rate",
    "RateSeries",
    "RobotOutcomes",
    "RocCurve",
    "Scorer",
    "auroc",
    "concatenate_outcomes",
    "evaluate",
    "judge",
    "paired_difference_interval",
    "rate_with_interval",
    "robot_outcomes",
    "summarise",
    "write_report",
]
