"""The run-level (cluster) percentile bootstrap behind every interval of the metrics.

Runs are drawn with replacement as whole clusters; a resample is a (C,) vector of how often each
of C runs was drawn, and each estimate is a weighted sum over runs, so B resamples are one matrix
product per chunk of resamples rather than a Python loop per resample.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

__all__ = ["auroc_bootstrap", "ratio_bootstrap"]

#: Bootstrap resamples are processed in chunks of about this many array elements.
CHUNK_ELEMENTS = 1 << 21


def _resample_weights(
    rng: np.random.Generator, clusters: int, resamples: int, width: int
) -> Iterator[NDArray[np.float64]]:
    """(B', C) float64 chunks: how often each of C clusters is drawn in each resample; chunks
    are sized so that B' × ``width`` stays near :data:`CHUNK_ELEMENTS`."""
    chunk = max(1, CHUNK_ELEMENTS // max(width, clusters, 1))
    for start in range(0, resamples, chunk):
        size = min(chunk, resamples - start)
        draws = rng.integers(0, clusters, size=(size, clusters))
        draws += np.arange(size)[:, None] * clusters
        counts = np.bincount(draws.ravel(), minlength=size * clusters)
        yield counts.reshape(size, clusters).astype(np.float64)


def _percentiles(
    samples: NDArray[np.float64], level: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Linear-interpolated (1 ∓ level)/2 quantiles of (B, K) samples per column, NaNs left
    out (as :func:`numpy.nanquantile`, with NaN for an all-NaN column and no warning)."""
    ordered = np.sort(samples, axis=0)  # NaN sorts last
    finite = (~np.isnan(samples)).sum(axis=0)
    bounds = []
    for quantile in ((1 - level) / 2, (1 + level) / 2):
        position = (finite - 1) * quantile
        below = np.floor(position).astype(np.int64)
        above = np.minimum(below + 1, finite - 1)
        lower = np.take_along_axis(ordered, np.maximum(below, 0)[None], axis=0)[0]
        upper = np.take_along_axis(ordered, np.maximum(above, 0)[None], axis=0)[0]
        bound = lower + (position - below) * (upper - lower)
        bounds.append(np.where(finite > 0, bound, np.nan))
    return bounds[0], bounds[1]


def _ratio(numerator: NDArray[np.float64], denominator: NDArray[np.float64]) -> NDArray:
    """numerator / denominator, NaN where the denominator is 0 (without a warning)."""
    return np.divide(
        numerator, denominator, out=np.full(np.shape(numerator), np.nan), where=denominator > 0
    )


def _cluster_sums(values: NDArray[np.float64], cluster: NDArray[np.int64]) -> NDArray[np.float64]:
    """(C, K) float64 sums of (M, K) values over each of the C distinct clusters (M,)."""
    _, compact, sizes = np.unique(cluster, return_inverse=True, return_counts=True)
    order = np.argsort(compact.reshape(-1), kind="stable")
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    return np.add.reduceat(values[order], starts, axis=0)


def ratio_bootstrap(
    successes: NDArray[np.float64],
    trials: NDArray[np.float64],
    cluster: NDArray[np.int64],
    rng: np.random.Generator,
    resamples: int,
    level: float,
) -> tuple[NDArray[np.float64], ...]:
    """Ratios of column sums, sum(successes) / sum(trials), with percentile intervals from
    resampling the clusters that hold any trial (NaN where a resample has no trial).

    Args:
        successes, trials: (M, K) float64 counts of M items in K columns.
        cluster: (M,) int64, the run of each item.
        rng: the source of the resamples.
        resamples: number of resamples B.
        level: coverage of the intervals.

    Returns:
        Value, low, high, count and total, each (K,) float64; NaN where a column has no trial.
    """
    holds = trials.any(axis=1)
    count, total = successes.sum(axis=0), trials.sum(axis=0)
    columns = successes.shape[1]
    if not holds.any():
        nothing = np.full(columns, np.nan)
        return nothing, nothing, nothing, count, total
    per_success = _cluster_sums(successes[holds], cluster[holds])
    per_trial = _cluster_sums(trials[holds], cluster[holds])
    ratios = np.concatenate(
        [
            _ratio(weights @ per_success, weights @ per_trial)
            for weights in _resample_weights(rng, len(per_trial), resamples, columns)
        ]
    )
    low, high = _percentiles(ratios, level)
    return _ratio(count, total), low, high, count, total


def auroc_bootstrap(
    value_positive: NDArray[np.float64],
    run_positive: NDArray[np.int64],
    value_negative: NDArray[np.float64],
    run_negative: NDArray[np.int64],
    rng: np.random.Generator,
    resamples: int,
    level: float,
) -> tuple[float, float, float]:
    """Mann–Whitney AUROC of P positives against Q negatives, lower value = more anomalous,
    with a percentile interval from resampling runs.

    With w the weight of each run in a resample, AUROC = Σ_ij w_i w_j k_ij / (Σ_i w_i Σ_j w_j)
    over positives i and negatives j, k_ij = 1 if x_i < x_j, ½ if equal. A negative's credit
    Σ_i w_i k_ij is read off the cumulative positive weight below its value, so a resample costs
    two sparse products over the robots rather than a pass over all P·Q pairs.

    Args:
        value_positive, value_negative: (P,), (Q,) float64, no NaN.
        run_positive, run_negative: (P,), (Q,) int64 runs, numbered 0 to C - 1 with each used.
        rng, resamples, level: as for :func:`ratio_bootstrap`.

    Returns:
        The AUROC and its interval.
    """
    runs = int(max(run_positive.max(), run_negative.max())) + 1
    positives, negatives = len(value_positive), len(value_negative)
    levels, rank = np.unique(value_positive, return_inverse=True)
    # (runs, U) positives per run and distinct positive statistic.
    positive_mass = sparse.csr_array(
        (np.ones(positives), (run_positive, rank.reshape(-1))), shape=(runs, len(levels))
    )
    # (U + 1, runs): negative j earns ½ (C[below_j] + C[up_to_j]) from the cumulative positive
    # weight C[k] of the k lowest positive statistics.
    below = np.searchsorted(levels, value_negative, side="left")
    up_to = np.searchsorted(levels, value_negative, side="right")
    share = sparse.csr_array(
        (
            np.full(2 * negatives, 0.5),
            (np.concatenate([below, up_to]), np.concatenate([run_negative, run_negative])),
        ),
        shape=(len(levels) + 1, runs),
    )
    per_run_positive = np.bincount(run_positive, minlength=runs).astype(np.float64)
    per_run_negative = np.bincount(run_negative, minlength=runs).astype(np.float64)

    def auroc(weights: NDArray[np.float64]) -> NDArray[np.float64]:
        mass = weights @ positive_mass
        cumulative = np.concatenate([np.zeros((len(weights), 1)), np.cumsum(mass, axis=1)], 1)
        wins = (weights * (cumulative @ share)).sum(axis=1)
        return _ratio(wins, (weights @ per_run_positive) * (weights @ per_run_negative))

    width = max(len(levels) + 1, runs)
    samples = np.concatenate(
        [auroc(weights) for weights in _resample_weights(rng, runs, resamples, width)]
    )
    low, high = _percentiles(samples[:, None], level)
    return float(auroc(np.ones((1, runs)))[0]), float(low[0]), float(high[0])
