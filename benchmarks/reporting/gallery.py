"""The grasp gallery: for each planner x hand (x protocol) of a run, one rendered grasp per
topology, re-simulated from its record, on a contact sheet.

    python -m cotograsp_gym.benchmarks.reporting.gallery RUN_DIR [--planners a,b] [--hands h] [--topologies m2,m21] [--protocols paper]

**Which grasp.** Per requested topology (conditioned planners) or per post-physics label
(unconditioned planners, whose records request none), among the records that hold a grasp:

1. a *compliant* one: a success whose post-physics label is the requested topology
   (``effective``), the one with the highest Tversky score, then the smallest
   displacement, then the first episode key;
2. else the *best attempt*, marked as such: successes first, then the highest Tversky
   score to the requested template, then the first episode key.

**Re-simulation.** The chosen record's grasp (:meth:`cotograsp_gym.grasp.Grasp.from_record`,
planner targets included) is scored again by ``CoToGraspEnv`` with the record's hand,
object, protocol and squeeze rule, and the settled state is drawn by
:class:`cotograsp_gym.sim.rendering.GraspRenderer` (camera on the contact side, achieved zones
coloured as in the hand figures). The caption gives the requested and the effective label,
the verdict, and says if the re-simulation disagrees with the record.

Writes ``gallery_<planner>_<hand>[_<protocol>].png`` (the protocol only when the records
hold several) and ``gallery.json`` (the picks) in the run folder. Rendering needs
``MUJOCO_GL=egl`` on a headless machine, set before Python starts; the CLI sets it when it
is unset, before importing MuJoCo.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from cotograsp_gym.taxonomy import topology_ids

COLUMNS = 6  # ours: cells per row of a sheet


@dataclass(frozen=True)
class Pick:
    """The grasp shown for one cell.

    Attributes:
        planner, hand, protocol, topology: the cell (``topology``: requested, or for an
            unconditioned planner the post-physics label).
        episode_key: the chosen record.
        kind: "compliant" or "best attempt".
        requested: the requested topology ("-" if none); effective: the recorded label.
        success: the recorded verdict; tversky: the recorded score (None if unconditioned).
    """

    planner: str
    hand: str
    protocol: str
    topology: str
    episode_key: str
    kind: str
    requested: str
    effective: str
    success: bool
    tversky: float | None


def _key(value: Any) -> tuple:
    from cotograsp_gym.metrics import topology_sort_key

    return topology_sort_key(value)


def _tversky(record: dict[str, Any]) -> float:
    value = record.get("tversky")
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else -1.0


def _displacement(record: dict[str, Any]) -> float:
    value = record.get("displacement_m")
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else math.inf


def _usable(record: dict[str, Any]) -> bool:
    return record.get("status", "ok") == "ok" and isinstance(record.get("grasp"), dict)


def pick_grasps(records: Sequence[dict[str, Any]], topologies: Sequence[str] | None = None) -> list[Pick]:
    """The gallery's picks (see the module docstring), sorted by planner, hand, protocol,
    topology. ``topologies`` limits the cells (default: every topology with a record)."""
    cells: dict[tuple[str, str, str, str], list[dict[str, Any]]] = {}
    for record in records:
        if not _usable(record):
            continue
        requested = record.get("requested_topology")
        success = bool(record.get("is_success"))
        if requested is None:  # unconditioned: one cell per achieved label of a success
            if not success:
                continue
            cell = str(record.get("topology_label", "none"))
        else:
            cell = str(requested)
        if topologies is not None and cell not in topologies:
            continue
        key = (str(record["planner"]), str(record["hand"]), str(record.get("protocol") or "?"), cell)
        cells.setdefault(key, []).append(record)
    picks = []
    for (planner, hand, protocol, cell), members in sorted(cells.items(), key=lambda kv: (*kv[0][:3], _key(kv[0][3]))):
        compliant = [
            r for r in members
            if r.get("is_success") and (r.get("requested_topology") is None or r.get("topology_match"))
        ]
        if compliant:
            best = min(compliant, key=lambda r: (-_tversky(r), _displacement(r), str(r["episode_key"])))
            kind = "compliant"
        else:
            best = min(members, key=lambda r: (not r.get("is_success"), -_tversky(r), str(r["episode_key"])))
            kind = "best attempt"
        picks.append(
            Pick(
                planner=planner,
                hand=hand,
                protocol=protocol,
                topology=cell,
                episode_key=str(best["episode_key"]),
                kind=kind,
                requested=str(best.get("requested_topology") or "-"),
                effective=str(best.get("topology_label", "none")),
                success=bool(best.get("is_success")),
                tversky=None if best.get("tversky") is None else float(best["tversky"]),
            )
        )
    return picks


def _env_key(record: dict[str, Any]) -> tuple[str, str, str, str]:
    return (
        str(record["hand"]), str(record["object"]), str(record.get("protocol") or "paper"),
        str(record.get("squeeze_rule") or ""),
    )


def _make_env(record: dict[str, Any]):
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

    hand, obj, protocol, squeeze = _env_key(record)
    return CoToGraspEnv(hand=hand, objects=[obj], protocol=protocol, squeeze=squeeze or True,
                        render_mode="rgb_array")


def resimulate(record: dict[str, Any], env=None) -> tuple[dict[str, Any], Any]:
    """Score a record's grasp again (its hand, object, protocol and squeeze rule) and render
    the settled state. Returns (info, (H, W, 3) uint8 image).

    Args:
        record: the episode record (its ``grasp`` is re-scored).
        env: a ``CoToGraspEnv`` of the record's hand, object, protocol and squeeze rule to
            reuse (default: a fresh one, closed afterwards).
    """
    from cotograsp_gym.grasp import Grasp

    own = env is None
    env = _make_env(record) if own else env
    try:
        topology = record.get("requested_topology") or env.hand.topology_ids[0]
        env.reset(seed=0, options={"object": record["object"], "topology": topology})
        info = env.score_grasps([Grasp.from_record(record["grasp"])], [topology])[0]
        image = env.render()
    finally:
        if own:
            env.close()
    return info, image


def _caption(pick: Pick, info: dict[str, Any]) -> str:
    verdict = "held" if info["is_success"] else f"failed ({info['failure_reason']})"
    text = f"{pick.topology.upper()}: requested {pick.requested}, effective {info['topology_label']}\n{verdict}"
    if pick.kind != "compliant":
        text += " - best attempt"
    same = bool(info["is_success"]) == pick.success and (not pick.success or info["topology_label"] == pick.effective)
    if not same:
        text += f"\nre-sim differs (record: {'held' if pick.success else 'failed'}, {pick.effective})"
    return text


def _sheet(cells: list[tuple[Pick, Any, str]], title: str, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = min(COLUMNS, max(1, len(cells)))
    rows = max(1, math.ceil(len(cells) / columns))
    width_in = max(6.0, 3.2 * columns)  # ours: room for the title on a sheet of one or two cells
    # Matplotlib's own defaults, whatever another figure of the process set (the same sheet
    # from report.py and from this module's CLI).
    with matplotlib.rc_context(matplotlib.rcParamsDefault):
        figure, axes = plt.subplots(rows, columns, figsize=(width_in, 2.7 * rows + 0.5), squeeze=False)
        for axis in axes.ravel():
            axis.axis("off")
        for axis, (pick, image, caption) in zip(axes.ravel(), cells):
            axis.imshow(image)
            axis.set_title(caption, fontsize=6, color="black" if pick.kind == "compliant" else "tab:red")
        figure.suptitle(title, fontsize=9)
        figure.tight_layout()
        figure.savefig(path, format="png", dpi=100, metadata={"Software": None})
        plt.close(figure)
    return path


def _safe(text: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


def write_gallery(
    run_dir: str | Path,
    records: Sequence[dict[str, Any]],
    *,
    planners: Sequence[str] | None = None,
    hands: Sequence[str] | None = None,
    topologies: Sequence[str] | None = None,
    protocols: Sequence[str] | None = None,
) -> list[Path]:
    """Write the contact sheets and ``gallery.json`` of ``records`` into ``run_dir`` (only
    the records of ``planners`` / ``hands`` / ``protocols`` where given).

    Returns:
        The written paths, sorted.
    """
    run_dir = Path(run_dir)
    chosen = [
        r for r in records
        if (planners is None or r.get("planner") in planners) and (hands is None or r.get("hand") in hands)
        and (protocols is None or r.get("protocol") in protocols)
    ]
    picks = pick_grasps(chosen, topologies)
    by_key = {(str(r.get("protocol") or "?"), str(r["episode_key"])): r for r in chosen}
    protocols = {p.protocol for p in picks}
    written: list[Path] = []
    sheets: dict[tuple[str, str, str], list[tuple[Pick, Any, str]]] = {}
    entries = []
    results: dict[Pick, tuple[dict[str, Any], Any]] = {}
    # One env (and GL context) at a time, reused by the picks of one hand x object x protocol.
    order = sorted(picks, key=lambda p: (_env_key(by_key[(p.protocol, p.episode_key)]), p.episode_key))
    env, env_key = None, None
    try:
        for pick in order:
            record = by_key[(pick.protocol, pick.episode_key)]
            if _env_key(record) != env_key:
                if env is not None:
                    env.close()
                env, env_key = _make_env(record), _env_key(record)
            results[pick] = resimulate(record, env)
    finally:
        if env is not None:
            env.close()
    for pick in picks:
        info, image = results[pick]
        caption = _caption(pick, info)
        sheets.setdefault((pick.planner, pick.hand, pick.protocol), []).append((pick, image, caption))
        entries.append({**asdict(pick), "resimulated": {
            "is_success": bool(info["is_success"]), "topology_label": info["topology_label"],
            "achieved_zones": list(info["achieved_zones"]),
        }})
    for (planner, hand, protocol), cells in sorted(sheets.items()):
        suffix = f"_{_safe(protocol)}" if len(protocols) > 1 else ""
        path = run_dir / f"gallery_{_safe(planner)}_{_safe(hand)}{suffix}.png"
        title = f"{planner} / {hand} / protocol {protocol}: one grasp per topology\n(red caption: no compliant success, the best attempt)"
        written.append(_sheet(cells, title, path))
    index = run_dir / "gallery.json"
    index.write_text(json.dumps({"picks": entries}, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    written.append(index)
    return sorted(written)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--planners", help="comma list (default: all)")
    parser.add_argument("--hands", help="comma list (default: all)")
    parser.add_argument("--topologies", help=f"comma list among {','.join(topology_ids())} (default: all)")
    parser.add_argument("--protocols", help="comma list (default: every protocol of the records)")
    args = parser.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
    from cotograsp_gym.benchmarks.harness.run_folder import ResultsFileError, read_records_strict

    try:
        records = read_records_strict(args.run_dir)  # either record layout
    except ResultsFileError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    def split(text: str | None) -> list[str] | None:
        return None if not text else [t.strip() for t in text.split(",") if t.strip()]

    for path in write_gallery(args.run_dir, records, planners=split(args.planners), hands=split(args.hands),
                              topologies=split(args.topologies), protocols=split(args.protocols)):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
