"""Our numbers next to the paper's (Tables 2-4, Supp. Mat. I and the numbers of the text),
from the records of one or more runs, per protocol.

For every number of :mod:`cotograsp_gym.benchmarks.reproduction.paper_numbers` and every protocol of the records, the
same metric of our planner for that method, on the paper's hand and with the paper's
compatibility filter (the pairs are those on which one of our planners for the paper's
methods succeeded: :func:`cotograsp_gym.benchmarks.reproduction.paper_numbers.judging_planners`), with a 95 % interval
where we have one: Wilson for a proportion (SR, per-topology SR, SR of a convexity class),
the topology-stratified bootstrap of :func:`cotograsp_gym.metrics.compliance_intervals` for
TC / TC_paper, and the stratified bootstrap of :mod:`cotograsp_gym.benchmarks.reproduction.bootstrap_stats` for the
entropies, TC_pre, SR Avg. Topo. and SR retained. Our object sets are not the paper's (each table says which the paper used).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from cotograsp_gym.benchmarks.reproduction import bootstrap_stats, paper_numbers
from cotograsp_gym.benchmarks.reporting.formatting import markdown_table
from cotograsp_gym import intervals, metrics

# Metrics whose interval is the bootstrap of cotograsp_gym.benchmarks.reproduction.bootstrap_stats (our name -> its name).
BOOTSTRAPPED = {
    "H_TC": "H_TC",
    "H_TC_pre": "H_TC_pre",
    "TC_pre": "TC_pre",
    "SR_avg_topo": "SR_avg_topo",
    "convexity.sr_retained": "sr_retained",
}
CSV_COLUMNS = (
    "table",
    "label",
    "paper_method",
    "planner",
    "paper_column",
    "metric",
    "unit",
    "paper",
    "paper_flag",
    "protocol",
    "hand",
    "filter",
    "ours",
    "ours_low",
    "ours_high",
    "n_episodes",
    "status",
)


def _group(frame: pd.DataFrame, planner: str, hand: str) -> pd.DataFrame:
    group = frame[(frame["planner"] == planner) & (frame["hand"] == hand)].copy()
    group.attrs["cotograsp_normalised"] = True
    return group


def our_value(
    group: pd.DataFrame, metric: str, resamples: int, summary: dict[str, Any] | None = None
) -> tuple[float, float, float]:
    """(value, low, high) of ``metric`` (a paper-numbers metric name) on one (planner, hand)
    group; NaN where undefined or where we have no interval. ``summary``: the group's row of
    :func:`cotograsp_gym.metrics.summarise`, if already computed."""
    nan = math.nan
    if metric.startswith("convexity."):
        key = metric.split(".", 1)[1]
        value = metrics.convexity_analysis(group)[key]
        if key in ("sr_low", "sr_high"):
            rows = group[group["convexity"] < metrics.CONVEXITY_LOW] if key == "sr_low" else group[group["convexity"] > metrics.CONVEXITY_HIGH]
            low, high = intervals.wilson_interval(int(rows["success"].sum()), len(rows))
            return value, low, high
    elif metric.startswith("SR_m"):
        topology = metric[3:]
        rows = group[group["requested_topology"] == topology]
        if rows.empty:
            return nan, nan, nan
        low, high = intervals.wilson_interval(int(rows["success"].sum()), len(rows))
        return float(rows["success"].mean()), low, high
    else:
        if summary is None:
            summary = metrics.summarise(group).iloc[0].to_dict() if len(group) else {}
        row = summary
        value = float(row.get(metric, nan))
        if f"{metric}_lo" in row:
            return value, float(row[f"{metric}_lo"]), float(row[f"{metric}_hi"])
    if metric in BOOTSTRAPPED and math.isfinite(value):
        sample = bootstrap_stats.Sample.from_frame(f"{group['planner'].iloc[0]}|{metric}", group)
        _, draws = sample.draws(BOOTSTRAPPED[metric], resamples)
        low, high = intervals.percentile_interval(draws)
        return value, low, high
    return value, nan, nan


def comparison_frame(
    frames: dict[str, pd.DataFrame], *, resamples: int = intervals.BOOTSTRAP_RESAMPLES
) -> pd.DataFrame:
    """The long comparison table (columns :data:`CSV_COLUMNS`, fractions on our side, the
    paper's numbers as printed), one row per paper number and protocol.

    Args:
        frames: protocol -> metrics frame of that protocol's records.
        resamples: bootstrap resamples.
    """
    rows: list[dict[str, Any]] = []
    filtered = {
        protocol: {"none": frame, "compatible": paper_numbers.compatible_frame(frame)}
        for protocol, frame in frames.items()
    }
    cache: dict[tuple, tuple[float, float, float, int]] = {}
    groups: dict[tuple, tuple[pd.DataFrame, dict[str, Any]]] = {}
    for number in paper_numbers.load():
        # our planner for the method, then any other the method names (CoToGrasp: the
        # paper's pipeline beside ours); an extra planner's rows appear only where it was run
        for planner in (number.planner, *number.also_planners):
            for protocol in sorted(frames):
                filter_ = number.filter or "none"
                frame = filtered[protocol][filter_]
                run = planner is not None and ((frame["planner"] == planner) & (frame["hand"] == number.hand)).any()
                if planner != number.planner and not run:
                    continue
                row = {
                    "table": number.table_name,
                    "label": number.label,
                    "paper_method": number.method,
                    "planner": planner or "",
                    "paper_column": number.paper_column,
                    "metric": number.metric,
                    "unit": number.unit,
                    "paper": number.printed,
                    "paper_flag": number.flag,
                    "protocol": protocol,
                    "hand": number.hand,
                    "filter": filter_,
                    "ours": math.nan,
                    "ours_low": math.nan,
                    "ours_high": math.nan,
                    "n_episodes": 0,
                }
                if planner is None:
                    row["status"] = "no such planner here"
                elif not run:
                    row["status"] = "not run"
                else:
                    key = (protocol, filter_, planner, number.hand, number.metric)
                    if key not in cache:
                        if key[:4] not in groups:
                            group = _group(frame, planner, number.hand)
                            groups[key[:4]] = (group, metrics.summarise(group).iloc[0].to_dict())
                        group, summary = groups[key[:4]]
                        cache[key] = (*our_value(group, number.metric, resamples, summary), len(group))
                    row["ours"], row["ours_low"], row["ours_high"], row["n_episodes"] = cache[key]
                    row["status"] = "ok" if math.isfinite(row["ours"]) else "undefined"
                rows.append(row)
    return pd.DataFrame(rows, columns=list(CSV_COLUMNS))


def _scaled(value: float, unit: str) -> str:
    if not math.isfinite(value):
        return ""
    value = value + 0.0  # -0.0 prints as 0
    return f"{100.0 * value:.2f}" if unit == "%" else f"{value:.4f}"


def _ours_cell(row: dict[str, Any]) -> str:
    if row["status"] != "ok":
        return row["status"]
    text = _scaled(row["ours"], row["unit"])
    low, high = _scaled(row["ours_low"], row["unit"]), _scaled(row["ours_high"], row["unit"])
    return f"{text} [{low}, {high}]" if low and high else text


def comparison_csv(table: pd.DataFrame) -> pd.DataFrame:
    """The comparison as written to ``compare_paper.csv`` (our side in fractions, 6 decimals)."""
    out = table.copy()
    for column in ("ours", "ours_low", "ours_high"):
        out[column] = [f"{v:.6f}" if math.isfinite(v) else "" for v in out[column]]
    return out


def comparison_markdown(table: pd.DataFrame, manifests: Sequence[dict[str, Any] | None] = ()) -> str:
    """``compare_paper.md``: per paper table, the paper's numbers and ours per protocol."""
    sets = paper_numbers.object_sets()
    protocols = sorted(set(table["protocol"]))
    lines = [
        "# Our numbers next to the paper's",
        "",
        __doc__.split("\n\n")[1].replace("\n", " "),
        "",
        (
            f"Protocols: {', '.join(protocols) or 'none (no records)'}. Our cells: value [95 % CI] "
            "in the paper's unit; `not run`: the planner is not in these records; `no such "
            "planner here`: the project has no planner for the paper's method."
        ),
        "",
    ]
    objects = sorted({str(o) for m in manifests if m for o in (m.get("args", {}).get("object_ids") or [])})
    if objects:
        lines += [f"Our objects ({len(objects)}): {', '.join(objects)}", ""]
    for label in dict.fromkeys(table["label"]):
        part = table[table["label"] == label]
        first = part.iloc[0]
        numbers = [n for n in paper_numbers.load() if n.label == label]
        used = sorted({n.object_set for n in numbers if n.object_set})
        lines += [f"## {first['table']}: {numbers[0].caption} (`{label}`)", ""]
        lines += [
            (
                f"Hand: {first['hand']}. The paper's object set: "
                f"{' / '.join(sets[s].rstrip('.') for s in used) or 'not stated'}. Filter: "
                f"{', '.join(dict.fromkeys(part['filter']))}."
            ),
            "",
        ]
        wide = []
        for (method, column, _), rows in part.groupby(["paper_method", "paper_column", "planner"], sort=False):
            head = rows.iloc[0]
            cell = {
                "Method": method,
                "Planner": head["planner"] or "none",
                "Column": f"{column} ({head['unit'] or '-'})",
                "Our metric": head["metric"],
                "Paper": head["paper"] + (" (†)" if head["paper_flag"] else ""),
            }
            for _, row in rows.iterrows():
                cell[f"Ours, {row['protocol']}"] = _ours_cell(row.to_dict())
            wide.append(cell)
        lines.append(markdown_table(pd.DataFrame(wide).fillna("").astype(str)))
        notes = list(dict.fromkeys(f"{n.paper_column}: {n.note}" for n in numbers if n.note))
        flags = sorted({n.flag for n in numbers if n.flag})
        lines += [f"- {text}" for text in notes + [f"(†) {f}" for f in flags]]
        lines.append("")
    return "\n".join(lines)


# The headline: the paper's SR, SR Avg. Topo., H_TC and TC (its Tables 2 and 3) per method.
HEADLINE_METRICS = (("SR", "SR (%)"), ("SR_avg_topo", "SR Avg. Topo. (%)"), ("H_TC", "H_TC"), ("TC_paper", "TC (%)"))


UNKNOWN_COLUMN = "Unknown (% of successes)"


def _unknown_cell(frame: pd.DataFrame | None, planner: str, hand: str) -> str:
    """Our share of ``unknown`` labels among ``planner``'s successes on ``hand``, in %."""
    if frame is None:
        return "-"
    part = frame[(frame["planner"] == planner) & (frame["hand"] == hand)]
    share = metrics.label_shares(part)[metrics.UNKNOWN] if len(part) else math.nan
    return _scaled(share, "%") or "-"


def headline_markdown(table: pd.DataFrame, frames: Mapping[str, pd.DataFrame] | None = None) -> str:
    """``headline.md``: one row per (protocol, paper method we have a planner for) with the
    paper's SR, SR Avg. Topo., H_TC and TC next to ours ("paper / ours [95 % CI]"), each
    from the first paper table that prints it (Table 2 where it does, else Table 3): the
    short form of ``compare_paper.md``, for a README.

    H_TC leaves the ``unknown`` label out, so a planner whose successes are mostly unknown
    can print a high H_TC from a few of them: with ``frames``, a last column gives our share
    of ``unknown`` among the planner's successful grasps on that hand (all of them, no
    filter; the paper prints no such number).

    Args:
        table: :func:`comparison_frame`'s output.
        frames: protocol -> the metrics frame of its records (``read_runs``), or None for
            no unknown column.
    """
    part = table[(table["planner"] != "") & table["metric"].isin([m for m, _ in HEADLINE_METRICS])]
    rows = []
    for (protocol, method, _), group in part.groupby(["protocol", "paper_method", "planner"], sort=False):
        if not (group["status"] == "ok").any():
            continue
        first = group.iloc[0]
        cell = {"Protocol": protocol, "Method": method, "Planner": first["planner"], "Hand": first["hand"]}
        for metric, column in HEADLINE_METRICS:
            found = group[group["metric"] == metric]
            if found.empty:
                cell[column] = "-"
                continue
            row = found.iloc[0].to_dict()
            cell[column] = f"{row['paper']} / {_ours_cell(row)} ({row['table']})"
        if frames is not None:
            cell[UNKNOWN_COLUMN] = _unknown_cell(frames.get(protocol), first["planner"], first["hand"])
        rows.append(cell)
    if not rows:
        return "No paper method with a planner in these records.\n"
    intro = (
        "Paper / ours [95 % CI] on the paper's hand, each from the paper table named (its "
        "filter: none in Table 2, compatible in Table 3); `compare_paper.md` has every number."
    )
    planners_of: dict[str, list[str]] = {}
    for r in rows:
        planners_of.setdefault(r["Method"], [])
        if r["Planner"] not in planners_of[r["Method"]]:
            planners_of[r["Method"]].append(r["Planner"])
    several = {m: p for m, p in planners_of.items() if len(p) > 1}
    if several:  # the method notes of paper_numbers.json say what each one is
        listed = "; ".join(f"{m}: {', '.join(f'`{p}`' for p in ps)}" for m, ps in several.items())
        intro += f" A method with more than one planner of ours has a row for each ({listed})."
    lines = [
        intro,
        "",
        markdown_table(pd.DataFrame(rows).astype(str)),
        "",
    ]
    return "\n".join(lines)
