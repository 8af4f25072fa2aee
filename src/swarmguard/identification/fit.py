"""Fitting the simulator's motion perturbations to real runs, and writing them as a preset file.

The real runs' one-step residuals (:mod:`~swarmguard.identification.residuals`) are summarised
by their quantiles in a few strata — the first step, later steps with a neighbour closer than
0.6 m and between 0.6 and 1 m, each by the step the model predicts (under or over 10 cm), and
beyond 1 m (short, medium and long steps) — plus, over robots, each robot's largest and mean
log residual, and the spread of each run's and each robot's typical relative error (one robot,
or one run, is consistently worse than another). A candidate
:class:`~swarmguard.simulation.Realism` is judged by simulating the fitted runs' own scenes
(their polygons and start positions, every robot normal, a few seeded replicates), measuring
the simulated residuals the same way, and adding up the squared differences of log quantiles.
Optuna's TPE sampler searches the perturbations, with the same seeds for every candidate so
that two candidates differ only by their perturbations.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import optuna
from numpy.typing import NDArray

from swarmguard.behaviours import Normal
from swarmguard.checks import check_count, check_positive
from swarmguard.data import Dataset
from swarmguard.errors import InputError
from swarmguard.geometry import ConvexPolygon
from swarmguard.identification.residuals import (
    Residuals,
    one_step_residuals,
    residuals_from_arrays,
    shuffled_runs_by_variant,
)
from swarmguard.simulation import Realism, Scenario, ScenarioPreset, simulate

__all__ = [
    "QUANTILES",
    "REPORT_STRATA",
    "SEARCH_SPACE",
    "Identification",
    "identify",
    "residual_quantiles",
    "simulate_residuals",
    "split_runs",
]

#: Quantiles of the residual length that are matched in every stratum.
QUANTILES = (0.5, 0.75, 0.9, 0.97, 0.99)

#: The perturbations identified and their search ranges: (low, high, log scale).
SEARCH_SPACE: dict[str, tuple[float, float, bool]] = {
    "step_length_spread": (1e-3, 0.3, True),
    "heading_error_std_deg": (0.05, 20.0, True),
    "motion_noise_std": (1e-4, 0.02, True),
    "first_step_noise_std": (1e-4, 0.3, True),
    "contact_noise_std": (1e-4, 0.3, True),
    "contact_step_spread": (1e-3, 1.0, True),
    "slip_probability": (1e-3, 0.3, True),
    "slip_std": (0.005, 0.4, True),
    "robot_step_spread": (1e-3, 0.3, True),
    "robot_heading_std_deg": (0.05, 20.0, True),
    "run_noise_spread": (0.0, 1.5, False),
}

#: Residual lengths below this count as this (metres) when log quantiles are compared.
_FLOOR_M = 5e-4

#: Steps the model predicts shorter than this count as this when relative errors are taken.
_RELATIVE_FLOOR_M = 0.02


def _strata(residuals: Residuals) -> dict[str, NDArray[np.bool_]]:
    """The robot-steps of each stratum the fit matches."""
    later = residuals.step > 0
    near = residuals.nearest_neighbour_m
    predicted = np.hypot(*residuals.predicted_action.T)
    far = later & (near >= 1.0)
    return {
        "first step": ~later,
        "later, neighbour < 0.6 m, step < 10 cm": later & (near < 0.6) & (predicted < 0.1),
        "later, neighbour < 0.6 m, step > 10 cm": later & (near < 0.6) & (predicted >= 0.1),
        "later, neighbour 0.6-1 m, step < 10 cm": later
        & (near >= 0.6)
        & (near < 1.0)
        & (predicted < 0.1),
        "later, neighbour 0.6-1 m, step > 10 cm": later
        & (near >= 0.6)
        & (near < 1.0)
        & (predicted >= 0.1),
        "later, neighbour > 1 m, step < 5 cm": far & (predicted < 0.05),
        "later, neighbour > 1 m, step 5-30 cm": far & (predicted >= 0.05) & (predicted < 0.3),
        "later, neighbour > 1 m, step > 30 cm": far & (predicted >= 0.3),
    }


def _report_strata(residuals: Residuals) -> dict[str, NDArray[np.bool_]]:
    later = residuals.step > 0
    near = residuals.nearest_neighbour_m
    return {
        "all": np.ones(len(residuals), dtype=bool),
        "first step": ~later,
        "later steps": later,
        "neighbour < 0.6 m": near < 0.6,
        "neighbour 0.6-1 m": (near >= 0.6) & (near < 1.0),
        "neighbour > 1 m": near >= 1.0,
    }


#: The strata :meth:`Identification.comparison` reports.
REPORT_STRATA = (
    "all",
    "first step",
    "later steps",
    "neighbour < 0.6 m",
    "neighbour 0.6-1 m",
    "neighbour > 1 m",
)


def _spread(residuals: Residuals, by_robot: bool) -> NDArray[np.float64]:
    """(3,) the 10th, 50th and 90th percentile, over runs (or robots), of each one's median
    relative error: how much noisier one run (or one robot) is than another."""
    predicted = np.maximum(np.hypot(*residuals.predicted_action.T), _RELATIVE_FLOOR_M)
    relative = residuals.error_m / predicted
    keys = np.stack([residuals.run_id, residuals.robot if by_robot else residuals.run_id])
    groups, inverse = np.unique(keys, axis=1, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    starts = np.searchsorted(inverse[order], np.arange(groups.shape[1]))
    medians = np.array([np.median(part) for part in np.split(relative[order], starts[1:])])
    return np.quantile(medians, (0.1, 0.5, 0.9))


def residual_quantiles(
    residuals: Residuals, quantiles: tuple[float, ...] = QUANTILES, *, report: bool = False
) -> dict[str, tuple[int, NDArray[np.float64]]]:
    """Per stratum: its robot-steps and the quantiles of their residual length (metres).

    Args:
        residuals: real or simulated one-step residuals.
        quantiles: which quantiles.
        report: the strata of the printed comparison (:data:`REPORT_STRATA`) instead of the
            finer ones the fit matches.

    Returns:
        stratum name → (count, (len(quantiles),) float64 metres; NaN for an empty stratum).
    """
    strata = _report_strata(residuals) if report else _strata(residuals)
    lengths = residuals.error_m
    table = {}
    for name, rows in strata.items():
        count = int(rows.sum())
        values = np.quantile(lengths[rows], quantiles) if count else np.full(len(quantiles), np.nan)
        table[name] = (count, values)
    return table


#: Quantiles, over robots, of each robot's largest residual and of its mean log residual that
#: are matched: what decides whether one bad step, or a run of middling ones, flags a normal
#: robot (the tail matters most for a detector that flags a few percent).
ROBOT_QUANTILES = (0.5, 0.75, 0.9, 0.95, 0.98)


def robot_summaries(residuals: Residuals) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per robot of each run: its largest residual (metres) and the mean of log(residual + 1 mm)
    over its steps, each (robots,) float64."""
    robots, inverse = np.unique(
        np.stack([residuals.run_id, residuals.robot]), axis=1, return_inverse=True
    )
    inverse = inverse.reshape(-1)
    maxima = np.zeros(robots.shape[1])
    np.maximum.at(maxima, inverse, residuals.error_m)
    logs = np.bincount(inverse, np.log(residuals.error_m + 1e-3), minlength=robots.shape[1])
    return maxima, logs / np.bincount(inverse, minlength=robots.shape[1])


#: Quantiles of the residual's components along and across the predicted step that are matched.
COMPONENT_QUANTILES = (0.5, 0.9)


def _component_quantiles(residuals: Residuals) -> NDArray[np.float64]:
    """(4,) metres: quantiles of |along| and |across|, the residual's components along the
    predicted step and perpendicular to it (real robots err about equally in both; a fit that
    explains everything by length errors, or by turns, is told apart here)."""
    predicted = residuals.predicted_action
    length = np.maximum(np.hypot(*predicted.T), 1e-9)
    unit = predicted / length[:, None]
    error = residuals.residual
    along = np.abs(np.sum(error * unit, axis=1))
    across = np.abs(unit[:, 0] * error[:, 1] - unit[:, 1] * error[:, 0])
    return np.concatenate(
        [np.quantile(along, COMPONENT_QUANTILES), np.quantile(across, COMPONENT_QUANTILES)]
    )


def _penalty(difference: NDArray[np.float64], lighter_penalty: float) -> float:
    """Mean squared (simulated − real) log-quantile difference, the squares where the simulation
    is lighter than the real runs weighted by ``lighter_penalty``."""
    weights = np.where(difference < 0, lighter_penalty, 1.0)
    return float(np.mean(weights * difference**2))


def _loss(real: Residuals, simulated: Residuals, lighter_penalty: float = 1.0) -> float:
    """Weighted squared differences of log quantiles: per stratum, of each robot's largest
    and mean log residual, and of the run and robot spreads."""
    real_table = residual_quantiles(real)
    simulated_table = residual_quantiles(simulated)
    total, weights = 0.0, 0.0
    for name, (count, values) in real_table.items():
        if count < 5:
            continue
        usable = np.array([q <= 1 - 2 / count or q <= 0.5 for q in QUANTILES])
        other = simulated_table[name][1]
        if np.isnan(other).any():
            difference = np.full(usable.sum(), 5.0)
        else:
            difference = np.log(np.maximum(other, _FLOOR_M)) - np.log(np.maximum(values, _FLOOR_M))
            difference = difference[usable]
        weight = math.sqrt(count)
        total += weight * _penalty(difference, lighter_penalty)
        weights += weight
    simulated_strata = _strata(simulated)
    for name, rows in _strata(real).items():
        simulated_rows = simulated_strata[name]
        if rows.sum() < 10 or simulated_rows.sum() < 10:
            continue
        difference = np.log(
            np.maximum(_component_quantiles(simulated.select(simulated_rows)), _FLOOR_M)
        ) - np.log(np.maximum(_component_quantiles(real.select(rows)), _FLOOR_M))
        weight = math.sqrt(rows.sum())
        total += weight * _penalty(difference, lighter_penalty)
        weights += weight
    (real_maxima, real_logs), (simulated_maxima, simulated_logs) = (
        robot_summaries(real),
        robot_summaries(simulated),
    )
    n_robots = len(real_maxima)
    maxima = np.log(np.maximum(np.quantile(simulated_maxima, ROBOT_QUANTILES), _FLOOR_M)) - np.log(
        np.maximum(np.quantile(real_maxima, ROBOT_QUANTILES), _FLOOR_M)
    )
    # the mean log residual is already a log: its quantiles differ in natural-log units
    means = np.quantile(simulated_logs, ROBOT_QUANTILES) - np.quantile(real_logs, ROBOT_QUANTILES)
    for difference in (maxima, means):
        weight = math.sqrt(n_robots) * 3.0
        total += weight * _penalty(difference, lighter_penalty)
        weights += weight
    for by_robot in (False, True):
        spread = np.log(_spread(simulated, by_robot)) - np.log(_spread(real, by_robot))
        weight = math.sqrt(n_robots if by_robot else len(np.unique(real.run_id))) * 2.0
        total += weight * _penalty(spread, lighter_penalty)
        weights += weight
    return total / weights


def split_runs(
    dataset: Dataset, holdout: float, seed: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Split a dataset's runs into (fit, held out), a ``holdout`` fraction of each variant held
    out, drawn from ``seed``.

    Raises:
        InputError: ``holdout`` not in [0, 1).
    """
    if not 0.0 <= holdout < 1.0:
        raise InputError(f"holdout: expected a fraction in [0, 1), got {holdout!r}")
    fit, held = [], []
    for runs in shuffled_runs_by_variant(dataset, seed):
        n_held = round(holdout * len(runs))
        held.extend(runs[:n_held].tolist())
        fit.extend(runs[n_held:].tolist())
    return np.array(sorted(fit), dtype=np.int64), np.array(sorted(held), dtype=np.int64)


def simulate_residuals(
    dataset: Dataset,
    run_ids: NDArray[np.int64],
    preset: ScenarioPreset,
    realism: Realism,
    *,
    replicates: int = 4,
    seed: int = 0,
) -> Residuals:
    """The one-step residuals of simulated copies of some real runs' scenes.

    Each run's polygon and start positions are simulated ``replicates`` times with every robot
    normal, ``preset``'s loop settings and ``realism``'s perturbations, and measured exactly as
    the real runs are (:func:`~swarmguard.identification.residuals_from_arrays`).

    Returns:
        Residuals whose ``run_id`` numbers the simulated copies (each replicate is a run of its
        own) and whose ``variant`` is ``"simulated"``.
    """
    check_count("replicates", replicates)
    scenes = [dataset.arrays(int(run_id)) for run_id in run_ids]
    scenarios = []
    for k, scene in enumerate(scenes):
        polygon = ConvexPolygon(scene.polygon)
        for replicate in range(replicates):
            run_seed = int(
                np.random.SeedSequence([seed, int(run_ids[k]), replicate]).generate_state(1)[0]
            )
            scenarios.append(
                Scenario.sample(
                    polygon,
                    [Normal()] * scene.broadcast.shape[1],
                    seed=run_seed,
                    start_positions=scene.broadcast[0],
                    realism=realism,
                )
            )
    config = dataclasses.replace(preset.simulation_config(), realism=realism)
    result = simulate(scenarios, config)
    return residuals_from_arrays(
        result.broadcast_positions,
        result.n_steps,
        result.n_robots,
        result.behaviours == "normal",
        [scenario.polygon for scenario in scenarios],
        dataclasses.replace(config, realism=Realism()),
        run_ids=np.arange(len(scenarios)),
        variants=["simulated"] * len(scenarios),
    )


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found.

    Attributes:
        realism: the identified perturbations (the base preset's other perturbations kept).
        loss: the fit's objective on the fitted runs (0 = every quantile matched).
        fit_runs: (F,) the run ids fitted. held_out_runs: (H,) the run ids not fitted.
        trials: candidates tried.
        real: residuals of the held-out runs (of the fitted runs when none are held out).
        simulated: residuals of their simulated copies under ``realism``.
        untouched: residuals of their simulated copies under the base preset's perturbations.
    """

    realism: Realism
    loss: float
    fit_runs: NDArray[np.int64]
    held_out_runs: NDArray[np.int64]
    trials: int
    real: Residuals
    simulated: Residuals
    untouched: Residuals

    def comparison(self) -> list[dict[str, object]]:
        """Rows of (stratum, count real, real median/p90/p99 m, identified median/p90/p99 m,
        base median/p90/p99 m) on the runs reported (held out when there are)."""
        quantiles = (0.5, 0.9, 0.99)
        tables = [
            residual_quantiles(part, quantiles, report=True)
            for part in (self.real, self.simulated, self.untouched)
        ]
        rows = []
        for name in REPORT_STRATA:
            (count, real), (_, simulated), (_, base) = (table[name] for table in tables)
            rows.append(
                {
                    "stratum": name,
                    "robot_steps": count,
                    "real": real.tolist(),
                    "identified": simulated.tolist(),
                    "base": base.tolist(),
                }
            )
        return rows


def identify(
    dataset: Dataset,
    base: ScenarioPreset,
    *,
    holdout: float = 0.5,
    fit_runs: NDArray[np.int64] | None = None,
    trials: int = 300,
    replicates: int = 4,
    seed: int = 0,
    fixed: Mapping[str, float] | None = None,
    lighter_penalty: float = 1.0,
    on_trial: Callable[[int, float], None] | None = None,
) -> Identification:
    """Fit ``base``'s motion perturbations to the normal robots of real runs.

    Args:
        dataset: real runs (e.g. ``import-reference`` of the lab's runs).
        base: the preset whose loop settings simulate the runs (e.g. ``hardware``).
        holdout: fraction of each variant's runs not fitted, to report on (seeded by ``seed``).
        fit_runs: the run ids to fit instead; the others are held out (``holdout`` unused).
        trials: candidates Optuna tries.
        replicates: simulated copies of each fitted run's scene per candidate.
        seed: of the split, the sampler and the simulated copies.
        fixed: perturbations held at a value instead of fitted.
        lighter_penalty: weight of the mismatches where the simulation is lighter than the real
            runs (> 1 errs towards a noisier simulation, which a detector calibrated on it
            tolerates better than a cleaner one).
        on_trial: called with (trial number, best loss so far) after every candidate.

    Returns:
        The identified perturbations with the comparison on the held-out runs.

    Raises:
        InputError: no normal robot-step in the fitted runs, bad counts or holdout.
    """
    check_count("trials", trials)
    check_positive("lighter_penalty", lighter_penalty)
    fixed = dict(fixed or {})
    unknown = sorted(set(fixed) - set(SEARCH_SPACE))
    if unknown:
        raise InputError(f"fixed: unknown perturbation(s) {unknown}; known: {list(SEARCH_SPACE)}")
    if fit_runs is None:
        fit_runs, held_runs = split_runs(dataset, holdout, seed)
    else:
        fit_runs = np.sort(np.asarray(fit_runs, dtype=np.int64))
        held_runs = np.setdiff1d(dataset.runs.run_id.to_numpy(), fit_runs).astype(np.int64)
        unknown = np.setdiff1d(fit_runs, dataset.runs.run_id.to_numpy())
        if unknown.size:
            raise InputError(f"fit_runs: {unknown[:5].tolist()} are not runs of {dataset.path}")
    if fit_runs.size == 0:
        raise InputError("holdout: no run is left to fit; lower it")
    config = base.simulation_config()
    real_fit = one_step_residuals(
        dataset, dataclasses.replace(config, realism=Realism()), runs=fit_runs.tolist()
    )
    if len(real_fit) == 0:
        raise InputError(f"{dataset.path}: the fitted runs have no normal robot-step")

    def candidate(values: Mapping[str, float]) -> Realism:
        return dataclasses.replace(base.realism, **{**values, **fixed})

    def objective(trial: optuna.Trial) -> float:
        values = {
            name: trial.suggest_float(name, low, high, log=log)
            for name, (low, high, log) in SEARCH_SPACE.items()
            if name not in fixed
        }
        simulated = simulate_residuals(
            dataset, fit_runs, base, candidate(values), replicates=replicates, seed=seed
        )
        return _loss(real_fit, simulated, lighter_penalty)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        direction="minimize", sampler=optuna.samplers.TPESampler(seed=seed, multivariate=True)
    )
    callbacks = (
        []
        if on_trial is None
        else [lambda study, trial: on_trial(trial.number + 1, study.best_value)]
    )
    study.optimize(objective, n_trials=trials, callbacks=callbacks)
    realism = candidate(study.best_params)
    reported = held_runs if held_runs.size else fit_runs
    real = one_step_residuals(
        dataset, dataclasses.replace(config, realism=Realism()), runs=reported.tolist()
    )
    report_seed = seed + 1
    return Identification(
        realism=realism,
        loss=float(study.best_value),
        fit_runs=fit_runs,
        held_out_runs=held_runs,
        trials=trials,
        real=real,
        simulated=simulate_residuals(
            dataset, reported, base, realism, replicates=replicates, seed=report_seed
        ),
        untouched=simulate_residuals(
            dataset, reported, base, base.realism, replicates=replicates, seed=report_seed
        ),
    )
