"""System identification: how far real robots are from our simulator, and the perturbations that
close the gap.

:mod:`~swarmguard.identification.residuals` measures one-step residuals (the recorded next
position against the simulator's prediction from the same measured state, SPEC §11) of real or
simulated runs alike; :mod:`~swarmguard.identification.fit` fits the simulator's motion
perturbations (:class:`swarmguard.simulation.Realism`) so that simulated residuals match the
real ones.
"""

from __future__ import annotations

from swarmguard.identification.fit import (
    QUANTILES,
    REPORT_STRATA,
    SEARCH_SPACE,
    Identification,
    identify,
    residual_quantiles,
    simulate_residuals,
    split_runs,
)
from swarmguard.identification.prediction import OneStepPredictor
from swarmguard.identification.residuals import (
    Residuals,
    concatenate_residuals,
    one_step_residuals,
    recorded_config,
    residuals_from_arrays,
    run_variants,
    shuffled_runs_by_variant,
)

__all__ = [
    "QUANTILES",
    "REPORT_STRATA",
    "SEARCH_SPACE",
    "Identification",
    "OneStepPredictor",
    "Residuals",
    "concatenate_residuals",
    "identify",
    "one_step_residuals",
    "recorded_config",
    "residual_quantiles",
    "residuals_from_arrays",
    "run_variants",
    "shuffled_runs_by_variant",
    "simulate_residuals",
    "split_runs",
]
