"""Re-score recorded grasps under other protocols and squeeze rules (no re-planning).

    python benchmarks/rescoring/rescore.py --records results/reference/acceptance \\
        --protocols paper,reference,bench --squeeze-rules uniform,contact-chain,contact-normal,none \\
        [--planners all] [--attempts 0,1] [--workers 2] --out results/reference/protocols

Every recorded grasp (records with a grasp; planner-supplied pregrasp / squeeze targets
kept) is scored again in ``CoToGrasp-v1`` under each (protocol, squeeze rule) pair, with the
same requested topology. Each pair gets its own run folder ``<out>/<protocol>__<rule>/``
with the re-scored records (the original record with the scoring fields replaced and
``protocol``, ``squeeze_rule``, ``squeeze_source`` set) and the usual report
(``benchmarks/report.py``). The records are stored once: ``episodes.jsonl.gz`` holds each
record's ``episode_key`` and the fields that differ from its source record, and
``rescored_from.json`` names the source and a digest of its records; every reader joins the
two back (``cotograsp_gym.record_files``) and refuses a source that is missing or changed.
A pair folder of an older re-scoring (whole records in ``episodes.jsonl``) is resumed as it is.
Work goes unit by unit ((pair, planner, hand, object)), appended as each finishes (one
fsync'd gzip member per unit), so a killed run resumes where it stopped (``--resume``).

``<out>/comparison.md`` / ``comparison.csv`` then lay the pairs side by side per planner x
hand: SR, TC per attempt, TC as the paper defines it, TC_core, and two measures of what the
squeeze does to the planned grasp:

- **kept**: of the grasps whose planned (pre-physics) label is the requested topology, the
  share that succeed with that label (the planner's type survives the protocol);
- **made by the squeeze**: of the successful grasps, the share whose planned grasp touched
  fewer than two zones (label "none"): grasps the protocol invented rather than held.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cotograsp_gym import record_files
from cotograsp_gym.benchmarks.harness import run_folder
from cotograsp_gym.records import score_fields

REPO_ROOT = Path(__file__).resolve().parents[2]

_ENVS: dict[tuple, Any] = {}


def parse_args(argv: Iterable[str] | None = None) -> argparse.Namespace:
    from cotograsp_gym.sim.shake import PROTOCOLS
    from cotograsp_gym.sim.squeeze import SQUEEZE_RULES

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--records", type=Path, required=True,
                        help="a benchmark run folder, or its episodes.jsonl (either record layout)")
    parser.add_argument("--protocols", default="paper", help=f"comma list of {sorted(PROTOCOLS)}")
    parser.add_argument(
        "--squeeze-rules", default="uniform",
        help=(
            f"comma list of {list(SQUEEZE_RULES)}, 'own' (each protocol's, for grasps that carry no "
            f"squeeze), '{PROTOCOL_ONLY}' (each protocol's for every grasp: planner-supplied squeeze "
            f"targets dropped) or '{PLANNER_SQUEEZE}' (the CoToGrasp planner's Q_s*)"
        ),
    )
    parser.add_argument("--planners", default="all", help="comma list of planners in the records, or all")
    parser.add_argument("--attempts", default="all", help="comma list of attempt indices to keep, or all")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(list(argv) if argv is not None else None)
    args.protocols = _choices("protocol", args.protocols, sorted(PROTOCOLS))
    args.squeeze_rules = _choices("squeeze rule", args.squeeze_rules, [*SQUEEZE_RULES, "own", PROTOCOL_ONLY, PLANNER_SQUEEZE])
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    if not record_files.records_file(args.records).is_file():
        parser.error(f"--records {args.records} is not a run folder or a records file")
    args.attempt_indices = _attempt_indices(parser, args.attempts)
    # read here, so that a file without records is a usage error before --out is made
    args.on_file = run_folder.read_episode_file(args.records)
    if not args.on_file.records:
        parser.error(
            f"--records {args.records} holds no episode records ({args.on_file.skipped} line(s), none a JSON "
            f"object with an episode_key); give a run folder or its episodes.jsonl(.gz)"
        )
    return args


def _attempt_indices(parser: argparse.ArgumentParser, text: str) -> set[int] | None:
    """``--attempts``: None for "all", else the set of indices (a usage error otherwise)."""
    if text.strip() == "all":
        return None
    items = [t.strip() for t in text.split(",")]
    if not all(t.isdigit() for t in items):  # digits only: no sign, no blank item
        parser.error(f"--attempts {text!r} must be 'all' or a comma list of attempt indices >= 0 (e.g. 0,1)")
    return {int(t) for t in items}


def _choices(kind: str, text: str, valid: Sequence[str]) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in items if t not in valid]
    if bad or not items:
        raise SystemExit(f"unknown {kind} {bad or text!r}; valid: {', '.join(valid)}")
    return items


def pair_name(protocol: str, rule: str) -> str:
    return f"{protocol}__{rule}"


def _rule_of(protocol: str, rule: str) -> str:
    from cotograsp_gym.sim.shake import get_protocol

    return get_protocol(protocol).squeeze.rule if rule in ("own", PROTOCOL_ONLY, PLANNER_SQUEEZE) else rule


# a pseudo-rule of this tool: the protocol's own squeeze rule for every grasp, the squeeze
# targets a planner supplied dropped. The authors' code never squeezes (use_controller=False:
# the targets stay at the planned q; docs/sources.md#isaac-protocol), so re-scoring a
# squeeze-supplying planner under `reference` with this rule is that code's path; with `own`
# the planner's Q_s* is ramped in over the settle and held by the 10,000 stiffness servos.
PROTOCOL_ONLY = "protocol-only"


# a pseudo-rule of this tool: conditioned grasps carry the CoToGrasp planner's Q_s* (the
# requested template's zones moved toward the centroid of the observed points, exactly as
# the planner computes it: planner_centre; cotograsp_gym.planners.cotograsp.squeezed) as their
# planner-supplied squeeze, scored under the protocol
PLANNER_SQUEEZE = "barycentre"
_SQUEEZERS: dict[str, Any] = {}


def planner_centre(requests: Sequence[tuple[str, int, int]], obj: str, env) -> np.ndarray:
    """(3,) the centre the CoToGrasp planner squeezed toward in one benchmark unit (planner,
    hand, object): the mean of the observed points of the unit's first request, as
    ``plan_unit`` takes it. The first request is the lowest library index of the requested
    topology, then the lowest attempt (``benchmarks/run.py`` plans in that order); its
    observation is rebuilt by ``env.reset`` from its recorded seed.

    Args:
        requests: (requested topology, attempt, seed) of every record of the unit on file.
    """
    library = env.hand.library_index
    topology, _, seed = min(requests, key=lambda r: (library[r[0]], int(r[1])))
    obs, _ = env.reset(seed=int(seed), options={"object": obj, "topology": topology})
    return np.asarray(obs["points"], dtype=np.float64).mean(axis=0)


def _with_planner_squeeze(records: list[dict[str, Any]], grasps: list, env, requests) -> list:
    from cotograsp_gym.planners.cotograsp.squeezed import BarycentreSqueeze

    hand = env.hand
    if hand.id not in _SQUEEZERS:
        _SQUEEZERS[hand.id] = BarycentreSqueeze(hand)
    centre = planner_centre(requests, records[0]["object"], env)
    return [
        _SQUEEZERS[hand.id].supply(g, hand.template_zones(r["requested_topology"]), centre)
        for g, r in zip(grasps, records)
    ]


def _env(hand: str, obj: str, protocol: str, rule: str):
    import gymnasium as gym

    key = (hand, obj, protocol, rule)
    if key not in _ENVS:
        _ENVS.clear()  # one object at a time per worker: scenes are cached apart
        _ENVS[key] = gym.make("CoToGrasp-v1", hand=hand, objects=[obj], protocol=protocol, squeeze=_rule_of(protocol, rule)).unwrapped
    return _ENVS[key]


def rescore_unit(unit: tuple[str, str, list[dict[str, Any]], list[tuple[str, int, int]]]) -> tuple[str, list[dict[str, Any]]]:
    """Score one unit's recorded grasps under (protocol, rule); returns (pair, records).
    ``unit`` = (protocol, rule, records, the unit's requests on file for
    :func:`planner_centre`). Never raises: a failure becomes each record's ``status``
    ("sim_error")."""
    from cotograsp_gym.grasp import Grasp

    protocol, rule, records, requests = unit
    first = records[0]
    out = [dict(r, protocol=protocol, squeeze_rule=_rule_of(protocol, rule)) for r in records]
    try:
        env = _env(first["hand"], first["object"], protocol, rule)
        env.reset(seed=0, options={"object": first["object"]})
        grasps = [Grasp.from_record(r["grasp"]) for r in records]
        if rule == PLANNER_SQUEEZE:
            grasps = _with_planner_squeeze(records, grasps, env, requests)
        elif rule == PROTOCOL_ONLY:
            grasps = [dataclasses.replace(g, squeeze_joints_rad=None) for g in grasps]
        topologies = [r["requested_topology"] or env.hand.topology_ids[0] for r in records]
        start = time.perf_counter()
        infos = env.score_grasps(grasps, topologies)
        seconds = (time.perf_counter() - start) / len(grasps)
    except Exception as error:  # recorded, the run goes on
        for record in out:
            record.update(status="sim_error", error=f"{type(error).__name__}: {error}", is_success=False)
        return pair_name(protocol, rule), out
    for record, info in zip(out, infos):
        record.update(score_fields(info, record["requested_topology"]), sim_time_s=seconds)
    return pair_name(protocol, rule), out


def _select(records: list[dict[str, Any]], args: argparse.Namespace) -> list[dict[str, Any]]:
    chosen = [r for r in records if r.get("status") == "ok" and isinstance(r.get("grasp"), dict)]
    if args.planners != "all":
        wanted = set(args.planners.split(","))
        missing = wanted - {r["planner"] for r in chosen}
        if missing:
            raise SystemExit(f"planners {sorted(missing)} have no grasps in {args.records}")
        chosen = [r for r in chosen if r["planner"] in wanted]
    if args.attempt_indices is not None:
        # an unconditioned planner's attempt index runs over attempts x topologies: it keeps
        # the same share, by its index modulo the conditioned attempts per pair
        keep = args.attempt_indices
        per_pair = 1 + max((r["attempt"] for r in chosen if r.get("requested_topology") is not None), default=0)
        chosen = [
            r for r in chosen
            if (r["attempt"] if r.get("requested_topology") is not None else r["attempt"] % per_pair) in keep
        ]
    return chosen


def plan_units(records: list[dict[str, Any]], args: argparse.Namespace,
               on_file: list[dict[str, Any]] | None = None) -> list[tuple[str, str, list[dict[str, Any]], list[tuple[str, int, int]]]]:
    """Units (protocol, rule, records of one planner x hand x object, that unit's requests)
    not yet on file. The requests ((requested topology, attempt, seed) of every conditioned
    record of the unit in ``on_file``, default ``records``: pass every record of the source
    file so that filters and resumes keep the unit's first request) place Q_s*'s centre."""
    requests: dict[tuple, list[tuple[str, int, int]]] = {}
    for record in records if on_file is None else on_file:
        if record.get("requested_topology") is not None:
            key = (record["planner"], record["hand"], record["object"])
            requests.setdefault(key, []).append((record["requested_topology"], int(record["attempt"]), int(record["seed"])))
    units = []
    for protocol in args.protocols:
        for rule in args.squeeze_rules:
            done = {r["episode_key"] for r in run_folder.read_records(args.out / pair_name(protocol, rule))}
            groups: dict[tuple, list[dict[str, Any]]] = {}
            for record in records:
                if rule == PLANNER_SQUEEZE and record.get("requested_topology") is None:
                    continue  # Q_s* moves the requested template's zones: conditioned grasps only
                if record["episode_key"] not in done:
                    groups.setdefault((record["planner"], record["hand"], record["object"]), []).append(record)
            units += [(protocol, rule, group, requests.get(key, []) if rule == PLANNER_SQUEEZE else [])
                      for key, group in sorted(groups.items())]
    return units


def comparison(out: Path, pairs: Sequence[str]) -> pd.DataFrame:
    """One row per (pair, planner, hand) of the re-scored runs under ``out``."""
    from cotograsp_gym import metrics

    rows = []
    for pair in pairs:
        records = run_folder.read_records(out / pair)
        if not records:
            continue
        frame = metrics.as_frame(records)
        protocol, _, rule = pair.partition("__")
        for (planner, hand), group in frame.groupby(["planner", "hand"], sort=True):
            summary = metrics.summarise_group(group.copy())
            planned = group[group["match_pre"] == 1.0]
            successes = group[group["success"]]
            rows.append({
                "protocol": protocol,
                "squeeze_rule": rule,
                "planner": planner,
                "hand": hand,
                "grasps": len(group),
                "SR": summary["SR"],
                "TC": summary["TC"],
                "TC_lo": summary["TC_lo"],
                "TC_hi": summary["TC_hi"],
                "TC_paper": summary["TC_paper"],
                "TC_paper_lo": summary["TC_paper_lo"],
                "TC_paper_hi": summary["TC_paper_hi"],
                "TC_core": summary["TC_core"],
                "planned_compliant": len(planned),
                "kept": float(planned["effective"].mean()) if len(planned) else float("nan"),
                "made_by_squeeze": float((successes["topology_label_pre"] == "none").mean()) if len(successes) else float("nan"),
                "unstable": int((group["failure_reason"] == "unstable_simulation").sum()),
            })
    return pd.DataFrame(rows)


def _markdown_sections(table: pd.DataFrame) -> list[str]:
    """Markdown lines of a comparison table: one section per (planner, hand), a row per
    (protocol, squeeze rule)."""
    from cotograsp_gym.benchmarks.report import pct, pct_interval

    lines = []
    for (planner, hand), group in table.groupby(["planner", "hand"], sort=True):
        lines += [f"## {planner}, {hand}", "",
                  "| protocol | squeeze | grasps | SR (%) | TC / attempt (%) [95% CI] | TC paper (%) [95% CI] | TC_core (%) | kept (%) of planned-compliant | made by squeeze (%) | unstable |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in group.to_dict("records"):
            lines.append(
                f"| {r['protocol']} | {r['squeeze_rule']} | {r['grasps']} | {pct(r['SR'])} | "
                f"{pct_interval(r['TC'], r['TC_lo'], r['TC_hi'])} | {pct_interval(r['TC_paper'], r['TC_paper_lo'], r['TC_paper_hi'])} | "
                f"{pct(r['TC_core'])} | {pct(r['kept'])} (of {r['planned_compliant']}) | {pct(r['made_by_squeeze'])} | {r['unstable']} |"
            )
        lines.append("")
    return lines


def write_comparison(out: Path, pairs: Sequence[str], command: str) -> Path:
    table = comparison(out, pairs)
    table.to_csv(out / "comparison.csv", index=False, float_format="%.6g")
    lines = [
        "# Protocols x squeeze rules: the same recorded grasps, re-scored",
        "",
        f"Command: `{command}`",
        "",
        "SR over attempts; TC / attempt = type-compliant successes per attempt (ours); TC paper = "
        "type-compliant / successful per topology (the paper's TC); TC_core = successes touching "
        "every template zone; kept = share of planned-compliant grasps (pre-physics label = "
        "requested) that succeed with that label; made by squeeze = share of successes whose "
        "planned grasp touched < 2 zones; [95% CI] topology-stratified bootstrap.",
        "",
    ]
    lines += _markdown_sections(table)
    path = out / "comparison.md"
    path.write_text("\n".join(lines))
    return path


def summarise_folders(root: Path, planners: Sequence[str] | None = None) -> Path:
    """``<root>/summary.md``: the ``comparison.csv`` of every re-scoring folder under ``root``
    in one table per (planner, hand), protocols and rules side by side."""
    tables = [pd.read_csv(path) for path in sorted(root.glob("*/comparison.csv"))]
    if not tables:
        raise SystemExit(f"no */comparison.csv under {root}")
    table = pd.concat(tables, ignore_index=True)
    if planners:
        table = table[table["planner"].isin(planners)]
    lines = ["# Protocols x squeeze rules x planners x hands", "",
             f"Rebuilt from {', '.join(sorted(p.parent.name for p in root.glob('*/comparison.csv')))} "
             "(each folder's `command.txt` made it) with "
             f"`python benchmarks/rescoring/rescore.py --summarise {root}`. Columns as in each folder's comparison.md.", ""]
    lines += _markdown_sections(table)
    path = root / "summary.md"
    path.write_text("\n".join(lines))
    return path


def main(argv: Iterable[str] | None = None) -> int:
    argv = list(argv) if argv is not None else sys.argv[1:]
    if argv[:1] == ["--summarise"]:
        if len(argv) != 2:
            raise SystemExit("usage: rescore.py --summarise ROOT")
        print(summarise_folders(Path(argv[1])))
        return 0
    args = parse_args(argv)
    if args.on_file.skipped:  # a line cut by a killed run, or notes: said, as run.py says it
        print(args.on_file.skipped_message(args.records))
    on_file = args.on_file.records
    records = _select(on_file, args)
    if not records:
        raise SystemExit(f"no scored grasps to re-score in {args.records} for these filters")
    out: Path = run_folder.open_out(args.out, args.resume)
    pairs = [pair_name(p, r) for p in args.protocols for r in args.squeeze_rules]
    sinks = {pair: _open_pair(out / pair, args.records, on_file) for pair in pairs}
    units = plan_units(records, args, on_file)
    command = " ".join(["python", "benchmarks/rescoring/rescore.py", *argv])
    (out / "command.txt").write_text(command + "\n")
    print(f"{len(records)} grasps x {len(pairs)} pairs; {sum(len(u[2]) for u in units)} scorings to do in {len(units)} units")
    start = time.perf_counter()
    done = 0
    with multiprocessing.get_context("spawn").Pool(args.workers) if args.workers > 1 else _Inline() as pool:
        for pair, scored in pool.imap_unordered(rescore_unit, units):
            sinks[pair].append(scored)
            done += len(scored)
            rate = done / max(time.perf_counter() - start, 1e-9)
            print(f"\r{done} scored ({rate:.1f}/s)", end="", flush=True)
    print()
    from cotograsp_gym.benchmarks.report import write_report

    for pair in pairs:
        write_report(out / pair, plots=False)
    print(write_comparison(out, pairs, command).read_text())
    return 0


@dataclasses.dataclass
class _PairSink:
    """Where one pair's re-scored records go: ``path``, and the source records by key when
    they are stored as differences (None: whole records, an older pair folder)."""

    path: Path
    source: dict[str, dict[str, Any]] | None

    def append(self, scored: list[dict[str, Any]]) -> None:
        if self.source is not None:
            scored = [record_files.difference(r, self.source[r["episode_key"]]) for r in scored]
        run_folder.append_unit(self.path, scored, sort_keys=False)  # one fsync'd gzip member per unit


def _open_pair(folder: Path, source: Path, on_file: list[dict[str, Any]]) -> _PairSink:
    """Make (or resume) a pair folder: a new one stores differences from ``source`` (its
    ``rescored_from.json`` written now); one being resumed keeps its form, after a check that
    its source has not changed (the join refuses otherwise)."""
    folder.mkdir(exist_ok=True)
    path = run_folder.writer_path(folder)
    found = run_folder.read_episode_file(path)  # joins: refuses a changed source
    run_folder.tidy_for_resume(path, found)
    keys = [r["episode_key"] for r in on_file]
    if record_files.read_rescored_from(folder) is not None:
        return _PairSink(path, {r["episode_key"]: r for r in on_file})
    if found.records or path.name != record_files.COMPACT or len(set(keys)) != len(keys):
        return _PairSink(path, None)  # an older whole-record folder, or a source with repeated keys
    record_files.write_rescored_from(folder, source, repository=REPO_ROOT)
    return _PairSink(path, {r["episode_key"]: r for r in on_file})


class _Inline:
    """A one-process stand-in for ``multiprocessing.Pool`` (``--workers 1``)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def imap_unordered(self, function, items):
        return map(function, items)


def cli(argv: Iterable[str] | None = None) -> int:
    """The command line: :func:`main`, with a user error (a re-scoring whose source changed, a
    damaged records file) as one line instead of a traceback."""
    from cotograsp_gym.errors import CoToGraspError

    try:
        return main(argv)
    except CoToGraspError as error:
        raise SystemExit(f"rescore.py: error: {error}") from None


if __name__ == "__main__":
    raise SystemExit(cli())
