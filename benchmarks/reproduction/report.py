"""The reproduction report: our runs next to the paper, the paper's claims tested, the
plots a reader wants and (optionally) the grasp gallery.

    python -m cotograsp_gym.benchmarks.reproduction OUT_DIR RUN_DIR[:PLANNERS] [RUN_DIR ...] [--gallery [--gallery-protocols paper]] [--resamples B]
    python benchmarks/report.py RUN_DIR --compare-paper [--gallery]     # the same, OUT = RUN_DIR

Reads every ``RUN_DIR/episodes.jsonl`` (or ``episodes.jsonl.gz``, the compact layout; runs
of different protocols may be given together: each record carries its protocol, and records
are told apart by (protocol, episode key)) and writes into ``OUT_DIR``:

- ``compare_paper.md`` / ``compare_paper.csv``: :mod:`cotograsp_gym.benchmarks.reproduction.compare_paper`, and its short
  form ``headline.md`` (SR, SR Avg. Topo., H_TC, TC per paper method, paper / ours);
- ``claims.md`` / ``claims.json``: :mod:`cotograsp_gym.benchmarks.reproduction.claims`, per protocol and hand, and, where
  a run has ``cotograsp-no-verify`` (the paper's pipeline), ``claims_paper_pipeline.md`` /
  ``.json``: claims (a), (b), (d), (e) with it in ``cotograsp``'s place;
- ``type_freq_<hand>.png`` (attempted vs effective topologies, one panel per planner),
  ``sr_convexity_<hand>.png`` (SR by convexity class), ``tc_per_topology_<hand>.png``;
- with ``--gallery``: :mod:`cotograsp_gym.benchmarks.reporting.gallery`'s contact sheets and ``gallery.json``.

Records are read strictly: a line that is not a JSON object, or a record whose fields have
the wrong type, stops the report with an error naming the file and the line (the summary of
``report.py`` skips such lines; a reproduction report must not drop data silently). An
episode key that appears twice for one protocol keeps its last record, as in the summary.
The output is the same bytes for the same records, whatever their order.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from cotograsp_gym.benchmarks.harness.run_folder import ResultsFileError, read_records_strict
from cotograsp_gym import intervals, metrics

EPISODES = "episodes.jsonl"  # the plain layout's name; read_records_strict also finds episodes.jsonl.gz
MANIFEST = "manifest.json"


def split_run_spec(spec: str | Path) -> tuple[Path, tuple[str, ...] | None]:
    """``RUN_DIR`` or ``RUN_DIR:PLANNER[,PLANNER...]`` -> (folder, the planners to read or
    None for all). A path that exists as given is a folder, whatever its name holds."""
    text = str(spec)
    if Path(text).exists() or ":" not in text:
        return Path(text), None
    folder, _, planners = text.rpartition(":")
    names = tuple(p.strip() for p in planners.split(",") if p.strip())
    if not folder or not names:
        raise ResultsFileError(f"run {text!r}: give RUN_DIR or RUN_DIR:PLANNER[,PLANNER...]")
    return Path(folder), names


def read_runs(run_dirs: Sequence[str | Path]) -> tuple[dict[str, pd.DataFrame], list[dict[str, Any]], list[dict[str, Any] | None]]:
    """(protocol -> metrics frame, all records, manifests) of some run folders.

    A run given as ``RUN_DIR:PLANNER[,PLANNER...]`` contributes only those planners' records
    (e.g. the planners of a folder that another folder re-scores under the same protocol).

    Raises:
        ResultsFileError: a results file that cannot be read, or a planner asked of a folder
            that has no record of it (the folder's planners named).
    """
    records: list[dict[str, Any]] = []
    manifests = []
    for spec in run_dirs:
        run, planners = split_run_spec(spec)
        found = read_records_strict(run / EPISODES)
        if planners is not None:
            present = sorted({str(r.get("planner")) for r in found})
            missing = [p for p in planners if p not in present]
            if missing:
                raise ResultsFileError(f"{run / EPISODES}: no records of planner(s) {missing}; it has {present}")
            found = [r for r in found if r.get("planner") in planners]
        records += found
        try:
            manifests.append(json.loads((run / MANIFEST).read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError):
            manifests.append(None)
    by_protocol: dict[str, list[dict[str, Any]]] = {}
    for record in records:
        by_protocol.setdefault(str(record.get("protocol") or "?"), []).append(record)
    frames = {protocol: metrics.as_frame(part) for protocol, part in sorted(by_protocol.items())}
    return frames, records, manifests


def _safe(text: str) -> str:
    from cotograsp_gym.benchmarks.reporting.formatting import _safe_name

    return _safe_name(text)


def write_reproduction(
    out_dir: str | Path,
    run_dirs: Sequence[str | Path],
    *,
    plots: bool = True,
    gallery: bool = False,
    gallery_protocols: Sequence[str] | None = None,
    resamples: int = intervals.BOOTSTRAP_RESAMPLES,
) -> list[Path]:
    """Write the reproduction report of ``run_dirs`` into ``out_dir`` (see the module
    docstring); return the written paths, sorted.

    Raises:
        ResultsFileError: a results file that cannot be read (file and line named).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frames, records, manifests = read_runs(run_dirs)
    lines, written = _write_comparison(out_dir, frames, manifests, resamples)
    for method, stem, text in _claim_variants(frames):
        written += _write_claims(out_dir, frames, method, stem, text, resamples)
    if plots and frames:
        plot_lines, plot_paths = _plots(out_dir, frames)
        lines += plot_lines
        written += plot_paths
    path = out_dir / "compare_paper.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    written.append(path)

    if gallery:
        from cotograsp_gym.benchmarks.reporting.gallery import write_gallery

        written += write_gallery(out_dir, records, protocols=gallery_protocols)
    return sorted(written)


def _write_comparison(out_dir: Path, frames: dict[str, pd.DataFrame], manifests, resamples: int
                      ) -> tuple[list[str], list[Path]]:
    """``compare_paper.csv`` and ``headline.md``; returns the Markdown lines of
    ``compare_paper.md`` (its plots come after them) and the written paths."""
    from cotograsp_gym.benchmarks.reproduction import compare_paper

    table = compare_paper.comparison_frame(frames, resamples=resamples)
    path = out_dir / "compare_paper.csv"
    compare_paper.comparison_csv(table).to_csv(path, index=False, lineterminator="\n")
    headline = out_dir / "headline.md"
    headline.write_text(compare_paper.headline_markdown(table, frames), encoding="utf-8")
    return [compare_paper.comparison_markdown(table, manifests)], [path, headline]


def _claim_variants(frames: dict[str, pd.DataFrame]) -> list[tuple[str, str, dict[str, str]]]:
    """(method, file stem, title and preface) of each claims report: with cotograsp as the
    paper's CoToGrasp, and again with the paper's own pipeline in its place where a run has
    it (what our verification changes)."""
    from cotograsp_gym.benchmarks.reproduction import claims as claims_module

    variants = [(claims_module.COTOGRASP, "claims", {})]
    if any(claims_module.PAPER_PIPELINE in set(frame["planner"]) for frame in frames.values()):
        variants.append((claims_module.PAPER_PIPELINE, "claims_paper_pipeline", {
            "title": f"The paper's claims, tested with {claims_module.PAPER_PIPELINE} as CoToGrasp",
            "preface": (f"Here `{claims_module.PAPER_PIPELINE}` (the paper's pipeline, without our "
                        "verification of the optimised grasp) stands for the paper's CoToGrasp, and "
                        "`cotograsp` is not among the rivals. Claim (c) is left out: its ablations "
                        "remove a check from `cotograsp`, verification kept (`claims.md` has it)."),
        }))
    return variants


def _write_claims(out_dir: Path, frames: dict[str, pd.DataFrame], method: str, stem: str,
                  text: dict[str, str], resamples: int) -> list[Path]:
    """``<stem>.md`` and ``<stem>.json``: the claims with ``method`` as CoToGrasp, per
    protocol and hand (only where the run has ``method``)."""
    from cotograsp_gym.benchmarks.reproduction import claims as claims_module

    found = []
    for protocol, frame in frames.items():
        for hand in sorted(set(frame["hand"])):
            part = frame[frame["hand"] == hand].copy()
            if method != claims_module.COTOGRASP and method not in set(part["planner"]):
                continue  # only where the run has the paper's pipeline
            part.attrs["cotograsp_normalised"] = True
            found += claims_module.evaluate_claims(part, protocol, hand, method=method, resamples=resamples)
    markdown, data = out_dir / f"{stem}.md", out_dir / f"{stem}.json"
    markdown.write_text(claims_module.claims_markdown(found, **text), encoding="utf-8")
    data.write_text(json.dumps(claims_module.claims_json(found), indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return [markdown, data]


def _plots(out_dir: Path, frames: dict[str, pd.DataFrame]) -> tuple[list[str], list[Path]]:
    """The "Plots" section of ``compare_paper.md`` and its PNGs: per protocol and hand, the
    topology frequencies, SR by convexity and TC per topology."""
    from cotograsp_gym.benchmarks.reporting.plots import (
        FigureSection,
        plot_sr_by_convexity,
        plot_tc_per_topology,
        plot_type_freq_panels,
    )

    section = FigureSection()
    several = len(frames) > 1
    for protocol, frame in frames.items():
        for hand in sorted(set(frame["hand"])):
            tag = f"{_safe(hand)}_{_safe(protocol)}" if several else _safe(hand)
            for name, plot in (
                ("type_freq", plot_type_freq_panels),
                ("sr_convexity", plot_sr_by_convexity),
                ("tc_per_topology", plot_tc_per_topology),
            ):
                section.add(plot(frame, hand, out_dir / f"{name}_{tag}.png"), f"{name} {hand} {protocol}")
    return section.done()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out_dir", type=Path, help="folder for the report (created if missing)")
    parser.add_argument("run_dirs", nargs="+",
                        help="run folders (either record layout); RUN_DIR:PLANNER[,PLANNER...] reads only those planners")
    parser.add_argument("--gallery", action="store_true", help="also render the grasp gallery (MuJoCo, EGL)")
    parser.add_argument("--gallery-protocols", help="comma list: the gallery shows these protocols' grasps only")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--resamples", type=int, default=intervals.BOOTSTRAP_RESAMPLES,
                        help=f"bootstrap resamples (default {intervals.BOOTSTRAP_RESAMPLES})")
    args = parser.parse_args(argv)
    if args.gallery:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
    try:
        paths = write_reproduction(args.out_dir, args.run_dirs, plots=not args.no_plots,
                                   gallery=args.gallery, resamples=args.resamples,
                                   gallery_protocols=args.gallery_protocols.split(",") if args.gallery_protocols else None)
    except ResultsFileError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
