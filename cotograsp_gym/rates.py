"""Success rates (SR per topology, group and object, Top-K, coverage), topology compliance
(TC, TC_paper, TC_core and their intervals) and the normalised entropies of the requested and
effective topologies (H_SR, H_TC and the paper's forms).

Pure functions over episode records (numpy + pandas; no MuJoCo, no torch), with the
conventions of :mod:`cotograsp_gym.metrics`, which re-exports every name here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
import pandas as pd

from cotograsp_gym import intervals
from cotograsp_gym import stratum_counts as counting
from cotograsp_gym.stratum_counts import StratumCounts
from cotograsp_gym.record_frame import (
    APART,
    Records,
    Stage,
    _conditioned_rows,
    _is_missing,
    _library_size,
    _mean,
    _rate,
    _sorted_topologies,
    as_frame,
)
from cotograsp_gym.taxonomy import FUNCTIONAL_GROUPS

TOP_K = 5  # paper Sec. 4.3: "Top-5 average" of the per-topology SR


# --------------------------------------------------------------------------- success rate


def counts_of(records: Records) -> StratumCounts:
    """The per-stratum counts every rate, compliance and entropy of the effective topologies
    here is computed from (:mod:`cotograsp_gym.stratum_counts`: one definition, shared with
    the reproduction report's bootstrap)."""
    return StratumCounts.from_frame(as_frame(records))


def _at_records(function, records: Records, *args) -> float:
    """A :mod:`~cotograsp_gym.stratum_counts` statistic at the records themselves."""
    counts = counts_of(records)
    return float(function(counts, counts.sums(), *args)[0])


def _per_topology_series(function, records: Records, name: str, *args) -> pd.Series:
    """A per-topology rate of :mod:`~cotograsp_gym.stratum_counts` as a Series indexed by
    requested topology (m1..m21 order; empty for unconditioned records)."""
    counts = counts_of(records)
    values = function(counts, counts.sums(), *args)[0] if counts.topologies else []
    return pd.Series(values, index=pd.Index(counts.topologies, dtype=object), dtype=float, name=name)


def success_rate(records: Records) -> float:
    """Overall SR: successes / attempts over every record given (status errors are failed
    attempts). NaN for no records."""
    return _at_records(counting.success_rate, records)


def sr_per_topology(records: Records) -> pd.Series:
    """SR per requested topology: successes / attempts of the records requesting it.

    Returns a Series indexed by topology id (m1..m21 order); empty for unconditioned records.
    """
    return _per_topology_series(counting.sr_per_topology, records, "SR")


def sr_per_group(
    records: Records, *, average: Literal["topology", "pooled"] = "topology"
) -> pd.Series:
    """SR per functional group (Power, Precision, Object-Specific; paper Table 3).

    ``average="topology"`` (default): mean of the per-topology SR of the group's topologies,
    the same macro average as "Avg. Topo." (the paper does not say which; with the
    compatibility filter topologies keep equal weight). ``"pooled"``: the group's successes /
    attempts. A group with no attempted topology is NaN. The group of a record is its
    ``group`` field (else the taxonomy's group of the requested topology).
    """
    frame = _conditioned_rows(as_frame(records))
    out = {}
    for group in FUNCTIONAL_GROUPS:
        rows = frame[frame["group"] == group]
        if average == "pooled":
            out[group] = _rate(rows["success"].sum(), len(rows))
        elif average == "topology":
            out[group] = _mean(sr_per_topology(rows)) if len(rows) else math.nan
        else:
            raise ValueError(f"average must be 'topology' or 'pooled', got {average!r}")
    return pd.Series(out, dtype=float, name="SR")


def avg_topology_sr(records: Records) -> float:
    """ "Avg. Topo." (paper Table 3): mean over requested topologies of their SR."""
    return _at_records(counting.STATISTICS["SR_avg_topo"], records)


def sr_per_object(records: Records) -> pd.Series:
    """SR per object: successes / attempts over all its records (all topologies)."""
    frame = as_frame(records)
    if frame.empty:
        return pd.Series(dtype=float, name="SR")
    grouped = frame.groupby("object")["success"].agg(["sum", "count"])
    return (grouped["sum"] / grouped["count"]).astype(float).sort_index().rename("SR")


def avg_object_sr(records: Records) -> float:
    """ "Avg. Obj." (paper Table 3): mean over objects of the per-object SR."""
    return _mean(sr_per_object(records))


def top_k_topology_sr(records: Records, k: int = TOP_K) -> float:
    """Top-k topology SR (paper Sec. 4.3, k = 5): mean SR of the k topologies with the highest
    SR (of all of them when fewer than k were attempted; NaN when none)."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    rates = np.sort(sr_per_topology(records).to_numpy(dtype=float))[::-1]
    return float(rates[:k].mean()) if rates.size else math.nan


def coverage(records: Records) -> float:
    """Coverage (paper Supp. Mat. H): share of objects with >= 1 success, per requested
    topology, averaged over topologies (objects: those attempted with that topology).

    For unconditioned records (no requested topology) it is the share of objects with >= 1
    success. NaN for no records.
    """
    frame = as_frame(records)
    if frame.empty:
        return math.nan
    keyed = frame.assign(_topology=frame["requested_topology"].fillna("<none>"))
    per_pair = keyed.groupby(["_topology", "object"])["success"].any()
    return _mean(per_pair.groupby(level="_topology").mean())


# --------------------------------------------------------------------------- compliance


def tc_per_topology(records: Records, *, stage: Stage = "post") -> pd.Series:
    """TC_m = Effective_m / Attempt_m per requested topology (paper Sec. 4.2).

    ``stage="post"``: Effective_m counts successes whose post-physics label is the requested
    topology (``is_success and topology_match``). ``stage="pre"``: it counts records whose
    pre-physics label is the requested topology (``topology_match_pre``, whatever the
    simulation says; paper Supp. Mat. I "w/o Eval. Isaac"). Attempts are all the records
    requesting m, errors included. A topology whose records all lack ``topology_match_pre``
    is NaN at the pre stage.
    """
    if stage not in ("post", "pre"):
        raise ValueError(f"stage must be 'post' or 'pre', got {stage!r}")
    return _per_topology_series(counting.tc_per_topology, records, "TC", stage)


def topology_compliance(records: Records, *, stage: Stage = "post") -> float:
    """TC (paper Sec. 4.2): mean over requested topologies of Effective_m / Attempt_m.

    See :func:`tc_per_topology` for the two stages. NaN for unconditioned records.
    """
    if stage not in ("post", "pre"):
        raise ValueError(f"stage must be 'post' or 'pre', got {stage!r}")
    return _at_records(counting.STATISTICS["TC" if stage == "post" else "TC_pre"], records)


def tc_paper_per_topology(records: Records) -> pd.Series:
    """The paper's reported TC per topology, as its authors' code computes it
    (docs/sources.md#ref-tc): matched / successful, where matched = successes whose post-physics label is
    the requested topology. A topology with no success is 0 (not NaN), as there."""
    return _per_topology_series(counting.tc_paper_per_topology, records, "TC_paper")


def tc_paper(records: Records) -> float:
    """The paper's reported TC (17.18 % for CoToGrasp on Shadow): mean over requested
    topologies of matched / successful (0 for a topology without success). It ignores failed
    attempts, so a planner that succeeds rarely but in type scores high."""
    return _at_records(counting.STATISTICS["TC_paper"], records)


def tc_core_per_topology(records: Records, *, stage: Stage = "post") -> pd.Series:
    """TC_core per requested topology: share of attempts whose grasp touches every zone of
    the template (extra zones allowed); ``post`` also needs the grasp to succeed and reads
    the held zones, ``pre`` reads the planned grasp's zones (paper Supp. Mat. I)."""
    frame = _conditioned_rows(as_frame(records))
    if frame.empty:
        return pd.Series(dtype=float, name="TC_core")
    if stage not in ("post", "pre"):
        raise ValueError(f"stage must be 'post' or 'pre', got {stage!r}")
    column = frame["core"].astype(float) if stage == "post" else frame["core_pre"]
    grouped = frame.assign(_hit=column).groupby("requested_topology")["_hit"]
    rates = grouped.sum(min_count=1).fillna(0.0) / grouped.size()
    rates[grouped.count() == 0] = math.nan
    return rates.reindex(_sorted_topologies(rates.index)).astype(float).rename("TC_core")


def tc_core(records: Records, *, stage: Stage = "post") -> float:
    """TC_core: mean over requested topologies of :func:`tc_core_per_topology`."""
    return _mean(tc_core_per_topology(records, stage=stage))


def compliance_intervals(records: Records) -> dict[str, tuple[float, float]]:
    """95 % intervals of SR (Wilson) and of TC, TC_paper, TC_core (bootstrap stratified by
    requested topology; :mod:`cotograsp_gym.intervals`). TC-family intervals are NaN for
    unconditioned records."""
    frame = as_frame(records)
    result = {"SR": intervals.wilson_interval(int(frame["success"].sum()), len(frame))}
    conditioned = _conditioned_rows(frame)
    by_topology = [group for _, group in conditioned.groupby("requested_topology", sort=True)]
    columns = {
        "TC": (["effective"], intervals.hit_rate),
        "TC_paper": (["success", "effective"], intervals.matched_per_success),
        "TC_core": (["core"], intervals.hit_rate),
    }
    for name, (fields, rate) in columns.items():
        strata = [group[fields].to_numpy(dtype=float) for group in by_topology]
        result[name] = intervals.stratified_bootstrap_interval(strata, rate)
    return result


# --------------------------------------------------------------------------- entropies


def normalized_entropy(
    counts: Mapping[Any, float] | Sequence[float] | pd.Series, n_classes: float
) -> float:
    """Normalised Shannon entropy ``-sum p ln p / ln n_classes`` (paper Sec. 4.2).

    ``counts`` are non-negative weights per class (zeros are allowed and ignored; classes
    that never occur need not be listed). 1.0 for a uniform spread over ``n_classes``
    classes, 0.0 for a single class. NaN when the total is 0 or ``n_classes < 2``.
    """
    values = np.asarray(
        list(counts.values()) if isinstance(counts, Mapping) else counts, dtype=float
    )
    if np.any(values < 0):
        raise ValueError("counts must be non-negative")
    if _is_missing(n_classes):
        return math.nan
    return float(counting.normalised_entropy(values[None], float(n_classes))[0])


def requested_distribution(records: Records) -> pd.Series:
    """The paper's "attempted topologies" among successful grasps: count of successes per
    requested topology (paper Fig. type_freq, red bars). Empty for unconditioned records."""
    frame = _conditioned_rows(as_frame(records))
    frame = frame[frame["success"]]
    counts = frame.groupby("requested_topology").size().astype(float)
    return counts.reindex(_sorted_topologies(counts.index)).rename("count")


def effective_distribution(records: Records, *, stage: Stage = "post") -> pd.Series:
    """Weights of the labels the grasps received (paper Fig. type_freq, blue bars).

    ``stage="post"``: the post-physics label of every successful grasp ("stable grasps"),
    a grasp tied between n templates (``topology_label`` plus ``topology_ties``) giving 1/n
    to each, as the authors' code does (docs/sources.md#ref-tc). ``stage="pre"``: the pre-physics
    label of every ``"ok"`` record, successful or not (weight 1; the records carry no
    pre-physics ties). ``"unknown"`` and ``"none"`` are kept as their own entries (see
    :func:`label_shares`); entries are sorted m1..m21, then unknown, none. Works the same for
    conditioned and unconditioned planners.
    """
    counts = counts_of(records)
    weights = counting.label_weights(counts.sums(), stage)[0]
    present = {label: float(w) for label, w in zip(counting.LABELS, weights) if w > 0}
    return pd.Series({k: present[k] for k in _sorted_topologies(present)}, dtype=float, name="weight")


def label_shares(records: Records, *, stage: Stage = "post") -> dict[str, float]:
    """Shares of ``"unknown"`` and ``"none"`` among the grasps of
    :func:`effective_distribution` (denominator: all of them, unknown and none included).
    NaN when there is no such grasp."""
    dist = effective_distribution(records, stage=stage)
    total = dist.sum()
    return {label: _rate(dist.get(label, 0.0), total) for label in APART}


def h_sr(records: Records, *, n_templates: int | None = None) -> float:
    """H_SR: normalised entropy of the requested topologies among successful grasps, ln M
    denominator, M = the hand's library size (docs/sources.md#ref-entropy's "Attempted Topology"
    entropy without its slicing bug). NaN for unconditioned records or no success."""
    frame = as_frame(records)
    return normalized_entropy(requested_distribution(frame), _library_size(frame, n_templates))


def h_tc(records: Records, *, stage: Stage = "post", n_templates: int | None = None) -> float:
    """H_TC: normalised entropy of the effective topologies (:func:`effective_distribution`,
    ties 1/n) with ``"unknown"`` and ``"none"`` excluded; ln M denominator.

    For an unconditioned planner this is the entropy of its natural topology distribution
    among stable grasps (paper Table 2). NaN when no grasp has a template label.
    """
    if stage not in ("post", "pre"):
        raise ValueError(f"stage must be 'post' or 'pre', got {stage!r}")
    return _at_records(counting.h_tc, records, stage, n_templates)


def power_share(records: Records) -> float:
    """Share of the Power group among the template labels of the successful grasps (ties
    1/n; ``unknown`` and ``none`` left out, as in :func:`h_tc`); paper Table 2's collapse of
    unconditioned planners to power grasps. NaN when no grasp has a template label."""
    return _at_records(counting.power_share, records)


def h_sr_paper(records: Records, *, n_templates: int | None = None) -> float:
    """The paper's H_SR formula (Sec. 4.2): entropy of f_m = SR_m / sum_j SR_j over the
    requested topologies. Equals :func:`h_sr` when every topology had as many attempts."""
    frame = as_frame(records)
    return normalized_entropy(sr_per_topology(frame).dropna(), _library_size(frame, n_templates))


def h_tc_paper(records: Records, *, n_templates: int | None = None) -> float:
    """The paper's H_TC formula (Sec. 4.2): entropy of f_m = TC_m / sum_j TC_j over the
    requested topologies (post-physics TC). Unlike :func:`h_tc`, a grasp labelled with another
    topology than requested adds nothing. NaN for unconditioned records."""
    frame = as_frame(records)
    return normalized_entropy(tc_per_topology(frame).dropna(), _library_size(frame, n_templates))
