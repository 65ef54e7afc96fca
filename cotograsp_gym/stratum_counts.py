"""Rates and entropies as functions of per-stratum counts: one definition for the report and
for its bootstrap.

The SR family, the TC family and the entropies of the effective topologies depend on the
records only through sums of a few per-record columns within strata (requested topology x
convexity class). :class:`StratumCounts` holds those columns, stratum by stratum; each
function here maps sums of shape (B, S, F) (B draws, S strata, F = :data:`N_COLUMNS`) to one
value per draw, or (B, T) per requested topology. :mod:`cotograsp_gym.rates` evaluates them
at the records themselves (B = 1, :meth:`StratumCounts.sums`) and the reproduction report's
bootstrap (``cotograsp_gym.benchmarks.reproduction.bootstrap_stats``) over resampled sums,
so a metric and its interval cannot drift apart.

Columns of a record (F = 5 + 2 L, L = :data:`LABELS`):

- ``attempt`` (1), ``success``, ``effective`` (success with the requested label),
  ``match_pre`` (pre-physics label = requested; 0 where unknown) and ``match_pre_known``;
- the post-physics label weights of a successful grasp: 1/n to each of its n tied labels
  (the label and ``topology_ties``; ``unknown`` and ``none`` alone get 1), as the paper's
  code counts ties (docs/sources.md#ref-tc);
- the pre-physics label weights of an ``ok`` record: 1 to its pre-physics label.

Numpy + pandas only; no MuJoCo, no torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from cotograsp_gym.record_frame import APART, _is_missing, _library_size, topology_sort_key
from cotograsp_gym.taxonomy import topology_ids

NO_TOPOLOGY = "-"  # the stratum key of unconditioned records (no requested topology)
CLASSES = ("low", "mid", "high", "unknown")  # convexity classes (paper Supp. Mat. I thresholds)
CONVEXITY_LOW = 0.4  # paper Supp. Mat. I: non-convex objects, c = V_obj / V_hull < 0.4
CONVEXITY_HIGH = 0.9  # paper Supp. Mat. I: convex objects, c > 0.9
TEMPLATE_LABELS = tuple(topology_ids())  # the 21 topologies, m1..m21
LABELS = (*TEMPLATE_LABELS, *APART)  # every label a record can carry
ATTEMPT, SUCCESS, EFFECTIVE, MATCH_PRE, MATCH_PRE_KNOWN = range(5)
BASE = ("attempt", "success", "effective", "match_pre", "match_pre_known")
POST = len(BASE)  # first post-physics label weight column
PRE = POST + len(LABELS)  # first pre-physics label weight column
N_COLUMNS = PRE + len(LABELS)

Sums = NDArray[np.float64]  # (B, S, F) per-stratum sums of B draws


def convexity_class(convexity: float, low: float = CONVEXITY_LOW, high: float = CONVEXITY_HIGH) -> str:
    """The class of an object's convexity: "low" (c < low), "high" (c > high), "mid", or
    "unknown" (NaN), strict inequalities as in paper Supp. Mat. I."""
    if not np.isfinite(convexity):
        return "unknown"
    if convexity < low:
        return "low"
    if convexity > high:
        return "high"
    return "mid"


@dataclass
class StratumCounts:
    """Per-record columns of a set of records, split into strata.

    Attributes:
        strata: S arrays (n_s, F) of the records' columns (see the module docstring).
        topology: (S,) requested topology of each stratum (:data:`NO_TOPOLOGY` if none).
        klass: (S,) convexity class of each stratum (:data:`CLASSES`).
        library_size: the hand's library size M (the entropies' ln M); NaN without records.
        library_error: why the library size is undefined (records of hands with different
            library sizes), raised by the entropies; None when it is defined.
    """

    strata: list[NDArray[np.float64]]
    topology: list[str]
    klass: list[str]
    library_size: float
    library_error: str | None = None

    @classmethod
    def from_frame(cls, frame: pd.DataFrame) -> StratumCounts:
        """The counts of a frame of :func:`cotograsp_gym.record_frame.as_frame`."""
        columns = _record_columns(frame)
        requested = frame["requested_topology"]
        topology = np.where(requested.notna().to_numpy(), requested.astype(str).to_numpy(), NO_TOPOLOGY)
        klass = _convexity_classes(frame["convexity"].to_numpy(dtype=float))
        keys = sorted({(str(t), str(k)) for t, k in zip(topology, klass)},
                      key=lambda key: (topology_sort_key(key[0]), CLASSES.index(key[1])))
        strata = [columns[(topology == t) & (klass == k)] for t, k in keys]
        size, error = math.nan, None
        if len(frame):
            try:
                size = _library_size(frame, None)
            except ValueError as mixed:
                error = str(mixed)
        return cls(strata=strata, topology=[k[0] for k in keys], klass=[k[1] for k in keys],
                   library_size=size, library_error=error)

    def sums(self) -> Sums:
        """(1, S, F): the sums of the records themselves."""
        if not self.strata:
            return np.zeros((1, 0, N_COLUMNS))
        return np.stack([s.sum(axis=0) for s in self.strata])[None]

    @property
    def topologies(self) -> list[str]:
        """The requested topologies of the conditioned strata, m1..m21 order (T of them)."""
        return [t for t in dict.fromkeys(self.topology) if t != NO_TOPOLOGY]

    def per_topology(self, sums: Sums) -> NDArray[np.float64]:
        """(B, T, F) sums per requested topology (conditioned strata only)."""
        topologies = self.topologies
        mapping = np.zeros((len(self.topology), len(topologies)))
        for s, topology in enumerate(self.topology):
            if topology != NO_TOPOLOGY:
                mapping[s, topologies.index(topology)] = 1.0
        return np.einsum("bsf,st->btf", sums, mapping)

    def of_class(self, sums: Sums, klass: str) -> NDArray[np.float64]:
        """(B, F) sums of the strata of one convexity class."""
        mask = np.asarray([k == klass for k in self.klass], dtype=float)
        return np.einsum("bsf,s->bf", sums, mask)

    def entropy_size(self, n_templates: float | None = None) -> float:
        """M of the entropies' ln M: ``n_templates`` if given, else the records' library size.

        Raises:
            ValueError: the records mix hands with different library sizes.
        """
        if n_templates is not None:
            return float(n_templates)
        if self.library_error is not None:
            raise ValueError(self.library_error)
        return self.library_size


def _convexity_classes(convexity: NDArray[np.float64]) -> NDArray[np.str_]:
    """(N,) :func:`convexity_class` of each convexity."""
    return np.select([~np.isfinite(convexity), convexity < CONVEXITY_LOW, convexity > CONVEXITY_HIGH],
                     ["unknown", "low", "high"], "mid")


def _record_columns(frame: pd.DataFrame) -> NDArray[np.float64]:
    """(N, F) columns of the records of ``frame`` (see the module docstring)."""
    index = {label: i for i, label in enumerate(LABELS)}
    rows = np.zeros((len(frame), N_COLUMNS))
    if not len(frame):
        return rows
    rows[:, ATTEMPT] = 1.0
    success = frame["success"].to_numpy(dtype=bool)
    rows[:, SUCCESS] = success
    rows[:, EFFECTIVE] = frame["effective"].to_numpy(dtype=float)
    match_pre = pd.to_numeric(frame["match_pre"], errors="coerce").to_numpy(dtype=float)
    known = ~np.isnan(match_pre)
    rows[:, MATCH_PRE] = np.where(known, match_pre, 0.0)
    rows[:, MATCH_PRE_KNOWN] = known
    labels, ties = frame["topology_label"].to_numpy(), frame["topology_ties"].to_numpy()
    for r in np.flatnonzero(success):
        label = labels[r]
        tied = [label] if label in APART or not ties[r] else list(dict.fromkeys([label, *ties[r]]))
        for name in tied:
            if name in index:
                rows[r, POST + index[name]] += 1.0 / len(tied)
    pre = frame["topology_label_pre"].map(lambda label: -1 if _is_missing(label) else index.get(str(label), -1))
    pre = np.where(frame["ok"].to_numpy(dtype=bool), pre.to_numpy(dtype=int), -1)
    given = np.flatnonzero(pre >= 0)
    rows[given, PRE + pre[given]] = 1.0
    return rows


# --------------------------------------------------------------------------- arithmetic


def ratio(numerator: NDArray[np.float64], denominator: NDArray[np.float64]) -> NDArray[np.float64]:
    """numerator / denominator elementwise, NaN where the denominator is not positive."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denominator > 0, numerator / np.where(denominator > 0, denominator, 1.0), math.nan)


def nanmean(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean over the last axis of the finite values; NaN where there is none."""
    finite = np.isfinite(values)
    count = finite.sum(axis=-1)
    total = np.where(finite, values, 0.0).sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), math.nan)


def normalised_entropy(weights: NDArray[np.float64], n_classes: float) -> NDArray[np.float64]:
    """``-sum p ln p / ln n_classes`` over the last axis of non-negative ``weights`` (paper
    Sec. 4.2); NaN where the total is 0, and everywhere when ``n_classes`` < 2 or NaN."""
    total = weights.sum(axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(weights > 0, weights / np.where(total > 0, total, 1.0), 0.0)
        terms = np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)
    if not np.isfinite(n_classes) or n_classes < 2:
        return np.full(weights.shape[:-1], math.nan)
    h = np.maximum(0.0, -terms.sum(axis=-1) / math.log(n_classes))
    return np.where(total[..., 0] > 0, h, math.nan)


# --------------------------------------------------------------------------- per topology


def sr_per_topology(counts: StratumCounts, sums: Sums) -> NDArray[np.float64]:
    """(B, T) successes / attempts per requested topology."""
    per = counts.per_topology(sums)
    return ratio(per[..., SUCCESS], per[..., ATTEMPT])


def tc_per_topology(counts: StratumCounts, sums: Sums, stage: str = "post") -> NDArray[np.float64]:
    """(B, T) TC_m = Effective_m / Attempt_m (paper Sec. 4.2); at the ``"pre"`` stage the
    pre-physics matches over the attempts, NaN for a topology none of whose records has one."""
    per = counts.per_topology(sums)
    if stage == "post":
        return ratio(per[..., EFFECTIVE], per[..., ATTEMPT])
    if stage == "pre":
        return np.where(per[..., MATCH_PRE_KNOWN] > 0, ratio(per[..., MATCH_PRE], per[..., ATTEMPT]), math.nan)
    raise ValueError(f"stage must be 'post' or 'pre', got {stage!r}")


def tc_paper_per_topology(counts: StratumCounts, sums: Sums) -> NDArray[np.float64]:
    """(B, T) matched / successful per topology, 0 for a topology without success (the
    paper's code, docs/sources.md#ref-tc)."""
    per = counts.per_topology(sums)
    return np.where(per[..., SUCCESS] > 0, ratio(per[..., EFFECTIVE], per[..., SUCCESS]), 0.0)


# --------------------------------------------------------------------------- statistics


def success_rate(counts: StratumCounts, sums: Sums) -> NDArray[np.float64]:
    """(B,) successes / attempts over every record."""
    total = sums.sum(axis=1)
    return ratio(total[:, SUCCESS], total[:, ATTEMPT])


def label_weights(sums: Sums, stage: str = "post") -> NDArray[np.float64]:
    """(B, L) label weights over :data:`LABELS` (post: successful grasps, ties 1/n; pre:
    ``ok`` records' pre-physics labels)."""
    if stage not in ("post", "pre"):
        raise ValueError(f"stage must be 'post' or 'pre', got {stage!r}")
    start = POST if stage == "post" else PRE
    return sums.sum(axis=1)[:, start : start + len(LABELS)]


def h_tc(counts: StratumCounts, sums: Sums, stage: str = "post", n_templates: float | None = None
         ) -> NDArray[np.float64]:
    """(B,) normalised entropy of the template labels (``unknown`` and ``none`` left out),
    ln M denominator."""
    weights = label_weights(sums, stage)[:, : len(TEMPLATE_LABELS)]
    return normalised_entropy(weights, counts.entropy_size(n_templates))


def power_share(counts: StratumCounts, sums: Sums) -> NDArray[np.float64]:
    """(B,) share of the Power group among the template labels of the successful grasps."""
    from cotograsp_gym.taxonomy import get_topology

    weights = label_weights(sums)[:, : len(TEMPLATE_LABELS)]
    power = np.asarray([get_topology(label).group == "Power" for label in TEMPLATE_LABELS], dtype=float)
    return ratio(weights @ power, weights.sum(axis=-1))


def class_success_rate(counts: StratumCounts, sums: Sums, klass: str) -> NDArray[np.float64]:
    """(B,) SR of the records of one convexity class."""
    total = counts.of_class(sums, klass)
    return ratio(total[:, SUCCESS], total[:, ATTEMPT])


def sr_retained(counts: StratumCounts, sums: Sums) -> NDArray[np.float64]:
    """(B,) SR(c < 0.4) / SR(c > 0.9) (paper Supp. Mat. I), NaN where SR(c > 0.9) is 0."""
    low, high = class_success_rate(counts, sums, "low"), class_success_rate(counts, sums, "high")
    return np.where(high > 0, ratio(low, high), math.nan)


def _over_topologies(rates):
    return lambda counts, sums: nanmean(rates(counts, sums))


STATISTICS = {  # name -> function of (counts, (B, S, F) sums) -> (B,)
    "SR": success_rate,
    "SR_avg_topo": _over_topologies(sr_per_topology),
    "TC": _over_topologies(tc_per_topology),
    "TC_paper": _over_topologies(tc_paper_per_topology),
    "TC_pre": _over_topologies(lambda counts, sums: tc_per_topology(counts, sums, "pre")),
    "H_TC": h_tc,
    "H_TC_pre": lambda counts, sums: h_tc(counts, sums, "pre"),
    "power_share": power_share,
    "sr_low": lambda counts, sums: class_success_rate(counts, sums, "low"),
    "sr_high": lambda counts, sums: class_success_rate(counts, sums, "high"),
    "sr_retained": sr_retained,
}
