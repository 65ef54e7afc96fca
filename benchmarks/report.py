"""Benchmark report: the paper's tables and plots from a run folder's episodes.

    python benchmarks/report.py results/<run-id> [--compat-scope all|planner] [--no-plots]

Reads ``RUN_DIR/episodes.jsonl`` (one episode record per line, see
:mod:`cotograsp_gym.metrics`) and ``RUN_DIR/manifest.json`` if present, and writes into
``RUN_DIR``:

- ``summary.md``: the run's protocol and arguments (from the manifest), then every table;
- ``metrics.csv``: every metric of :func:`cotograsp_gym.metrics.summarise` per planner x hand
  (fractions, not percentages), without and with the compatibility filter;
- ``table_unaware.csv``: taxonomy-unaware comparison, paper Table 2 (SR, H_TC, speed,
  diversity t / R / Q; plus the shares of unknown and none labels);
- ``table_aware.csv``: taxonomy-aware comparison, paper Table 3 (SR per group, Avg. Topo.,
  Avg. Obj., H_SR, TC, H_TC; plus Top-5 SR and coverage), conditioned planners only;
- ``per_topology_sr.csv``: SR per requested topology, paper Table 4 layout (one column per
  topology); ``per_topology.csv``: the same in long form with attempts, successes, TC;
- ``tc_stages.csv``: pre- vs post-physics TC, H_SR and H_TC (paper Supp. Mat. I table);
- ``convexity.csv``: object complexity, SR and TC for c < 0.4 vs c > 0.9 and "SR retained"
  (paper Supp. Mat. I);
- ``failures.csv``: records per status (errors counted apart) and failure reasons;
- ``type_freq_<planner>_<hand>.png``: attempted vs effective topologies among successful
  grasps (paper Fig. type_freq); ``per_topology_sr_<hand>.png``: per-topology SR bars.

Every table is given without (``Filter = none``) and with the compatibility filter
(``Filter = compatible``: object-topology pairs with no success are left out, paper Supp.
Mat. H; scope ``all`` by default, see :func:`cotograsp_gym.metrics.compatible_pairs`). The
filter only removes failed attempts, so the entropies and the diversity, which are computed
over successful grasps, are the same both ways.

Output is deterministic for the same set of episodes, whatever their line order: records
are sorted by ``episode_key`` (a key written twice keeps its last record), rows are sorted,
numbers are printed with fixed decimals, PNGs carry no date or version, and manifest keys
that name times or hosts are not printed. A resumed run therefore gives byte-identical files.
Unreadable lines (a line cut by a killed run) are skipped and counted in ``summary.md``.

Importable: ``write_report(run_dir) -> list[Path]`` (``benchmarks/run.py`` calls it at the end).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cotograsp_gym import metrics
from cotograsp_gym.taxonomy import topology_ids

EPISODES = "episodes.jsonl"
MANIFEST = "manifest.json"
FILTERS = ("none", "compatible")
NA = "n/a"  # how an undefined value prints in summary.md (empty in the CSVs)
# Manifest keys not printed: they change between an interrupted and a resumed run.
VOLATILE_KEY = re.compile(
    r"time|date|start|finish|ended|created|updated|duration|elapsed|wall|host|resum",
    re.IGNORECASE,
)


# --------------------------------------------------------------------------- input


def load_episodes(path: str | Path) -> tuple[list[dict[str, Any]], int]:
    """The records of an ``episodes.jsonl`` and the number of lines that were not a JSON
    object (blank lines are not counted). A missing file reads as no records."""
    path = Path(path)
    if not path.exists():
        return [], 0
    records, bad = [], 0
    with path.open(encoding="utf-8") as handle:
        for line in handle:
            line = line.strip()
            if not line:
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                bad += 1
                continue
            if isinstance(record, dict):
                records.append(record)
            else:
                bad += 1
    return records, bad


def load_manifest(run_dir: str | Path) -> dict[str, Any] | None:
    """``manifest.json`` of the run, or None if it is missing or unreadable."""
    path = Path(run_dir) / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


# --------------------------------------------------------------------------- formatting


def _finite(x: Any) -> bool:
    try:
        return x is not None and math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def pct(x: Any) -> str:
    """A fraction as a percentage with 2 decimals (paper style), "" if undefined."""
    return f"{100.0 * float(x):.2f}" if _finite(x) else ""


def dec(x: Any, digits: int = 4) -> str:
    """A number with fixed decimals, "" if undefined."""
    return f"{float(x):.{digits}f}" if _finite(x) else ""


def pct_interval(x: Any, low: Any, high: Any) -> str:
    """A percentage with its 95 % interval, e.g. "6.90 [4.52, 9.38]"; "" if undefined."""
    if not _finite(x):
        return ""
    if not (_finite(low) and _finite(high)):
        return pct(x)
    return f"{pct(x)} [{pct(low)}, {pct(high)}]"


def integer(x: Any) -> str:
    return str(int(x)) if _finite(x) else ""


def markdown_table(frame: pd.DataFrame) -> str:
    """A frame of strings as a GitHub Markdown table (empty cells print as n/a)."""
    if frame.empty:
        return "_(no rows)_\n"

    def cell(value: Any) -> str:
        text = "" if value is None else str(value)
        return (text or NA).replace("|", "\\|").replace("\n", " ")

    lines = [
        "| " + " | ".join(cell(c) for c in frame.columns) + " |",
        "| " + " | ".join("---" for _ in frame.columns) + " |",
    ]
    lines += [
        "| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)
    ]
    return "\n".join(lines) + "\n"


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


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
            "Conditioned": "yes" if r["conditioned"] else "no",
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


# --------------------------------------------------------------------------- plots


def _plot_setup():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"figure.dpi": 100, "savefig.dpi": 100, "font.size": 8})
    return plt


def _save(fig, path: Path) -> Path:
    fig.savefig(path, format="png", metadata={"Software": None})
    return path


def plot_type_freq(group: pd.DataFrame, title: str, path: Path) -> Path:
    """Attempted (requested) vs effective (post-physics label, ties 1/n) topologies among the
    successful grasps of one planner x hand (paper Fig. type_freq), with unknown and none."""
    plt = _plot_setup()
    attempted = metrics.requested_distribution(group)
    effective = metrics.effective_distribution(group)
    labels = sorted(
        set(topology_ids()) | set(attempted.index) | set(effective.index),
        key=metrics.topology_sort_key,
    )
    labels = [t for t in labels if t not in metrics.APART] + list(metrics.APART)
    x = np.arange(len(labels))
    fig, ax = plt.subplots(figsize=(10, 3.2))
    fig.subplots_adjust(left=0.06, right=0.99, top=0.9, bottom=0.22)
    if len(attempted):
        ax.bar(
            x - 0.2,
            [attempted.get(t, 0.0) for t in labels],
            0.4,
            color="tab:red",
            label="attempted",
        )
    ax.bar(
        x + 0.2 if len(attempted) else x,
        [effective.get(t, 0.0) for t in labels],
        0.4,
        color="tab:blue",
        label="effective",
    )
    ax.set_xticks(x, [t.upper() if t not in metrics.APART else t for t in labels], rotation=60)
    ax.set_ylabel("successful grasps")
    ax.set_title(title)
    ax.legend(loc="best")
    _save(fig, path)
    plt.close(fig)
    return path


def plot_per_topology_sr(variants: dict[str, pd.DataFrame], hand: str, path: Path) -> Path | None:
    """Per-topology SR bars of every conditioned planner of ``hand``, without and with the
    compatibility filter. None (nothing written) if no planner of the hand was conditioned."""
    series: dict[str, dict[str, pd.Series]] = {}
    for name, data in variants.items():
        per = {}
        for planner, h, group in _groups(data):
            if h != hand:
                continue
            sr = metrics.sr_per_topology(group)
            if not sr.empty:
                per[planner] = sr
        series[name] = per
    if not any(series.values()):
        return None
    plt = _plot_setup()
    planners = sorted({p for per in series.values() for p in per})
    labels = sorted(
        {t for per in series.values() for sr in per.values() for t in sr.index},
        key=metrics.topology_sort_key,
    )
    fig, axes = plt.subplots(len(series), 1, figsize=(10, 2.6 * len(series)), squeeze=False)
    width = 0.8 / max(1, len(planners))
    x = np.arange(len(labels))
    for ax, (name, per) in zip(axes[:, 0], series.items()):
        for i, planner in enumerate(planners):
            if planner in per:
                values = [100.0 * float(per[planner].get(t, np.nan)) for t in labels]
                ax.bar(x - 0.4 + width * (i + 0.5), np.nan_to_num(values), width, label=planner)
        ax.set_xticks(x, [t.upper() for t in labels], rotation=60)
        ax.set_ylabel("SR (%)")
        ax.set_ylim(0, 100)
        ax.set_title(f"{hand}: per-topology SR (filter: {name})")
        if per:
            ax.legend(loc="upper right", fontsize=7)
        else:
            ax.text(0.5, 0.5, "no records", transform=ax.transAxes, ha="center", va="center")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- writing


def _manifest_lines(manifest: dict[str, Any] | None) -> list[str]:
    if manifest is None:
        return ["_(no manifest.json)_", ""]
    lines = []
    for key in sorted(manifest):
        if VOLATILE_KEY.search(key) or key == "skipped_objects":  # its own section
            continue
        value = manifest[key]
        if isinstance(value, dict):
            value = {k: v for k, v in value.items() if not VOLATILE_KEY.search(str(k))}
        text = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
        lines.append(f"- **{key}**: `{text}`")
    return lines + [""]


def _skipped_object_lines(manifest: dict[str, Any] | None) -> list[str]:
    """A "Skipped objects" section: each object of ``--objects`` that was not run, with
    its file and reason (manifest ``skipped_objects``); nothing without a manifest."""
    if manifest is None:
        return []
    skipped = manifest.get("skipped_objects") or []
    lines = ["## Skipped objects", ""]
    if not skipped:
        return lines + ["None: every object of `--objects` was used.", ""]
    lines += [
        f"{len(skipped)} object(s) of `--objects` could not be used and are in no table:",
        "",
        "| object | file | reason |",
        "| --- | --- | --- |",
    ]
    for item in skipped:
        item = item if isinstance(item, dict) else {"id": str(item)}
        cells = [str(item.get(key, "")) for key in ("id", "file", "reason")]
        cells = [cell.replace("|", "\\|").replace("\n", " ") for cell in cells]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def _write_csv(frame: pd.DataFrame, path: Path, *, raw: bool = False) -> Path:
    if raw:
        frame.to_csv(path, index=False, float_format="%.6f", lineterminator="\n")
    else:
        frame.to_csv(path, index=False, lineterminator="\n")
    return path


_NOTES = {
    "table_unaware": (
        "SR over all attempts; H_TC = normalised entropy of the post-physics labels of "
        "successful grasps (ties 1/n, unknown/none excluded, ln M); unknown/none = their shares "
        "among successful grasps; speed = planner seconds per grasp (no simulation); diversity = "
        "std over successful grasps of t (mean over axes), R (geodesic RMS to the chordal mean "
        "rotation), Q (mean over joints)."
    ),
    "table_aware": (
        "SR per group = mean of the group's per-topology SR; Avg. Topo. / Avg. Obj. = mean of the "
        "per-topology / per-object SR; H_SR = entropy of the requested topologies of successful "
        "grasps; TC / attempt = mean over topologies of effective / attempted (ours: failed "
        "attempts count); TC paper = mean over topologies of effective / successful, 0 for a "
        "topology without success (the paper's reported TC, reference 8.1); TC_core = successes "
        "touching every template zone (extra zones allowed) per attempt; [95% CI] = "
        "topology-stratified bootstrap; Top-5 = mean SR of the 5 best topologies; coverage = "
        "share of objects with >= 1 success, per topology."
    ),
    "per_topology_sr": "",
    "tc_stages": (
        "pre: label of the planner's grasp before simulation (all attempts; H_TC over ok "
        "grasps); post: label after the shake test (effective = success and label == requested). "
        "TC_paper = matched / successful per topology (the paper's reported TC); TC_core = "
        "every template zone touched (extra zones allowed), post: by a success, pre: at the "
        "planned grasp."
    ),
    "convexity": (
        "c = V_obj / V_hull; SR retained = SR(c < 0.4) / SR(c > 0.9); objects without a "
        "convexity are in neither class."
    ),
    "failures": (
        "status: every record (errors are failed attempts in SR/TC); failure_reason: "
        "unsuccessful ok records."
    ),
}
SECTIONS = (
    ("table_unaware", "Taxonomy-unaware comparison (paper Table 2)", _NOTES["table_unaware"]),
    ("table_aware", "Taxonomy-aware comparison (paper Table 3)", _NOTES["table_aware"]),
    ("per_topology_sr", "Per-topology SR (%) (paper Table 4)", _NOTES["per_topology_sr"]),
    (
        "tc_stages",
        "Pre- vs post-physics topology compliance (paper Supp. Mat. I)",
        _NOTES["tc_stages"],
    ),
    ("convexity", "Object complexity (paper Supp. Mat. I)", _NOTES["convexity"]),
    ("failures", "Errors and failure reasons", _NOTES["failures"]),
)


def write_report(
    run_dir: str | Path, *, compat_scope: str = "all", plots: bool = True
) -> list[Path]:
    """Write ``summary.md``, the CSVs and the plots of a run folder; return their paths (sorted).

    Args:
        run_dir: folder holding ``episodes.jsonl`` (and optionally ``manifest.json``).
        compat_scope: scope of the compatibility filter, ``"all"`` (default: pairs no planner
            of the run succeeded on are left out) or ``"planner"`` (each planner's own).
        plots: whether to write the PNG plots.

    Raises:
        FileNotFoundError: if ``run_dir`` is not a folder (a folder without
            ``episodes.jsonl`` gives an empty report).
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run folder {run_dir} does not exist")
    records, bad = load_episodes(run_dir / EPISODES)
    frame = metrics.as_frame(records)
    tables = build_tables(frame, compat_scope=compat_scope)
    written: list[Path] = []
    written.append(_write_csv(tables["metrics"], run_dir / "metrics.csv", raw=True))
    for key in (
        "table_unaware",
        "table_aware",
        "per_topology_sr",
        "per_topology",
        "tc_stages",
        "convexity",
        "failures",
    ):
        written.append(_write_csv(tables[key], run_dir / f"{key}.csv"))

    manifest = load_manifest(run_dir)
    lines = [f"# Benchmark report: {run_dir.name}", "", "## Run", ""]
    lines += _manifest_lines(manifest)
    lines += _skipped_object_lines(manifest)
    protocols = sorted({str(p) for p in frame["protocol"] if not metrics._is_missing(p)})
    lines += [
        f"- episodes: {len(frame)} ({int((~frame['ok']).sum())} with an error status)",
        f"- unreadable lines skipped: {bad}",
        f"- planners: {', '.join(sorted(set(frame['planner']))) or 'none'}",
        f"- hands: {', '.join(sorted(set(frame['hand']))) or 'none'}",
        f"- objects: {frame['object'].nunique()}",
        f"- protocols: {', '.join(protocols) or 'n/a'}",
        f"- compatibility filter scope: {compat_scope}",
        "",
        (
            "Rates in %; entropies in [0, 1] with ln M, M = the hand's library size. "
            "Filter `compatible` leaves out object-topology pairs with no success "
            f"({'in any planner' if compat_scope == 'all' else 'of that planner'})."
        ),
        "",
    ]
    if frame.empty:
        lines += ["No episodes.", ""]
    for key, title, note in SECTIONS:
        lines += [f"## {title}", ""]
        if note:
            lines += [note, ""]
        table = tables[key]
        for name in FILTERS:
            part = table[table["Filter"] == name].drop(columns="Filter")
            if key == "per_topology_sr":  # only the topologies this variant has
                part = part[[c for c in part.columns if (part[c] != "").any()]]
            lines += [f"### Filter: {name}", "", markdown_table(part)]
    if plots and len(frame):
        variants = _filtered(frame, compat_scope)
        lines += ["## Plots", ""]
        for planner, hand, group in _groups(frame):
            path = run_dir / f"type_freq_{_safe_name(planner)}_{_safe_name(hand)}.png"
            written.append(
                plot_type_freq(group, f"{planner} / {hand}: topologies of successful grasps", path)
            )
            lines.append(f"![{planner} {hand}]({path.name})")
        for hand in sorted(set(frame["hand"])):
            path = plot_per_topology_sr(
                variants, hand, run_dir / f"per_topology_sr_{_safe_name(hand)}.png"
            )
            if path is not None:
                written.append(path)
                lines.append(f"![per-topology SR {hand}]({path.name})")
        lines.append("")
    summary = run_dir / "summary.md"
    summary.write_text("\n".join(lines), encoding="utf-8")
    written.append(summary)
    return sorted(written)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path, help="results/<run-id> folder with episodes.jsonl")
    parser.add_argument(
        "--compat-scope",
        choices=("all", "planner"),
        default="all",
        help="compatibility filter: pairs no planner succeeded on (all) or per planner",
    )
    parser.add_argument("--no-plots", action="store_true", help="tables only")
    args = parser.parse_args(argv)
    if not args.run_dir.is_dir():
        print(f"error: {args.run_dir} is not a folder", file=sys.stderr)
        return 2
    if not (args.run_dir / EPISODES).exists():
        print(
            f"warning: {args.run_dir / EPISODES} not found; writing an empty report",
            file=sys.stderr,
        )
    paths = write_report(args.run_dir, compat_scope=args.compat_scope, plots=not args.no_plots)
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
