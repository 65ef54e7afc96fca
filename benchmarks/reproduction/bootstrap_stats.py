"""The report's statistics as functions of resampled per-stratum sums, for bootstrap
intervals of differences between planners (:mod:`cotograsp_gym.benchmarks.reproduction.claims`,
:mod:`cotograsp_gym.benchmarks.reproduction.compare_paper`).

A :class:`Sample` holds one (planner, hand) group of records as per-record columns (attempt,
success, effective, pre-physics match, post- and pre-physics label weights), split into
strata by requested topology and convexity class. :meth:`Sample.draws` gives a statistic
at the records themselves and over ``B`` resamples (records redrawn with replacement within
each stratum, :func:`cotograsp_gym.intervals.bootstrap_stratum_sums`). The statistics equal
those of :mod:`cotograsp_gym.metrics` on the same records (tested):

- ``SR`` (:func:`~cotograsp_gym.metrics.success_rate`), ``SR_avg_topo``, ``TC`` (per
  attempt), ``TC_paper`` (matched / successful), ``TC_pre``, ``H_TC``, ``H_TC_pre``;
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
from cotograsp_gym.errors import UnknownTopologyError
from cotograsp_gym.record_frame import _library_size
from cotograsp_gym.taxonomy import get_topology, topology_ids

NO_TOPOLOGY = "-"  # the stratum of unconditioned records
CLASSES = ("low", "mid", "high", "unknown")  # convexity classes (metrics.CONVEXITY_LOW / HIGH)
BASE = ("attempt", "success", "effective", "match_pre", "match_pre_known")


def _class_of(convexity: float) -> str:
    if not np.isfinite(convexity):
        return "unknown"
    if convexity < metrics.CONVEXITY_LOW:
        return "low"
    if convexity > metrics.CONVEXITY_HIGH:
        return "high"
    return "mid"


def _group(label: str) -> str | None:
    try:
        return get_topology(label).group
    except UnknownTopologyError:
        return None


def seed_for(name: str) -> int:
    """A deterministic per-sample seed (different planners get independent resamples)."""
    return (intervals.BOOTSTRAP_SEED + zlib.crc32(name.encode("utf-8"))) % (2**32)


@dataclass
class Sample:
    """Records of one (planner, hand) group as stratified per-record columns.

    Attributes:
        name: the group's name (seeds its resamples).
        strata: S arrays (n_s, F) of columns ``BASE + post label weights + pre label weights``.
        topology: (S,) requested topology of each stratum (``NO_TOPOLOGY`` if none).
        klass: (S,) convexity class of each stratum.
        labels: the L template labels of the weight columns.
        n_templates: library size M (the entropies' ln M).
        conditioned: whether the records requested topologies.
    """

    name: str
    strata: list[NDArray[np.float64]]
    topology: list[str]
    klass: list[str]
    labels: tuple[str, ...]
    n_templates: float
    conditioned: bool

    @classmethod
    def from_frame(cls, name: str, records) -> Sample:
        """The sample of records (a frame of :func:`cotograsp_gym.metrics.as_frame` or records)."""
        frame = metrics.as_frame(records)
        labels = tuple(topology_ids())
        index = {t: i for i, t in enumerate(labels)}
        n_labels = len(labels)
        rows = np.zeros((len(frame), len(BASE) + 2 * n_labels))
        keys: list[tuple[str, str]] = []
        for r, row in enumerate(frame.itertuples(index=False)):
            match_pre = row.match_pre
            rows[r, 0] = 1.0
            rows[r, 1] = float(row.success)
            rows[r, 2] = float(row.effective)
            rows[r, 3] = 0.0 if metrics._is_missing(match_pre) else float(match_pre)
            rows[r, 4] = 0.0 if metrics._is_missing(match_pre) else 1.0
            if row.success and row.topology_label not in metrics.APART:
                tied = list(dict.fromkeys([row.topology_label, *row.topology_ties]))
                for label in tied:
                    if label in index:
                        rows[r, len(BASE) + index[label]] += 1.0 / len(tied)
            pre = row.topology_label_pre
            if row.ok and not metrics._is_missing(pre) and str(pre) in index:
                rows[r, len(BASE) + n_labels + index[str(pre)]] = 1.0
            topology = NO_TOPOLOGY if metrics._is_missing(row.requested_topology) else str(row.requested_topology)
            keys.append((topology, _class_of(float(row.convexity))))
        order = sorted(set(keys), key=lambda k: (metrics.topology_sort_key(k[0]), CLASSES.index(k[1])))
        strata = [rows[[i for i, k in enumerate(keys) if k == key]] for key in order]
        return cls(
            name=name,
            strata=strata,
            topology=[k[0] for k in order],
            klass=[k[1] for k in order],
            labels=labels,
            n_templates=_library_size(frame, None) if len(frame) else math.nan,
            conditioned=bool(len(frame)) and bool(frame["requested_topology"].notna().any()),
        )

    # ---------------------------------------------------------------- statistics

    def sums(self, resamples: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(1, S, F) sums of the records themselves and (B, S, F) resampled sums."""
        point = np.stack([s.sum(axis=0) for s in self.strata])[None] if self.strata else np.zeros((1, 0, 0))
        draws = intervals.bootstrap_stratum_sums(self.strata, resamples=resamples, seed=seed_for(self.name))
        return point, draws

    def _by_topology(self, sums: NDArray[np.float64]) -> NDArray[np.float64]:
        """(B, T, F) sums per requested topology (conditioned strata only)."""
        topologies = [t for t in dict.fromkeys(self.topology) if t != NO_TOPOLOGY]
        mapping = np.zeros((len(self.topology), len(topologies)))
        for s, topology in enumerate(self.topology):
            if topology != NO_TOPOLOGY:
                mapping[s, topologies.index(topology)] = 1.0
        return np.einsum("bsf,st->btf", sums, mapping)

    def _entropy(self, weights: NDArray[np.float64]) -> NDArray[np.float64]:
        total = weights.sum(axis=-1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            p = np.where(weights > 0, weights / np.where(total > 0, total, 1.0), 0.0)
            terms = np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)
        if not np.isfinite(self.n_templates) or self.n_templates < 2:
            return np.full(weights.shape[0], math.nan)
        h = np.maximum(0.0, -terms.sum(axis=-1) / math.log(self.n_templates))
        return np.where(total[..., 0] > 0, h, math.nan)

    def statistic(self, name: str, sums: NDArray[np.float64]) -> NDArray[np.float64]:
        """Statistic ``name`` (see the module docstring) of (B, S, F) sums -> (B,)."""
        return STATISTICS[name](self, sums)

    def draws(self, name: str, resamples: int = intervals.BOOTSTRAP_RESAMPLES) -> tuple[float, NDArray[np.float64]]:
        """(value at the records, (B,) resampled values) of statistic ``name``."""
        point, draws = self.sums(resamples)
        if not self.strata:
            return math.nan, np.full(resamples, math.nan)
        return float(self.statistic(name, point)[0]), self.statistic(name, draws)


def _ratio(numerator: NDArray[np.float64], denominator: NDArray[np.float64]) -> NDArray[np.float64]:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denominator > 0, numerator / np.where(denominator > 0, denominator, 1.0), math.nan)


def _nanmean(values: NDArray[np.float64]) -> NDArray[np.float64]:
    finite = np.isfinite(values)
    count = finite.sum(axis=-1)
    total = np.where(finite, values, 0.0).sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), math.nan)


def _sr(sample: Sample, sums):
    total = sums.sum(axis=1)
    return _ratio(total[:, 1], total[:, 0])


def _sr_avg_topo(sample: Sample, sums):
    per = sample._by_topology(sums)
    if per.shape[1] == 0:
        return np.full(sums.shape[0], math.nan)
    return _nanmean(_ratio(per[..., 1], per[..., 0]))


def _tc(sample: Sample, sums):
    per = sample._by_topology(sums)
    if per.shape[1] == 0:
        return np.full(sums.shape[0], math.nan)
    return _nanmean(_ratio(per[..., 2], per[..., 0]))


def _tc_paper(sample: Sample, sums):
    per = sample._by_topology(sums)
    if per.shape[1] == 0:
        return np.full(sums.shape[0], math.nan)
    rate = np.where(per[..., 1] > 0, _ratio(per[..., 2], per[..., 1]), 0.0)
    return rate.mean(axis=-1)


def _tc_pre(sample: Sample, sums):
    per = sample._by_topology(sums)
    if per.shape[1] == 0:
        return np.full(sums.shape[0], math.nan)
    rate = np.where(per[..., 4] > 0, _ratio(per[..., 3], per[..., 0]), math.nan)
    return _nanmean(rate)


def _weights(sample: Sample, sums, stage: str):
    n = len(sample.labels)
    start = len(BASE) + (0 if stage == "post" else n)
    return sums.sum(axis=1)[:, start : start + n]


def _h_tc(sample: Sample, sums):
    return sample._entropy(_weights(sample, sums, "post"))


def _h_tc_pre(sample: Sample, sums):
    return sample._entropy(_weights(sample, sums, "pre"))


def _power_share(sample: Sample, sums):
    weights = _weights(sample, sums, "post")
    power = np.asarray([_group(label) == "Power" for label in sample.labels], dtype=float)
    return _ratio(weights @ power, weights.sum(axis=-1))


def _class_sr(sample: Sample, sums, klass: str):
    mask = np.asarray([k == klass for k in sample.klass], dtype=float)
    total = np.einsum("bsf,s->bf", sums, mask)
    return _ratio(total[:, 1], total[:, 0])


def _sr_retained(sample: Sample, sums):
    low, high = _class_sr(sample, sums, "low"), _class_sr(sample, sums, "high")
    return np.where(high > 0, _ratio(low, high), math.nan)


STATISTICS: dict[str, Callable[[Sample, NDArray[np.float64]], NDArray[np.float64]]] = {
    "SR": _sr,
    "SR_avg_topo": _sr_avg_topo,
    "TC": _tc,
    "TC_paper": _tc_paper,
    "TC_pre": _tc_pre,
    "H_TC": _h_tc,
    "H_TC_pre": _h_tc_pre,
    "power_share": _power_share,
    "sr_low": lambda sample, sums: _class_sr(sample, sums, "low"),
    "sr_high": lambda sample, sums: _class_sr(sample, sums, "high"),
    "sr_retained": _sr_retained,
}


def metric_value(name: str, frame: pd.DataFrame) -> float:
    """The same statistic by :mod:`cotograsp_gym.metrics` (the reference the tests check
    :class:`Sample` against)."""
    if name in ("sr_low", "sr_high", "sr_retained"):
        return metrics.convexity_analysis(frame)[name]
    if name == "power_share":
        dist = metrics.effective_distribution(frame)
        dist = dist[[label not in metrics.APART for label in dist.index]]
        total = float(dist.sum())
        return float(sum(w for label, w in dist.items() if _group(label) == "Power") / total) if total > 0 else math.nan
    functions = {
        "SR": metrics.success_rate,
        "SR_avg_topo": metrics.avg_topology_sr,
        "TC": metrics.topology_compliance,
        "TC_paper": metrics.tc_paper,
        "TC_pre": lambda f: metrics.topology_compliance(f, stage="pre"),
        "H_TC": metrics.h_tc,
        "H_TC_pre": lambda f: metrics.h_tc(f, stage="pre"),
    }
    return float(functions[name](frame))
