"""Measuring detectors the way the paper does: rates with bootstrap intervals, ROC, reports and
their figures.

It works on decision arrays (:class:`RobotOutcomes`, made from a detector's scores and
decisions by :func:`robot_outcomes`): :func:`summarise` measures them, :func:`write_report`
writes the tables and figures.
"""

from __future__ import annotations

from swarmguard.evaluation.metrics import (
    Metrics,
    Rate,
    RateSeries,
    RobotOutcomes,
    RocCurve,
    rate_with_interval,
    summarise,
)
from swarmguard.evaluation.outcomes import concatenate_outcomes, robot_outcomes
from swarmguard.evaluation.report import PUBLISHABLE, write_report

__all__ = [
    "PUBLISHABLE",
    "Metrics",
    "Rate",
    "RateSeries",
    "RobotOutcomes",
    "RocCurve",
    "concatenate_outcomes",
    "rate_with_interval",
    "robot_outcomes",
    "summarise",
    "write_report",
]
