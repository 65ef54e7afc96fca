"""Benchmark metrics: pure functions over episode records (numpy + pandas; no MuJoCo, no torch).

An *episode record* is one line of ``results/<run-id>/episodes.jsonl``, written by
``benchmarks/run.py``: one grasp attempt of one planner on one object, for one requested
topology (``None`` for unconditioned planners), scored by ``CoToGrasp-v1``. Every function
here takes either a sequence of such mappings or the normalised frame :func:`as_frame` makes
of them, and returns plain floats, ``pandas.Series`` or ``pandas.DataFrame``.

Conventions (the same in every function):

- **Rates are fractions in [0, 1]**; the report prints them as percentages like the paper.
  An undefined value (nothing to average) is ``nan``, never 0 and never an exception.
- **Attempts.** Every record is an attempt. A record whose ``status`` is not ``"ok"``
  (planner, object or simulator error) counts as a *failed* attempt for SR and TC; it is also
  counted apart (:func:`error_counts`).
- **Success** is ``is_success`` of an ``"ok"`` record. **Effective** (the paper's
  Effective_m, Sec. 4.2) is a success whose post-physics label equals the requested topology
  (``is_success and topology_match``, the harness's boolean: a tie between the requested and
  another template counts as the harness decided, not fractionally).
- **Topology sets.** Averages "over topologies" run over the requested topologies present in
  the records given (after the compatibility filter, if applied), not over the hand's whole
  library: a topology that was never attempted has no rate.
- **Entropies** are normalised Shannon entropies, ``-sum p ln p / ln M`` with M the hand's
  library size (``n_templates`` of the records; 21 Shadow, 20 Allegro), paper Sec. 4.2.
  ``"unknown"`` and ``"none"`` labels are counted apart (:func:`label_shares`) and excluded
  from the entropy, whose other classes are all kept (the reference code's ``[:-2]`` slicing
  drops m20 and m21 from the attempted-topology entropy; reference section 8.2; not here).
- Functions that mix hands refuse to (``ValueError``) where it would be meaningless
  (entropy with two library sizes, diversity with two joint counts); split by
  ``(planner, hand)`` first, as :func:`summarise` does.

Where the paper and the issue differ, both are available and clearly named:

- ``H_SR`` / ``H_TC`` (:func:`h_sr`, :func:`h_tc`) are the entropies of the *requested* and of
  the *effective* (post-physics label, ties weighted 1/n) topologies among successful grasps,
  as the reference code computes them (reference section 8.2) and the issue asks. The paper's
  formulas (Sec. 4.2) normalise the per-topology SR and TC instead: :func:`h_sr_paper`,
  :func:`h_tc_paper`. With equal attempts per topology ``h_sr == h_sr_paper``.
- ``TC`` (:func:`topology_compliance`) is our headline: the mean of Effective_m / Attempt_m
  (type-compliant successes per attempt, the paper's Sec. 4.2 formula); ``TC_paper``
  (:func:`tc_paper`) is the number the paper reports (17.18 %), as its reference code
  computes it: matched / successful per topology (a topology with no success counts 0;
  reference section 8.1), which ignores failed attempts.
- ``TC_core`` (:func:`tc_core`) is the relaxed compliance the paper asks for (Supp. Mat. I,
  "whether the intended core contacts were actually achieved"): a success that touches every
  zone of the requested template, extra zones allowed, per attempt; ``stage="pre"`` reads
  the planned grasp's zones.
- Intervals (``*_lo`` / ``*_hi`` columns of :func:`summarise`) are 95 %: Wilson for SR, a
  topology-stratified bootstrap for the TC family (:mod:`cotograsp_gym.intervals`).
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
import pandas as pd

from cotograsp_gym import intervals
from cotograsp_gym.errors import UnknownHandError, UnknownNameError, UnknownTopologyError
from cotograsp_gym.records import reader_defaults
from cotograsp_gym.taxonomy import FUNCTIONAL_GROUPS, get_topology

UNKNOWN = "unknown"  # label of a grasp matching no template well enough (cotograsp_gym.topology)
NONE = "none"  # label of a grasp touching fewer than 2 zones (cotograsp_gym.topology)
APART = (UNKNOWN, NONE)  # labels counted apart from the entropies


def library_size(hand_id: str) -> float:
    """The library size M of an installed hand (``HandSpec.library``), for records that lack
    ``n_templates``; NaN for a hand that is not installed. Imports :mod:`cotograsp_gym.hands.spec`
    (MuJoCo) only when called."""
    from cotograsp_gym.hands.spec import load_hand

    try:
        return len(load_hand(str(hand_id)).library)
    except UnknownHandError:
        return np.nan


TOP_K = 5  # paper Sec. 4.3: "Top-5 average" of the per-topology SR
CONVEXITY_LOW = 0.4  # paper Supp. Mat. I: non-convex objects, c = V_obj / V_hull < 0.4
CONVEXITY_HIGH = 0.9  # paper Supp. Mat. I: convex objects, c > 0.9
STD_DDOF = 1  # torch.std's default (unbiased), as the reference and DRO-Grasp compute diversity

CompatibilityScope = Literal["all", "planner"]
Stage = Literal["post", "pre"]
Records = pd.DataFrame | Iterable[Mapping[str, Any]]  # episode records or as_frame()'s frame

# column -> default for a record that lacks the key (the record schema's reader defaults)
_COLUMNS: dict[str, Any] = reader_defaults()


# --------------------------------------------------------------------------- records


def topology_sort_key(label: Any) -> tuple[int, float, str]:
    """Sort key: "m1" < "m2" < ... < "m21" < other strings < "unknown" < "none"."""
    text = str(label)
    match = re.fullmatch(r"[mM](\d+)", text)
    if match:
        return (0, float(match.group(1)), text)
    if text == UNKNOWN:
        return (2, 0.0, text)
    if text == NONE:
        return (3, 0.0, text)
    return (1, 0.0, text)


def _sorted_topologies(labels: Iterable[Any]) -> list[str]:
    return sorted({str(x) for x in labels}, key=topology_sort_key)


def _is_missing(value: Any) -> bool:
    if value is None or value is pd.NA or value is pd.NaT:
        return True
    return isinstance(value, (float, np.floating)) and math.isnan(value)


def _truthy(value: Any) -> bool:
    return False if _is_missing(value) else bool(value)


def _group_of(topology: Any) -> str | None:
    if _is_missing(topology):
        return None
    try:
        return get_topology(str(topology)).group
    except UnknownTopologyError:  # an id outside the taxonomy: no group
        return None


def as_frame(records: Records) -> pd.DataFrame:
    """Episode records as a normalised frame (a frame already normalised is returned as is).

    Missing keys get defaults (``status`` "ok", ``is_success`` False, labels "none",
    numbers NaN, ``n_templates`` from :func:`library_size`, ``group`` from the taxonomy,
    ``conditioned`` = a topology was requested). Added columns:

    - ``ok``: ``status == "ok"``;
    - ``success``: ``ok and is_success`` (a failed status is never a success);
    - ``effective``: ``success and topology_match`` (the paper's Effective_m);
    - ``match_pre``: ``topology_match_pre`` as 1.0 / 0.0, NaN where the record lacks it;
    - ``core``: ``success`` and every zone of the requested template in ``achieved_zones``;
    - ``core_pre``: every template zone in ``achieved_zones_pre`` (1.0 / 0.0; NaN if absent);
    - ``convexity``: ``object_convexity`` as float (NaN when null).

    Rows are sorted by ``episode_key`` (made up from the other keys where missing) and a key
    seen twice keeps its last record, so the result does not depend on line order: a resumed
    run gives the same frame as an uninterrupted one.
    """
    if isinstance(records, pd.DataFrame) and records.attrs.get("cotograsp_normalised"):
        return records
    rows = (
        [dict(r) for r in records.to_dict("records")]
        if isinstance(records, pd.DataFrame)
        else [dict(r) for r in records]
    )
    defaults = list(_COLUMNS.items())
    for i, row in enumerate(rows):
        for key, default in defaults:
            value = row.get(key)
            if value is None or (default is not None and _is_missing(value)):
                row[key] = default
        if _is_missing(row["episode_key"]):
            parts = (
                row["planner"],
                row["hand"],
                row["object"],
                row["requested_topology"],
                row["attempt"],
                row["seed"],
                i,
            )
            row["episode_key"] = "|".join(str(p) for p in parts)
        row["episode_key"] = str(row["episode_key"])
    frame = pd.DataFrame(
        rows, columns=list(dict.fromkeys([*_COLUMNS, *(k for r in rows for k in r)]))
    )
    if len(frame):
        frame = frame.drop_duplicates("episode_key", keep="last")
        frame = frame.sort_values("episode_key", kind="mergesort").reset_index(drop=True)
    for key in ("planner", "hand", "object", "status"):
        frame[key] = frame[key].astype(str) if len(frame) else frame[key].astype(object)
    frame["requested_topology"] = [
        None if _is_missing(x) else str(x) for x in frame["requested_topology"]
    ]
    frame["group"] = [
        g if not _is_missing(g) else _group_of(t)
        for g, t in zip(frame["group"], frame["requested_topology"])
    ]
    frame["conditioned"] = [
        (not _is_missing(t)) if _is_missing(c) else bool(c)
        for c, t in zip(frame["conditioned"], frame["requested_topology"])
    ]
    frame["n_templates"] = [
        library_size(h) if _is_missing(n) else int(n)
        for n, h in zip(frame["n_templates"], frame["hand"])
    ]
    frame["topology_label"] = [NONE if _is_missing(x) else str(x) for x in frame["topology_label"]]
    frame["topology_ties"] = [
        [] if _is_missing(x) or not isinstance(x, (list, tuple)) else [str(t) for t in x]
        for x in frame["topology_ties"]
    ]
    frame["ok"] = np.asarray([s == "ok" for s in frame["status"]], dtype=bool)
    frame["success"] = frame["ok"] & np.asarray(
        [_truthy(x) for x in frame["is_success"]], dtype=bool
    )
    frame["effective"] = frame["success"] & np.asarray(
        [_truthy(x) for x in frame["topology_match"]], dtype=bool
    )
    frame["match_pre"] = [
        np.nan if _is_missing(x) else float(bool(x)) for x in frame["topology_match_pre"]
    ]
    frame["core"] = frame["success"] & np.asarray(
        [_covers(z, h, t) for z, h, t in zip(frame["achieved_zones"], frame["hand"], frame["requested_topology"])],
        dtype=bool,
    )
    frame["core_pre"] = [
        float(_covers(z, h, t)) if isinstance(z, (list, tuple)) else np.nan
        for z, h, t in zip(frame["achieved_zones_pre"], frame["hand"], frame["requested_topology"])
    ]
    frame["convexity"] = pd.to_numeric(frame["object_convexity"], errors="coerce").astype(float)
    frame["planner_time_s"] = pd.to_numeric(frame["planner_time_s"], errors="coerce").astype(float)
    frame.attrs["cotograsp_normalised"] = True
    return frame


@functools.lru_cache(maxsize=None)
def _template_zones(hand: str, topology: str) -> frozenset[int] | None:
    """The requested template's zones on ``hand`` (None: unknown hand or topology)."""
    from cotograsp_gym.hands.spec import load_hand

    try:
        return frozenset(load_hand(hand).template_zones(topology))
    except (UnknownNameError, KeyError):
        return None


def _covers(zones: Any, hand: str, topology: Any) -> bool:
    """Whether ``zones`` touch every zone of the requested template (False without one)."""
    if _is_missing(topology) or not isinstance(zones, (list, tuple)):
        return False
    template = _template_zones(hand, str(topology))
    return bool(template) and template <= {int(z) for z in zones}


def _conditioned_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows that requested a topology (unconditioned planners' rows have none)."""
    return frame[frame["requested_topology"].notna()]


def _library_size(frame: pd.DataFrame, n_templates: int | None) -> float:
    if n_templates is not None:
        return float(n_templates)
    sizes = {int(n) for n in frame["n_templates"] if not _is_missing(n)}
    if len(sizes) > 1:
        raise ValueError(f"records mix library sizes {sorted(sizes)}: split by hand first")
    return float(sizes.pop()) if sizes else math.nan


def _rate(numerator: float, denominator: float) -> float:
    return float(numerator) / float(denominator) if denominator > 0 else math.nan


def _mean(values: Iterable[float]) -> float:
    arr = np.asarray([v for v in values if not _is_missing(v)], dtype=float)
    return float(arr.mean()) if arr.size else math.nan


# --------------------------------------------------------------------------- success rate


def success_rate(records: Records) -> float:
    """Overall SR: successes / attempts over every record given (status errors are failed
    attempts). NaN for no records."""
    frame = as_frame(records)
    return _rate(frame["success"].sum(), len(frame))


def sr_per_topology(records: Records) -> pd.Series:
    """SR per requested topology: successes / attempts of the records requesting it.

    Returns a Series indexed by topology id (m1..m21 order); empty for unconditioned records.
    """
    frame = _conditioned_rows(as_frame(records))
    if frame.empty:
        return pd.Series(dtype=float, name="SR")
    grouped = frame.groupby("requested_topology")["success"].agg(["sum", "count"])
    rates = grouped["sum"] / grouped["count"]
    return rates.reindex(_sorted_topologies(rates.index)).astype(float).rename("SR")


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
    return _mean(sr_per_topology(records))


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
    frame = _conditioned_rows(as_frame(records))
    if frame.empty:
        return pd.Series(dtype=float, name="TC")
    if stage == "post":
        column = frame["effective"].astype(float)
    elif stage == "pre":
        column = frame["match_pre"]
    else:
        raise ValueError(f"stage must be 'post' or 'pre', got {stage!r}")
    grouped = frame.assign(_hit=column).groupby("requested_topology")["_hit"]
    known = grouped.count()  # non-NaN values
    rates = grouped.sum(min_count=1).fillna(0.0) / grouped.size()
    rates[known == 0] = math.nan
    return rates.reindex(_sorted_topologies(rates.index)).astype(float).rename("TC")


def topology_compliance(records: Records, *, stage: Stage = "post") -> float:
    """TC (paper Sec. 4.2): mean over requested topologies of Effective_m / Attempt_m.

    See :func:`tc_per_topology` for the two stages. NaN for unconditioned records.
    """
    return _mean(tc_per_topology(records, stage=stage))


def tc_paper_per_topology(records: Records) -> pd.Series:
    """The paper's reported TC per topology, as its reference code computes it (reference
    section 8.1): matched / successful, where matched = successes whose post-physics label is
    the requested topology. A topology with no success is 0 (not NaN), as there."""
    frame = _conditioned_rows(as_frame(records))
    if frame.empty:
        return pd.Series(dtype=float, name="TC_paper")
    grouped = frame.groupby("requested_topology")[["success", "effective"]].sum()
    rates = (grouped["effective"] / grouped["success"].where(grouped["success"] > 0)).fillna(0.0)
    return rates.reindex(_sorted_topologies(rates.index)).astype(float).rename("TC_paper")


def tc_paper(records: Records) -> float:
    """The paper's reported TC (17.18 % for CoToGrasp on Shadow): mean over requested
    topologies of matched / successful (0 for a topology without success). It ignores failed
    attempts, so a planner that succeeds rarely but in type scores high."""
    return _mean(tc_paper_per_topology(records))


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
    total = values.sum()
    if not (total > 0) or _is_missing(n_classes) or n_classes < 2:
        return math.nan
    p = values[values > 0] / total
    return float(max(0.0, -(p * np.log(p)).sum() / math.log(n_classes)))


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
    to each, as the reference does (reference section 8.1). ``stage="pre"``: the pre-physics
    label of every ``"ok"`` record, successful or not (weight 1; the records carry no
    pre-physics ties). ``"unknown"`` and ``"none"`` are kept as their own entries (see
    :func:`label_shares`); entries are sorted m1..m21, then unknown, none. Works the same for
    conditioned and unconditioned planners.
    """
    frame = as_frame(records)
    weights: dict[str, float] = {}
    if stage == "post":
        for label, ties in zip(
            frame.loc[frame["success"], "topology_label"],
            frame.loc[frame["success"], "topology_ties"],
        ):
            tied = [label] if label in APART else list(dict.fromkeys([label, *ties]))
            for t in tied:
                weights[t] = weights.get(t, 0.0) + 1.0 / len(tied)
    elif stage == "pre":
        for label in frame.loc[frame["ok"], "topology_label_pre"]:
            if _is_missing(label):
                continue
            weights[str(label)] = weights.get(str(label), 0.0) + 1.0
    else:
        raise ValueError(f"stage must be 'post' or 'pre', got {stage!r}")
    return pd.Series(
        {k: weights[k] for k in _sorted_topologies(weights)}, dtype=float, name="weight"
    )


def label_shares(records: Records, *, stage: Stage = "post") -> dict[str, float]:
    """Shares of ``"unknown"`` and ``"none"`` among the grasps of
    :func:`effective_distribution` (denominator: all of them, unknown and none included).
    NaN when there is no such grasp."""
    dist = effective_distribution(records, stage=stage)
    total = dist.sum()
    return {label: _rate(dist.get(label, 0.0), total) for label in APART}


def h_sr(records: Records, *, n_templates: int | None = None) -> float:
    """H_SR: normalised entropy of the requested topologies among successful grasps, ln M
    denominator, M = the hand's library size (reference section 8.2's "Attempted Topology"
    entropy without its slicing bug). NaN for unconditioned records or no success."""
    frame = as_frame(records)
    return normalized_entropy(requested_distribution(frame), _library_size(frame, n_templates))


def h_tc(records: Records, *, stage: Stage = "post", n_templates: int | None = None) -> float:
    """H_TC: normalised entropy of the effective topologies (:func:`effective_distribution`,
    ties 1/n) with ``"unknown"`` and ``"none"`` excluded; ln M denominator.

    For an unconditioned planner this is the entropy of its natural topology distribution
    among stable grasps (paper Table 2). NaN when no grasp has a template label.
    """
    frame = as_frame(records)
    dist = effective_distribution(frame, stage=stage)
    dist = dist[[label not in APART for label in dist.index]]
    return normalized_entropy(dist, _library_size(frame, n_templates))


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


# --------------------------------------------------------------------------- diversity


def _angle_between(reference: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Geodesic angles (rad) between ``reference`` (3x3) and each of ``rotations`` (n x 3 x 3),
    by atan2(|sin|, cos) of the relative rotation (accurate at small angles, unlike arccos)."""
    relative = np.einsum("ji,njk->nik", reference, rotations)  # R_ref^T R_i
    cos = (np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0
    skew = (
        np.stack(
            [
                relative[:, 2, 1] - relative[:, 1, 2],
                relative[:, 0, 2] - relative[:, 2, 0],
                relative[:, 1, 0] - relative[:, 0, 1],
            ],
            axis=1,
        )
        / 2.0
    )
    return np.arctan2(np.linalg.norm(skew, axis=1), cos)


def chordal_mean_rotation(rotations: np.ndarray) -> np.ndarray:
    """The chordal L2 mean of rotations: the proper rotation nearest (Frobenius) to their
    arithmetic mean, by SVD with the determinant fixed to +1 (Hartley et al., IJCV 2013)."""
    rotations = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    if rotations.shape[0] == 0:
        raise ValueError("no rotations")
    u, _, vt = np.linalg.svd(rotations.mean(axis=0))
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


def rotation_spread_rad(rotations: np.ndarray, *, ddof: int = STD_DDOF) -> float:
    """Standard deviation of rotations on SO(3), in rad: ``sqrt(sum theta_i^2 / (n - ddof))``
    with theta_i the geodesic angle from rotation i to the chordal L2 mean rotation.

    This is the Riemannian analogue of a std about the mean (the mean of squared distances,
    not the spread of the distances: rotations at equal angles on both sides of the mean are
    spread, though their angles to the mean have std 0). For rotations about one axis by
    small angles it equals the ordinary std of those angles. Frame-invariant, unlike the std
    of Euler angles the reference intended (reference section 8.4). NaN for n <= ddof.
    """
    rotations = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    n = rotations.shape[0]
    if n <= ddof or n == 0:
        return math.nan
    angles = _angle_between(chordal_mean_rotation(rotations), rotations)
    return float(math.sqrt(float((angles**2).sum()) / (n - ddof)))


def _grasp_arrays(frame: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    needed = ("rotation", "translation_m", "joint_angles_rad")
    grasps = [g for g in frame["grasp"] if isinstance(g, Mapping) and all(k in g for k in needed)]
    if not grasps:
        return np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 0))
    rotations = np.asarray([g["rotation"] for g in grasps], dtype=float).reshape(-1, 3, 3)
    translations = np.asarray([g["translation_m"] for g in grasps], dtype=float).reshape(-1, 3)
    lengths = {len(g["joint_angles_rad"]) for g in grasps}
    if len(lengths) > 1:
        raise ValueError(f"grasps with {sorted(lengths)} joints: split by hand first")
    joints = np.asarray([g["joint_angles_rad"] for g in grasps], dtype=float).reshape(
        len(grasps), -1
    )
    return rotations, translations, joints


def diversity(records: Records, *, ddof: int = STD_DDOF) -> dict[str, float]:
    """Spatial diversity of the successful grasps (paper Table 2, Supp. Mat. G), pooled over
    objects and topologies:

    - ``t_m``: std over grasps of each translation axis (m), mean over the 3 axes;
    - ``R_rad``: :func:`rotation_spread_rad` of the palm rotations;
    - ``Q_rad``: std over grasps of each joint angle (rad), mean over the joints.

    Stds use ``ddof`` (default 1, as torch.std). NaN with fewer than ``ddof + 1`` grasps.
    Poses are the planner's grasps (object frame), as recorded.
    """
    frame = as_frame(records)
    rotations, translations, joints = _grasp_arrays(frame[frame["success"]])
    n = translations.shape[0]
    if n <= ddof or n == 0:
        return {"t_m": math.nan, "R_rad": math.nan, "Q_rad": math.nan}
    return {
        "t_m": float(translations.std(axis=0, ddof=ddof).mean()),
        "R_rad": rotation_spread_rad(rotations, ddof=ddof),
        "Q_rad": float(joints.std(axis=0, ddof=ddof).mean()) if joints.shape[1] else math.nan,
    }


# --------------------------------------------------------------------------- speed, errors


def speed_s(records: Records) -> float:
    """Mean planner seconds per grasp (``planner_time_s``; simulation excluded, paper Supp.
    Mat. G), over every record that reports one (failed grasps included). NaN if none."""
    return _mean(as_frame(records)["planner_time_s"])


def error_counts(records: Records) -> pd.Series:
    """Number of records per ``status`` (``"ok"`` included), sorted by status."""
    frame = as_frame(records)
    return frame.groupby("status").size().sort_index().rename("count")


def failure_reasons(records: Records) -> pd.Series:
    """Number of unsuccessful ``"ok"`` records per ``failure_reason`` ("?" when null)."""
    frame = as_frame(records)
    failed = frame[frame["ok"] & ~frame["success"]]
    reasons = failed["failure_reason"].map(lambda r: "?" if _is_missing(r) else str(r))
    return reasons.groupby(reasons).size().sort_index().rename("count")


# --------------------------------------------------------------------------- compatibility


def compatible_pairs(
    records: Records, *, scope: CompatibilityScope = "all"
) -> set[tuple[str, ...]]:
    """The compatible (object, requested topology) pairs: those with >= 1 success.

    ``scope="all"`` (default): a pair is compatible for a hand when any planner of the
    records succeeded on it at least once; keys are ``(hand, object, topology)``. Every
    planner is then judged on the same pairs, and a planner cannot raise its own SR by
    failing (fair comparison). ``scope="planner"``: each planner's own successes decide;
    keys are ``(planner, hand, object, topology)`` (the paper's per-method coverage of
    80.14 % vs 81.05 %, Supp. Mat. H, suggests this reading; so does the reference code's
    per-template SR, reference section 8.3). Only conditioned records take part.
    """
    frame = _conditioned_rows(as_frame(records))
    keys = _pair_keys(scope)
    hit = frame[frame["success"]]
    return {tuple(str(v) for v in row) for row in hit[keys].itertuples(index=False, name=None)}


def _pair_keys(scope: str) -> list[str]:
    if scope == "all":
        return ["hand", "object", "requested_topology"]
    if scope == "planner":
        return ["planner", "hand", "object", "requested_topology"]
    raise ValueError(f"scope must be 'all' or 'planner', got {scope!r}")


def apply_compatibility_filter(
    records: Records, *, scope: CompatibilityScope = "all"
) -> pd.DataFrame:
    """The records without the incompatible pairs (paper Supp. Mat. H): conditioned records
    whose (object, requested topology) pair had zero successes over all attempts (in
    ``scope``, see :func:`compatible_pairs`) are dropped. Unconditioned records are kept
    as they are (the filter is defined for requested topologies only)."""
    frame = as_frame(records)
    pairs = compatible_pairs(frame, scope=scope)
    keys = _pair_keys(scope)
    keep = [
        _is_missing(t) or tuple(str(v) for v in row) in pairs
        for t, row in zip(
            frame["requested_topology"], frame[keys].itertuples(index=False, name=None)
        )
    ]
    out = frame[np.asarray(keep, dtype=bool)].reset_index(drop=True) if len(frame) else frame
    out.attrs["cotograsp_normalised"] = True
    return out


# --------------------------------------------------------------------------- convexity


def convexity_analysis(
    records: Records, *, low: float = CONVEXITY_LOW, high: float = CONVEXITY_HIGH
) -> dict[str, float]:
    """SR and TC of non-convex (c < ``low``) vs convex (c > ``high``) objects (paper Supp. Mat.
    I, c = V_obj / V_hull; strict inequalities as there). Records with null convexity belong
    to neither class.

    Returns ``sr_low``, ``sr_high`` (successes / attempts of the class), ``tc_low``,
    ``tc_high`` (:func:`topology_compliance` of the class), ``sr_retained`` = sr_low /
    sr_high (NaN when sr_high is 0 or NaN), ``n_objects_low``, ``n_objects_high``,
    ``n_objects_known`` (objects with a convexity) and ``share_low`` (of the known objects).
    """
    frame = as_frame(records)
    convexity = frame["convexity"]
    low_rows = frame[convexity < low]
    high_rows = frame[convexity > high]
    sr_low, sr_high = success_rate(low_rows), success_rate(high_rows)
    n_known = frame.loc[convexity.notna(), "object"].nunique()
    n_low = low_rows["object"].nunique()
    return {
        "n_objects_known": float(n_known),
        "n_objects_low": float(n_low),
        "n_objects_high": float(high_rows["object"].nunique()),
        "share_low": _rate(n_low, n_known),
        "sr_low": sr_low,
        "sr_high": sr_high,
        "sr_retained": sr_low / sr_high if sr_high > 0 else math.nan,
        "tc_low": topology_compliance(low_rows),
        "tc_high": topology_compliance(high_rows),
    }


# --------------------------------------------------------------------------- summary


SUMMARY_COLUMNS = (
    "planner",
    "hand",
    "conditioned",
    "n_templates",
    "n_episodes",
    "n_ok",
    "n_errors",
    "n_success",
    "n_effective",
    "n_objects",
    "n_topologies",
    "SR",
    "SR_Power",
    "SR_Precision",
    "SR_Object-Specific",
    "SR_avg_topo",
    "SR_avg_obj",
    "SR_top5",
    "coverage",
    "H_SR",
    "H_SR_paper",
    "SR_lo",
    "SR_hi",
    "TC",
    "TC_lo",
    "TC_hi",
    "TC_pre",
    "TC_paper",
    "TC_paper_lo",
    "TC_paper_hi",
    "TC_core",
    "TC_core_lo",
    "TC_core_hi",
    "TC_core_pre",
    "H_TC",
    "H_TC_pre",
    "H_TC_paper",
    "share_unknown",
    "share_none",
    "div_t_m",
    "div_R_rad",
    "div_Q_rad",
    "speed_s",
)


def summarise_group(records: Records) -> dict[str, Any]:
    """Every main metric of one (planner, hand) group of records, as a flat dict (the values
    of :data:`SUMMARY_COLUMNS` except ``planner`` and ``hand``)."""
    frame = as_frame(records)
    groups = sr_per_group(frame)
    shares = label_shares(frame)
    div = diversity(frame)
    bounds = compliance_intervals(frame)
    sizes = {int(n) for n in frame["n_templates"] if not _is_missing(n)}
    return {
        "conditioned": bool(frame["conditioned"].all()) if len(frame) else False,
        "n_templates": max(sizes) if sizes else math.nan,
        "n_episodes": len(frame),
        "n_ok": int(frame["ok"].sum()),
        "n_errors": int((~frame["ok"]).sum()),
        "n_success": int(frame["success"].sum()),
        "n_effective": int(frame["effective"].sum()),
        "n_objects": int(frame["object"].nunique()),
        "n_topologies": int(_conditioned_rows(frame)["requested_topology"].nunique()),
        "SR": success_rate(frame),
        "SR_Power": groups["Power"],
        "SR_Precision": groups["Precision"],
        "SR_Object-Specific": groups["Object-Specific"],
        "SR_avg_topo": avg_topology_sr(frame),
        "SR_avg_obj": avg_object_sr(frame),
        "SR_top5": top_k_topology_sr(frame),
        "coverage": coverage(frame),
        "H_SR": h_sr(frame),
        "H_SR_paper": h_sr_paper(frame),
        "TC": topology_compliance(frame),
        "TC_pre": topology_compliance(frame, stage="pre"),
        "TC_paper": tc_paper(frame),
        "TC_core": tc_core(frame),
        "TC_core_pre": tc_core(frame, stage="pre"),
        **{f"{name}_{end}": value for name, pair in bounds.items() for end, value in zip(("lo", "hi"), pair)},
        "H_TC": h_tc(frame),
        "H_TC_pre": h_tc(frame, stage="pre"),
        "H_TC_paper": h_tc_paper(frame),
        "share_unknown": shares[UNKNOWN],
        "share_none": shares[NONE],
        "div_t_m": div["t_m"],
        "div_R_rad": div["R_rad"],
        "div_Q_rad": div["Q_rad"],
        "speed_s": speed_s(frame),
    }


def summarise(records: Records, *, compatibility: CompatibilityScope | None = None) -> pd.DataFrame:
    """One row per (planner, hand), sorted, with the columns of :data:`SUMMARY_COLUMNS`.

    Args:
        records: episode records or a frame of them.
        compatibility: None (default) for all records; ``"all"`` or ``"planner"`` to apply
            :func:`apply_compatibility_filter` with that scope first (on the whole record set,
            so that ``"all"`` sees every planner).
    """
    frame = as_frame(records)
    if compatibility is not None:
        frame = apply_compatibility_filter(frame, scope=compatibility)
    rows = []
    for (planner, hand), group in frame.groupby(["planner", "hand"], sort=True):
        group = group.copy()
        group.attrs["cotograsp_normalised"] = True
        rows.append({"planner": planner, "hand": hand, **summarise_group(group)})
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))
