"""Bootstrap draws of the report's statistics, for intervals of differences between planners
(:mod:`cotograsp_gym.benchmarks.reproduction.claims`,
:mod:`cotograsp_gym.benchmarks.reproduction.compare_paper`).

The statistics are not defined here: each is a function of per-stratum counts in
:mod:`cotograsp_gym.stratum_counts` (:data:`STATISTICS`), the same function through which
:mod:`cotograsp_gym.metrics` computes the metric at the records (:data:`METRICS` names it).
A :class:`Sample` holds one (planner, hand) group's counts, split into strata by requested
topology and convexity class; :meth:`Sample.draws` gives a statistic at the records and over
``B`` resamples (records redrawn with replacement within each stratum,
:func:`cotograsp_gym.intervals.bootstrap_stratum_sums`):

- ``SR``, ``SR_avg_topo``, ``TC`` (per attempt), ``TC_paper`` (matched / successful),
  ``TC_pre``, ``H_TC``, ``H_TC_pre``;
- ``power_share``: share of the Power group among the post-physics labels of the successful
  grasps (ties 1/n; ``unknown`` and ``none`` left out, as in H_TC);
- ``sr_low``, ``sr_high``, ``sr_retained``: SR of objects with c < 0.4, c > 0.9 and their
  ratio (:func:`~cotograsp_gym.metrics.convexity_analysis`).

Numpy + pandas only; deterministic for a given seed.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from cotograsp_gym import intervals, metrics
from cotograsp_gym.stratum_counts import STATISTICS, StratumCounts

# The metric of cotograsp_gym.metrics each statistic is at the records themselves.
METRICS: dict[str, Callable[[pd.DataFrame], float]] = {
    "SR": metrics.success_rate,
    "SR_avg_topo": metrics.avg_topology_sr,
    "TC": metrics.topology_compliance,
    "TC_paper": metrics.tc_paper,
    "TC_pre": lambda frame: metrics.topology_compliance(frame, stage="pre"),
    "H_TC": metrics.h_tc,
    "H_TC_pre": lambda frame: metrics.h_tc(frame, stage="pre"),
    "power_share": metrics.power_share,
    "sr_low": lambda frame: metrics.convexity_analysis(frame)["sr_low"],
    "sr_high": lambda frame: metrics.convexity_analysis(frame)["sr_high"],
    "sr_retained": lambda frame: metrics.convexity_analysis(frame)["sr_retained"],
}


def seed_for(name: str) -> int:
    """A deterministic per-sample seed (different planners get independent resamples)."""
    return (intervals.BOOTSTRAP_SEED + zlib.crc32(name.encode("utf-8"))) % (2**32)


@dataclass
class Sample:
    """Records of one (planner, hand) group as stratified counts.

    Attributes:
        name: the group's name (seeds its resamples).
        counts: the records' per-stratum columns (:class:`~cotograsp_gym.stratum_counts.StratumCounts`).
        conditioned: whether the records requested topologies.
    """

    name: str
    counts: StratumCounts
    conditioned: bool

    @classmethod
    def from_frame(cls, name: str, records) -> Sample:
        """The sample of records (a frame of :func:`cotograsp_gym.metrics.as_frame` or records)."""
        frame = metrics.as_frame(records)
        return cls(
            name=name,
            counts=StratumCounts.from_frame(frame),
            conditioned=bool(len(frame)) and bool(frame["requested_topology"].notna().any()),
        )

    def sums(self, resamples: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(1, S, F) sums of the records themselves and (B, S, F) resampled sums."""
        draws = intervals.bootstrap_stratum_sums(self.counts.strata, resamples=resamples, seed=seed_for(self.name))
        return self.counts.sums(), draws

    def statistic(self, name: str, sums: NDArray[np.float64]) -> NDArray[np.float64]:
        """Statistic ``name`` (:data:`STATISTICS`) of (B, S, F) sums -> (B,)."""
        return STATISTICS[name](self.counts, sums)

    def draws(self, name: str, resamples: int = intervals.BOOTSTRAP_RESAMPLES) -> tuple[float, NDArray[np.float64]]:
        """(value at the records, (B,) resampled values) of statistic ``name``."""
        if not self.counts.strata:
            return math.nan, np.full(resamples, math.nan)
        point, draws = self.sums(resamples)
        return float(self.statistic(name, point)[0]), self.statistic(name, draws)


__all__ = ["METRICS", "STATISTICS", "Sample", "seed_for"]
