"""Benchmark report: the paper's tables and plots from a run folder's episodes.

    python benchmarks/report.py results/<run-id> [--compat-scope all|planner] [--no-plots]
        [--compare-paper] [--gallery]

Reads ``RUN_DIR/episodes.jsonl.gz`` or ``RUN_DIR/episodes.jsonl`` (one episode record per line, see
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

``--compare-paper`` adds the reproduction report (our numbers next to the paper's, the
paper's claims (a)-(e) tested, more plots: :mod:`cotograsp_gym.benchmarks.reproduction.report`); ``--gallery``
the grasp gallery (:mod:`cotograsp_gym.benchmarks.reporting.gallery`). Both read the records strictly: a corrupt
line is an error naming the file and line.

Importable: ``write_report(run_dir) -> list[Path]`` (``benchmarks/run.py`` calls it at the end).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from cotograsp_gym.benchmarks.reporting.formatting import (  # noqa: F401  (re-exported: importable from here, as before)
    NA,
    _safe_name,
    dec,
    integer,
    markdown_table,
    pct,
    pct_interval,
)
from cotograsp_gym.benchmarks.reporting.plots import FigureSection, plot_per_topology_sr, plot_type_freq
from cotograsp_gym.benchmarks.reporting.tables import FILTERS, _filtered, _groups, build_tables
from cotograsp_gym import metrics

EPISODES = "episodes.jsonl"  # the plain layout's name; readers also find episodes.jsonl.gz
MANIFEST = "manifest.json"
# Manifest keys not printed: they change between an interrupted and a resumed run.
VOLATILE_KEY = re.compile(
    r"time|date|start|finish|ended|created|updated|duration|elapsed|wall|host|resum",
    re.IGNORECASE,
)


# --------------------------------------------------------------------------- input


def load_episodes(path: str | Path) -> tuple[list[dict[str, Any]], int]:
    """The records of a run folder's records file (``episodes.jsonl.gz`` or the older
    ``episodes.jsonl``; ``path`` is the folder or either file) and the number of lines that
    were not a JSON object (blank lines are not counted; a torn last gzip member counts as
    one). A missing file reads as no records; a re-scoring stored as differences is joined
    to its source (:mod:`cotograsp_gym.record_files`).

    Raises:
        RecordFileError: a damaged compact file, or a re-scoring whose source is missing or
            changed.
    """
    from cotograsp_gym import record_files

    parsed = record_files.parse(path)
    records = [value for _, value in parsed.values if isinstance(value, dict)]
    bad = parsed.cut_lines + len(parsed.values) - len(records)
    return record_files.join_rescored(parsed.path.parent, records), bad


def load_manifest(run_dir: str | Path) -> dict[str, Any] | None:
    """``manifest.json`` of the run, or None if it is missing or unreadable."""
    path = Path(run_dir) / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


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
        "topology without success (the paper's reported TC, docs/sources.md#ref-tc); TC_core = successes "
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
        run_dir: folder holding ``episodes.jsonl.gz`` or ``episodes.jsonl`` (and optionally
            ``manifest.json``).
        compat_scope: scope of the compatibility filter, ``"all"`` (default: pairs no planner
            of the run succeeded on are left out) or ``"planner"`` (each planner's own).
        plots: whether to write the PNG plots.

    Raises:
        FileNotFoundError: if ``run_dir`` is not a folder (a folder without
            records gives an empty report).
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run folder {run_dir} does not exist")
    records, bad = load_episodes(run_dir / EPISODES)
    frame = metrics.as_frame(records)
    tables = build_tables(frame, compat_scope=compat_scope)
    written = _write_table_csvs(tables, run_dir)
    lines = _run_lines(run_dir, frame, bad, compat_scope)
    lines += _section_lines(tables, empty=frame.empty)
    if plots and len(frame):
        plot_lines, plot_paths = _plot_lines(frame, run_dir, compat_scope)
        lines += plot_lines
        written += plot_paths
    summary = run_dir / "summary.md"
    summary.write_text("\n".join(lines), encoding="utf-8")
    written.append(summary)
    return sorted(written)


_CSV_TABLES = ("table_unaware", "table_aware", "per_topology_sr", "per_topology", "tc_stages",
               "convexity", "failures")  # every table but metrics.csv (written raw)


def _write_table_csvs(tables: dict[str, pd.DataFrame], run_dir: Path) -> list[Path]:
    """``metrics.csv`` (raw numbers) and one formatted CSV per table of :data:`_CSV_TABLES`."""
    written = [_write_csv(tables["metrics"], run_dir / "metrics.csv", raw=True)]
    for key in _CSV_TABLES:
        written.append(_write_csv(tables[key], run_dir / f"{key}.csv"))
    return written


def _run_lines(run_dir: Path, frame: pd.DataFrame, bad: int, compat_scope: str) -> list[str]:
    """The summary's title and its "Run" section: the manifest, skipped objects, counts."""
    manifest = load_manifest(run_dir)
    lines = [f"# Benchmark report: {run_dir.name}", "", "## Run", ""]
    lines += _manifest_lines(manifest)
    lines += _skipped_object_lines(manifest)
    protocols = sorted({str(p) for p in frame["protocol"] if not metrics._is_missing(p)})
    return lines + [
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


def _section_lines(tables: dict[str, pd.DataFrame], *, empty: bool) -> list[str]:
    """The summary's table sections (:data:`SECTIONS`), each once per filter."""
    lines = ["No episodes.", ""] if empty else []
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
    return lines


def _plot_lines(frame: pd.DataFrame, run_dir: Path, compat_scope: str) -> tuple[list[str], list[Path]]:
    """The "Plots" section and the PNGs it shows: topology frequencies per planner and hand,
    per-topology SR per hand (of the filtered variants)."""
    variants = _filtered(frame, compat_scope)
    section = FigureSection()
    for planner, hand, group in _groups(frame):
        path = run_dir / f"type_freq_{_safe_name(planner)}_{_safe_name(hand)}.png"
        section.add(plot_type_freq(group, f"{planner} / {hand}: topologies of successful grasps", path),
                    f"{planner} {hand}")
    for hand in sorted(set(frame["hand"])):
        section.add(plot_per_topology_sr(variants, hand, run_dir / f"per_topology_sr_{_safe_name(hand)}.png"),
                    f"per-topology SR {hand}")
    return section.done()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path, help="results/<run-id> folder with episodes.jsonl.gz or episodes.jsonl")
    parser.add_argument(
        "--compat-scope",
        choices=("all", "planner"),
        default="all",
        help="compatibility filter: pairs no planner succeeded on (all) or per planner",
    )
    parser.add_argument("--no-plots", action="store_true", help="tables only")
    parser.add_argument(
        "--compare-paper",
        action="store_true",
        help="also write the reproduction report (compare_paper.md/csv, claims.md/json, plots; "
        "benchmarks/reproduction/report.py)",
    )
    parser.add_argument(
        "--gallery",
        action="store_true",
        help="also render the grasp gallery (gallery_<planner>_<hand>.png; MuJoCo with EGL)",
    )
    args = parser.parse_args(argv)
    if args.gallery:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
    if not args.run_dir.is_dir():
        print(f"error: {args.run_dir} is not a folder", file=sys.stderr)
        return 2
    from cotograsp_gym.record_files import records_file

    if not records_file(args.run_dir / EPISODES).is_file():
        print(
            f"warning: {args.run_dir / EPISODES} not found; writing an empty report",
            file=sys.stderr,
        )
    paths = write_report(args.run_dir, compat_scope=args.compat_scope, plots=not args.no_plots)
    if args.compare_paper or args.gallery:
        from cotograsp_gym.benchmarks.reproduction.report import ResultsFileError, write_reproduction

        try:
            if args.compare_paper:
                paths += write_reproduction(args.run_dir, [args.run_dir], plots=not args.no_plots)
            if args.gallery:
                from cotograsp_gym.benchmarks.reporting.gallery import write_gallery
                from cotograsp_gym.benchmarks.harness.run_folder import read_records_strict

                paths += write_gallery(args.run_dir, read_records_strict(args.run_dir / EPISODES))
        except ResultsFileError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
