"""The report's tables as frames (:func:`build_tables`): the paper's Tables 2-4, the TC stages,
the convexity analysis and the failures, each without and with the compatibility filter.

Part of :mod:`cotograsp_gym.benchmarks.report`, which writes them as CSVs and into ``summary.md``.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from cotograsp_gym.benchmarks.reporting.formatting import dec, integer, pct, pct_interval
from cotograsp_gym import metrics

FILTERS = ("none", "compatible")


# --------------------------------------------------------------------------- tables


def _filtered(frame: pd.DataFrame, scope: str) -> dict[str, pd.DataFrame]:
    return {"none": frame, "compatible": metrics.apply_compatibility_filter(frame, scope=scope)}


def _groups(frame: pd.DataFrame):
    for (planner, hand), group in frame.groupby(["planner", "hand"], sort=True):
        group = group.copy()
        group.attrs["cotograsp_normalised"] = True
        yield planner, hand, group


def build_tables(records: Any, *, compat_scope: str = "all") -> dict[str, pd.DataFrame]:
    """Every report table as a frame of formatted strings (plus ``metrics`` of raw numbers).

    Keys: ``metrics``, ``table_unaware``, ``table_aware``, ``per_topology_sr``,
    ``per_topology``, ``tc_stages``, ``convexity``, ``failures``. Each has a leading
    ``Filter`` column (``none`` / ``compatible``).
    """
    frame = metrics.as_frame(records)
    variants = _filtered(frame, compat_scope)
    tables: dict[str, list[pd.DataFrame]] = {
        k: []
        for k in (
            "metrics",
            "table_unaware",
            "table_aware",
            "per_topology_sr",
            "per_topology",
            "tc_stages",
            "convexity",
            "failures",
        )
    }
    for name, data in variants.items():
        summary = metrics.summarise(data)
        summary.insert(0, "Filter", name)
        tables["metrics"].append(summary)
        tables["table_unaware"].append(_table_unaware(name, summary))
        tables["table_aware"].append(_table_aware(name, summary))
        tables["tc_stages"].append(_table_tc_stages(name, summary))
        wide, long = _tables_per_topology(name, data)
        tables["per_topology_sr"].append(wide)
        tables["per_topology"].append(long)
        tables["convexity"].append(_table_convexity(name, data))
        tables["failures"].append(_table_failures(name, data))
    out = {}
    for key, parts in tables.items():
        columns = list(dict.fromkeys(c for p in parts for c in p.columns))
        if key == "per_topology_sr":  # one column per topology seen in either variant
            fixed = ["Filter", "Method", "Hand"]
            columns = fixed + sorted(
                (c for c in columns if c not in fixed), key=metrics.topology_sort_key
            )
        merged = (
            pd.concat([p.reindex(columns=columns) for p in parts], ignore_index=True)
            if parts
            else pd.DataFrame()
        )
        if key != "metrics":
            merged = merged.fillna("").astype(str) if len(merged) else merged.astype(object)
        out[key] = merged
    return out


def _table_unaware(name: str, summary: pd.DataFrame) -> pd.DataFrame:
    rows = [
        {
            "Filter": name,
            "Method": r["planner"],
            "Hand": r["hand"],
            "Conditioned": _conditioned_text(r),
            "Attempts": integer(r["n_episodes"]),
            "SR (%)": pct(r["SR"]),
            "H_TC": dec(r["H_TC"]),
            "Unknown (%)": pct(r["share_unknown"]),
            "None (%)": pct(r["share_none"]),
            "Speed (s/grasp)": dec(r["speed_s"]),
            "t (m)": dec(r["div_t_m"]),
            "R (rad)": dec(r["div_R_rad"]),
            "Q (rad)": dec(r["div_Q_rad"]),
        }
        for r in summary.to_dict("records")
    ]
    return pd.DataFrame(
        rows,
        columns=[
            "Filter",
            "Method",
            "Hand",
            "Conditioned",
            "Attempts",
            "SR (%)",
            "H_TC",
            "Unknown (%)",
            "None (%)",
            "Speed (s/grasp)",
            "t (m)",
            "R (rad)",
            "Q (rad)",
        ],
    )


def _conditioned_text(row: dict[str, Any]) -> str:
    """"yes" / "no", or "partly (K of N)" for a group that mixes grasps with and without a
    requested topology (scored outside grasps): TC is over the K, SR over all N."""
    if row["conditioned"]:
        return "yes"
    requested, total = int(row.get("n_requested", 0)), int(row["n_episodes"])
    if 0 < requested < total:
        return f"partly ({requested} of {total})"
    return "no"


def _table_aware(name: str, summary: pd.DataFrame) -> pd.DataFrame:
    columns = [
        "Filter",
        "Method",
        "Hand",
        "SR Power (%)",
        "SR Precision (%)",
        "SR Obj. Spe. (%)",
        "SR Avg. Topo. (%)",
        "SR Avg. Obj. (%)",
        "H_SR",
        "TC / attempt (%) [95% CI]",
        "TC paper (%) [95% CI]",
        "TC_core (%)",
        "H_TC",
        "SR Top-5 (%)",
        "Coverage (%)",
    ]
    rows = [
        {
            "Filter": name,
            "Method": r["planner"],
            "Hand": r["hand"],
            "SR Power (%)": pct(r["SR_Power"]),
            "SR Precision (%)": pct(r["SR_Precision"]),
            "SR Obj. Spe. (%)": pct(r["SR_Object-Specific"]),
            "SR Avg. Topo. (%)": pct(r["SR_avg_topo"]),
            "SR Avg. Obj. (%)": pct(r["SR_avg_obj"]),
            "H_SR": dec(r["H_SR"]),
            "TC / attempt (%) [95% CI]": pct_interval(r["TC"], r["TC_lo"], r["TC_hi"]),
            "TC paper (%) [95% CI]": pct_interval(r["TC_paper"], r["TC_paper_lo"], r["TC_paper_hi"]),
            "TC_core (%)": pct(r["TC_core"]),
            "H_TC": dec(r["H_TC"]),
            "SR Top-5 (%)": pct(r["SR_top5"]),
            "Coverage (%)": pct(r["coverage"]),
        }
        for r in summary.to_dict("records")
        if r["n_topologies"] > 0
    ]
    return pd.DataFrame(rows, columns=columns)


def _table_tc_stages(name: str, summary: pd.DataFrame) -> pd.DataFrame:
    columns = ["Filter", "Method", "Hand", "Physics", "H_SR", "TC (%)", "H_TC", "TC_paper (%)", "TC_core (%)"]
    rows = []
    for r in summary.to_dict("records"):
        if r["n_topologies"] == 0:
            continue
        rows.append(
            {
                "Filter": name,
                "Method": r["planner"],
                "Hand": r["hand"],
                "Physics": "post",
                "H_SR": dec(r["H_SR"]),
                "TC (%)": pct(r["TC"]),
                "H_TC": dec(r["H_TC"]),
                "TC_paper (%)": pct(r["TC_paper"]),
                "TC_core (%)": pct(r["TC_core"]),
            }
        )
        rows.append(
            {
                "Filter": name,
                "Method": r["planner"],
                "Hand": r["hand"],
                "Physics": "pre",
                "H_SR": dec(r["H_SR"]),
                "TC (%)": pct(r["TC_pre"]),
                "H_TC": dec(r["H_TC_pre"]),
                "TC_paper (%)": "",
                "TC_core (%)": pct(r["TC_core_pre"]),
            }
        )
    return pd.DataFrame(rows, columns=columns)


def _tables_per_topology(name: str, data: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    wide_rows, long_rows = [], []
    for planner, hand, group in _groups(data):
        sr = metrics.sr_per_topology(group)
        if sr.empty:
            continue
        tc = metrics.tc_per_topology(group)
        tc_pre = metrics.tc_per_topology(group, stage="pre")
        tc_paper = metrics.tc_paper_per_topology(group)
        conditioned = group[group["requested_topology"].notna()]
        counts = conditioned.groupby("requested_topology").agg(
            attempts=("success", "size"),
            successes=("success", "sum"),
            effective=("effective", "sum"),
            objects=("object", "nunique"),
        )
        groups = conditioned.groupby("requested_topology")["group"].first()
        wide_rows.append(
            {
                "Filter": name,
                "Method": planner,
                "Hand": hand,
                **{t.upper(): pct(v) for t, v in sr.items()},
            }
        )
        for topology in sr.index:
            long_rows.append(
                {
                    "Filter": name,
                    "Method": planner,
                    "Hand": hand,
                    "Topology": topology,
                    "Group": ""
                    if metrics._is_missing(groups.get(topology))
                    else str(groups.get(topology)),
                    "Objects": integer(counts.loc[topology, "objects"]),
                    "Attempts": integer(counts.loc[topology, "attempts"]),
                    "Successes": integer(counts.loc[topology, "successes"]),
                    "Effective": integer(counts.loc[topology, "effective"]),
                    "SR (%)": pct(sr[topology]),
                    "TC (%)": pct(tc[topology]),
                    "TC pre (%)": pct(tc_pre[topology]),
                    "TC_paper (%)": pct(tc_paper[topology]),
                }
            )
    long_columns = [
        "Filter",
        "Method",
        "Hand",
        "Topology",
        "Group",
        "Objects",
        "Attempts",
        "Successes",
        "Effective",
        "SR (%)",
        "TC (%)",
        "TC pre (%)",
        "TC_paper (%)",
    ]
    return (
        pd.DataFrame(
            wide_rows,
            columns=[
                "Filter",
                "Method",
                "Hand",
                *sorted(
                    {k for r in wide_rows for k in r} - {"Filter", "Method", "Hand"},
                    key=metrics.topology_sort_key,
                ),
            ],
        ),
        pd.DataFrame(long_rows, columns=long_columns),
    )


def _table_convexity(name: str, data: pd.DataFrame) -> pd.DataFrame:
    low, high = metrics.CONVEXITY_LOW, metrics.CONVEXITY_HIGH
    columns = [
        "Filter",
        "Method",
        "Hand",
        "Objects (c known)",
        f"Objects c<{low}",
        f"Objects c>{high}",
        f"Share c<{low} (%)",
        f"SR c<{low} (%)",
        f"SR c>{high} (%)",
        "SR retained (%)",
        f"TC c<{low} (%)",
        f"TC c>{high} (%)",
    ]
    rows = []
    for planner, hand, group in _groups(data):
        c = metrics.convexity_analysis(group)
        rows.append(
            dict(
                zip(
                    columns,
                    [
                        name,
                        planner,
                        hand,
                        integer(c["n_objects_known"]),
                        integer(c["n_objects_low"]),
                        integer(c["n_objects_high"]),
                        pct(c["share_low"]),
                        pct(c["sr_low"]),
                        pct(c["sr_high"]),
                        pct(c["sr_retained"]),
                        pct(c["tc_low"]),
                        pct(c["tc_high"]),
                    ],
                )
            )
        )
    return pd.DataFrame(rows, columns=columns)


def _table_failures(name: str, data: pd.DataFrame) -> pd.DataFrame:
    columns = ["Filter", "Method", "Hand", "Kind", "Value", "Count", "Share (%)"]
    rows = []
    for planner, hand, group in _groups(data):
        total = len(group)
        for status, count in metrics.error_counts(group).items():
            rows.append(
                dict(
                    zip(
                        columns,
                        [
                            name,
                            planner,
                            hand,
                            "status",
                            status,
                            str(int(count)),
                            pct(count / total),
                        ],
                    )
                )
            )
        for reason, count in metrics.failure_reasons(group).items():
            rows.append(
                dict(
                    zip(
                        columns,
                        [
                            name,
                            planner,
                            hand,
                            "failure_reason",
                            reason,
                            str(int(count)),
                            pct(count / total),
                        ],
                    )
                )
            )
    return pd.DataFrame(rows, columns=columns)
