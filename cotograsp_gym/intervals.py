"""95 % intervals of the benchmark's rates (numpy only).

- A plain proportion (SR over attempts) gets the Wilson score interval.
- A mean over topologies of per-topology rates (TC per attempt, TC as the paper defines it,
  TC_core) gets a percentile bootstrap stratified by requested topology: each resample
  redraws, within every topology, as many records as it has (with replacement), and
  recomputes the statistic. Records of one object are not independent, so these intervals
  are, if anything, narrow; they are reported next to the point values, never instead.

The bootstrap uses its own seeded generator, so a report rebuilds to the same digits.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

LEVEL = 0.95  # the interval level the issue asks for
WILSON_Z = 1.959963984540054  # standard normal quantile of 0.975
BOOTSTRAP_RESAMPLES = 2000  # ours: percentile ends stable to ~0.2 points at 100-record strata
BOOTSTRAP_SEED = 0  # ours: fixed, so a report is deterministic


def wilson_interval(successes: int, trials: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval of a proportion; (nan, nan) for no trials."""
    if trials <= 0:
        return (math.nan, math.nan)
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))


def stratified_bootstrap_interval(
    strata: Sequence[NDArray[np.float64]],
    rate: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    level: float = LEVEL,
) -> tuple[float, float]:
    """Percentile interval of the mean over strata of ``rate``.

    Args:
        strata: one (n_s, F) array per stratum (topology): F per-record columns (e.g.
            success, effective).
        rate: maps resampled records (B, n_s, F) to the stratum's rate (B,).
        resamples: B.
        seed: generator seed.
        level: interval level.

    Returns:
        (low, high); (nan, nan) with no strata.
    """
    strata = [np.asarray(s, dtype=np.float64) for s in strata if len(s)]
    if not strata:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    total = np.zeros(resamples)
    for records in strata:
        draw = rng.integers(0, len(records), size=(resamples, len(records)))
        total += rate(records[draw])
    means = total / len(strata)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return (float(low), float(high))


def hit_rate(resampled: NDArray[np.float64]) -> NDArray[np.float64]:
    """(B,) share of hits of (B, n, 1) resampled 0/1 records (TC per attempt, TC_core)."""
    return resampled[..., 0].mean(axis=-1)


def matched_per_success(resampled: NDArray[np.float64]) -> NDArray[np.float64]:
    """(B,) matched / successful of (B, n, 2) resampled [success, matched] records, 0 where
    a resample has no success (the paper's TC per topology, docs/sources.md#ref-tc)."""
    successes = resampled[..., 0].sum(axis=-1)
    matched = resampled[..., 1].sum(axis=-1)
    return np.where(successes > 0, matched / np.maximum(successes, 1.0), 0.0)


def bootstrap_stratum_sums(
    strata: Sequence[NDArray[np.float64]],
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> NDArray[np.float64]:
    """Per-stratum column sums of resampled records, for statistics that are functions of
    such sums (entropies of label counts, ratios, means over strata).

    Each resample redraws, within every stratum, as many records as it has (with
    replacement; a multinomial count per record), so stratum sizes are fixed.

    Args:
        strata: S arrays (n_s, F) of per-record columns (e.g. success, effective, label
            weights); a stratum may be empty (its sums are 0).
        resamples: B.
        seed: generator seed (the same seed and strata give the same sums).

    Returns:
        (B, S, F) sums.
    """
    strata = [np.asarray(s, dtype=np.float64) for s in strata]
    width = max((s.shape[1] for s in strata if s.ndim == 2), default=0)
    out = np.zeros((resamples, len(strata), width))
    rng = np.random.default_rng(seed)
    for index, records in enumerate(strata):
        if len(records) == 0:
            continue
        counts = rng.multinomial(len(records), np.full(len(records), 1.0 / len(records)), size=resamples)
        out[:, index, :] = counts @ records
    return out


def percentile_interval(draws: NDArray[np.float64], level: float = LEVEL) -> tuple[float, float]:
    """(low, high) percentile interval of bootstrap draws (B,), NaN draws left out;
    (nan, nan) if none is finite."""
    draws = np.asarray(draws, dtype=np.float64)
    draws = draws[np.isfinite(draws)]
    if draws.size == 0:
        return (math.nan, math.nan)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(draws, [tail, 1.0 - tail])
    return (float(low), float(high))
