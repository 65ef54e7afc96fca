"""Benchmark metrics: pure functions over episode records (numpy + pandas; no MuJoCo, no torch).

An *episode record* is one line of ``results/<run-id>/episodes.jsonl.gz`` (or of an older
run's plain ``episodes.jsonl``; :mod:`cotograsp_gym.record_files`), written by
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
  from the entropy, whose other classes are all kept (the authors' code's ``[:-2]`` slicing
  drops m20 and m21 from the attempted-topology entropy; docs/sources.md#ref-entropy; not here).
- Functions that mix hands refuse to (``ValueError``) where it would be meaningless
  (entropy with two library sizes, diversity with two joint counts); split by
  ``(planner, hand)`` first, as :func:`summarise` does.

Where the paper and the issue differ, both are available and clearly named:

- ``H_SR`` / ``H_TC`` (:func:`h_sr`, :func:`h_tc`) are the entropies of the *requested* and of
  the *effective* (post-physics label, ties weighted 1/n) topologies among successful grasps,
  as the authors' code computes them (docs/sources.md#ref-entropy) and the issue asks. The paper's
  formulas (Sec. 4.2) normalise the per-topology SR and TC instead: :func:`h_sr_paper`,
  :func:`h_tc_paper`. With equal attempts per topology ``h_sr == h_sr_paper``.
- ``TC`` (:func:`topology_compliance`) is our headline: the mean of Effective_m / Attempt_m
  (type-compliant successes per attempt, the paper's Sec. 4.2 formula); ``TC_paper``
  (:func:`tc_paper`) is the number the paper reports (17.18 %), as its authors' code
  computes it: matched / successful per topology (a topology with no success counts 0;
  docs/sources.md#ref-tc), which ignores failed attempts.
- ``TC_core`` (:func:`tc_core`) is the relaxed compliance the paper asks for (Supp. Mat. I,
  "whether the intended core contacts were actually achieved"): a success that touches every
  zone of the requested template, extra zones allowed, per attempt; ``stage="pre"`` reads
  the planned grasp's zones.
- Intervals (``*_lo`` / ``*_hi`` columns of :func:`summarise`) are 95 %: Wilson for SR, a
  topology-stratified bootstrap for the TC family (:mod:`cotograsp_gym.intervals`).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from typing import Any, Literal

import numpy as np
import pandas as pd

from cotograsp_gym.stratum_counts import CONVEXITY_HIGH, CONVEXITY_LOW  # noqa: F401  (paper Supp. Mat. I)
from cotograsp_gym.rates import (  # noqa: F401  (re-exported: metrics is where they are imported from)
    TOP_K,
    avg_object_sr,
    avg_topology_sr,
    compliance_intervals,
    counts_of,
    coverage,
    effective_distribution,
    h_sr,
    h_sr_paper,
    h_tc,
    h_tc_paper,
    label_shares,
    normalized_entropy,
    power_share,
    requested_distribution,
    sr_per_group,
    sr_per_object,
    sr_per_topology,
    success_rate,
    tc_core,
    tc_core_per_topology,
    tc_paper,
    tc_paper_per_topology,
    tc_per_topology,
    top_k_topology_sr,
    topology_compliance,
)
from cotograsp_gym.record_frame import (  # noqa: F401  (re-exported: metrics is where they are imported from)
    APART,
    NONE,
    UNKNOWN,
    Records,
    Stage,
    _conditioned_rows,
    _is_missing,
    _mean,
    _rate,
    as_frame,
    library_size,
    topology_sort_key,
)

STD_DDOF = 1  # torch.std's default (unbiased), as the authors' code and DRO-Grasp compute diversity

CompatibilityScope = Literal["all", "planner"]


# --------------------------------------------------------------------------- diversity


def _angle_between(base: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Geodesic angles (rad) between ``base`` (3x3) and each of ``rotations`` (n x 3 x 3),
    by atan2(|sin|, cos) of the relative rotation (accurate at small angles, unlike arccos)."""
    relative = np.einsum("ji,njk->nik", base, rotations)  # R_base^T R_i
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
    of Euler angles the authors' code intended (docs/sources.md#ref-diversity). NaN for n <= ddof.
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
    records: Records, *, scope: CompatibilityScope = "all", judged_by: Collection[str] | None = None
) -> set[tuple[str, ...]]:
    """The compatible (object, requested topology) pairs: those with >= 1 success.

    ``scope="all"`` (default): a pair is compatible for a hand when any planner of the
    records succeeded on it at least once; keys are ``(hand, object, topology)``. Every
    planner is then judged on the same pairs, and a planner cannot raise its own SR by
    failing (fair comparison). ``scope="planner"``: each planner's own successes decide;
    keys are ``(planner, hand, object, topology)`` (the paper's per-method coverage of
    80.14 % vs 81.05 %, Supp. Mat. H, suggests this reading; so does the authors' code's
    per-template SR, docs/sources.md#ref-sr). Only conditioned records take part.

    ``judged_by`` (scope ``all`` only): only these planners' successes decide (e.g. the
    planners of the methods a paper table compares, so that running one more planner does not
    move the others' numbers); None: every planner's.
    """
    frame = _conditioned_rows(as_frame(records))
    if judged_by is not None:
        if scope != "all":
            raise ValueError(f"judged_by needs scope 'all', got scope {scope!r}")
        frame = frame[frame["planner"].isin(list(judged_by))]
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
    records: Records, *, scope: CompatibilityScope = "all", judged_by: Collection[str] | None = None
) -> pd.DataFrame:
    """The records without the incompatible pairs (paper Supp. Mat. H): conditioned records
    whose (object, requested topology) pair had zero successes over all attempts (in
    ``scope``, by the planners ``judged_by``, see :func:`compatible_pairs`) are dropped, for
    every planner. Unconditioned records are kept as they are (the filter is defined for
    requested topologies only)."""
    frame = as_frame(records)
    pairs = compatible_pairs(frame, scope=scope, judged_by=judged_by)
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
    "n_requested",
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
        # records that requested a topology: TC and H_SR are over these, SR and H_TC over all
        # (a group of outside grasps may mix requested and unrequested ones)
        "n_requested": int(frame["requested_topology"].notna().sum()),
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
