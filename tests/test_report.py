"""benchmarks/report.py on small synthetic runs: files, determinism, edge cases."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

REPORT = Path(__file__).resolve().parent.parent / "benchmarks" / "report.py"
_spec = importlib.util.spec_from_file_location("cotograsp_benchmark_report", REPORT)
report = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(report)

TABLES = (
    "metrics.csv",
    "table_unaware.csv",
    "table_aware.csv",
    "per_topology_sr.csv",
    "per_topology.csv",
    "tc_stages.csv",
    "convexity.csv",
    "failures.csv",
    "summary.md",
)
OBJECTS = {"primitives/can": 0.98, "primitives/mug": 0.35, "primitives/box": 0.93, "ycb/odd": None}
TOPOLOGIES = ("m2", "m4", "m11", "m18", "m21")


def _rotation(rng: np.random.Generator) -> list[list[float]]:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return (q * np.sign(np.linalg.det(q))).tolist()


def synthetic_records(
    seed: int = 0,
    *,
    planners=(("cond", True), ("uncond", False)),
    hands=("shadow", "allegro"),
    attempts: int = 3,
    p_success: float = 0.5,
) -> list[dict]:
    """A small run: conditioned planners try every topology on every object, unconditioned
    ones as many times as there are topologies; a few error statuses and ties."""
    rng = np.random.default_rng(seed)
    records = []
    for planner, conditioned in planners:
        for hand in hands:
            n_joints = 22 if hand == "shadow" else 16
            for obj, convexity in OBJECTS.items():
                for topology in TOPOLOGIES:
                    for attempt in range(attempts):
                        status = (
                            "ok"
                            if rng.random() > 0.1
                            else str(rng.choice(["planner_error", "sim_error"]))
                        )
                        ok = status == "ok"
                        success = ok and rng.random() < p_success
                        requested = topology if conditioned else None
                        label = str(rng.choice([topology, "m12", "m21", "unknown", "none"]))
                        label_pre = str(rng.choice([topology, "m12"]))
                        records.append(
                            {
                                "episode_key": f"{planner}/{hand}/{obj}/{topology}/{attempt}",
                                "planner": planner,
                                "conditioned": conditioned,
                                "hand": hand,
                                "n_templates": 21 if hand == "shadow" else 20,
                                "object": obj,
                                "object_convexity": convexity,
                                "requested_topology": requested,
                                "group": None,
                                "attempt": attempt,
                                "seed": int(rng.integers(1 << 30)),
                                "status": status,
                                "error": None if ok else "RuntimeError: x",
                                "is_success": bool(success),
                                "failure_reason": None if success else "slipped",
                                "topology_label": label if ok else "none",
                                "topology_ties": [label, "m3"]
                                if label == "m12" and rng.random() < 0.5
                                else [],
                                "topology_label_pre": label_pre,
                                "topology_match": bool(success and label == requested),
                                "topology_match_pre": bool(ok and label_pre == requested),
                                "tversky": float(rng.random()),
                                "achieved_zones": [1, 2],
                                "achieved_zones_pre": [1, 2],
                                "displacement_m": 0.01,
                                "rotation_rad": 0.1,
                                "penetration_m": 0.001,
                                "grasp": None
                                if not ok
                                else {
                                    "rotation": _rotation(rng),
                                    "translation_m": rng.normal(0, 0.05, 3).tolist(),
                                    "joint_angles_rad": rng.uniform(0, 1, n_joints).tolist(),
                                },
                                "planner_time_s": float(rng.uniform(0.01, 0.2))
                                if status != "planner_error"
                                else None,
                                "sim_time_s": 0.5,
                                "protocol": "paper",
                            }
                        )
    return records


def write_run(
    folder: Path, records: list[dict], *, manifest: dict | None = None, tail: str = ""
) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in records) + tail
    (folder / "episodes.jsonl").write_text(text, encoding="utf-8")
    if manifest is not None:
        (folder / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")
    return folder


def snapshot(folder: Path) -> dict[str, bytes]:
    return {
        p.name: p.read_bytes()
        for p in sorted(folder.iterdir())
        if p.name not in ("episodes.jsonl", "manifest.json")
    }


def test_writes_tables_and_plots(tmp_path):
    run = write_run(
        tmp_path / "run",
        synthetic_records(),
        manifest={
            "protocol": "paper",
            "args": {"quick": True, "seed": 0},
            "git_sha": "abc",
            "started_at": "2026-01-01T00:00:00",
        },
    )
    paths = report.write_report(run)
    names = {p.name for p in paths}
    assert set(TABLES) <= names
    assert {
        "type_freq_cond_shadow.png",
        "type_freq_uncond_allegro.png",
        "per_topology_sr_shadow.png",
        "per_topology_sr_allegro.png",
    } <= names
    assert all(p.exists() and p.stat().st_size > 0 for p in paths)
    summary = (run / "summary.md").read_text()
    assert "**protocol**: `paper`" in summary and '"quick": true' in summary
    assert "started_at" not in summary  # volatile manifest keys are not printed
    assert "Taxonomy-aware comparison" in summary and "### Filter: compatible" in summary

    unaware = pd.read_csv(run / "table_unaware.csv", keep_default_na=False)
    assert list(unaware["Filter"].unique()) == ["none", "compatible"]
    assert len(unaware) == 2 * 2 * 2  # filters x planners x hands
    aware = pd.read_csv(run / "table_aware.csv", keep_default_na=False)
    assert set(aware["Method"]) == {"cond"}  # conditioned planners only
    per_topology = pd.read_csv(run / "per_topology_sr.csv", keep_default_na=False)
    assert list(per_topology.columns[3:]) == ["M2", "M4", "M11", "M18", "M21"]

    # the CSV numbers are the metric functions' (in %)
    raw = pd.read_csv(run / "metrics.csv")
    from cotograsp_gym import metrics

    frame = metrics.as_frame(synthetic_records())
    cond_shadow = frame[(frame["planner"] == "cond") & (frame["hand"] == "shadow")]
    row = raw[
        (raw["Filter"] == "none") & (raw["planner"] == "cond") & (raw["hand"] == "shadow")
    ].iloc[0]
    assert row["SR"] == pytest.approx(metrics.success_rate(cond_shadow), abs=1e-6)
    assert row["TC"] == pytest.approx(metrics.topology_compliance(cond_shadow), abs=1e-6)
    shown = aware[(aware["Filter"] == "none") & (aware["Hand"] == "shadow")].iloc[0]
    value, bounds = shown["TC / attempt (%) [95% CI]"].split(" [")
    assert float(value) == pytest.approx(100 * metrics.topology_compliance(cond_shadow), abs=0.006)
    low, high = (float(b) for b in bounds.rstrip("]").split(", "))
    assert low <= float(value) <= high
    paper = float(shown["TC paper (%) [95% CI]"].split(" [")[0])
    assert paper == pytest.approx(100 * metrics.tc_paper(cond_shadow), abs=0.006)
    filtered = raw[
        (raw["Filter"] == "compatible") & (raw["planner"] == "cond") & (raw["hand"] == "shadow")
    ].iloc[0]
    assert filtered["SR"] >= row["SR"] and filtered["n_success"] == row["n_success"]

    failures = pd.read_csv(run / "failures.csv", keep_default_na=False)
    statuses = set(failures.loc[failures["Kind"] == "status", "Value"])
    assert {"ok", "planner_error", "sim_error"} <= statuses


def test_byte_identical_twice_and_in_any_line_order(tmp_path):
    records = synthetic_records(1, hands=("shadow",))
    records = [r for r in records if r["planner"] == "cond"] + [
        r for r in records if r["planner"] == "uncond" and r["attempt"] == 0
    ]
    first = write_run(tmp_path / "a", records, manifest={"protocol": "paper"})
    report.write_report(first)
    once = snapshot(first)
    assert any(name.endswith(".png") for name in once)
    report.write_report(first)
    assert snapshot(first) == once  # tables and plots
    # a resumed run: same episodes in another order, a duplicated line, a cut last line
    shuffled = list(records)
    np.random.default_rng(5).shuffle(shuffled)
    second = write_run(
        tmp_path / "a2",
        shuffled[:10] + shuffled,
        manifest={"protocol": "paper", "resumed": True},
        tail='{"episode_key": "cut',
    )
    report.write_report(first, plots=False)
    report.write_report(second, plots=False)
    plain, again = snapshot(first), snapshot(second)
    for name in again:
        if name.endswith(".csv"):
            assert again[name] == once[name] == plain[name], name
    # summary.md differs only in the folder name and the skipped-line count
    assert plain["summary.md"].replace(b"skipped: 0", b"skipped: 1").replace(
        b"# Benchmark report: a\n", b""
    ) == again["summary.md"].replace(b"# Benchmark report: a2\n", b"")


@pytest.mark.parametrize("case", ["missing", "empty", "blank", "garbage"])
def test_empty_runs(tmp_path, case):
    run = tmp_path / "run"
    run.mkdir()
    if case != "missing":
        text = {"empty": "", "blank": "\n\n", "garbage": "not json\n[1, 2]\n"}[case]
        (run / "episodes.jsonl").write_text(text)
    paths = report.write_report(run)
    assert {p.name for p in paths} == set(TABLES)
    assert "No episodes." in (run / "summary.md").read_text()
    assert "_(no manifest.json)_" in (run / "summary.md").read_text()
    header = (run / "table_aware.csv").read_text().splitlines()
    assert header[0].startswith("Filter,Method,Hand")


def test_all_failed_run(tmp_path):
    run = write_run(
        tmp_path / "run",
        synthetic_records(2, p_success=0.0, hands=("allegro",), planners=(("cond", True),)),
    )
    report.write_report(run)
    raw = pd.read_csv(run / "metrics.csv")
    assert (raw.loc[raw["Filter"] == "none", "SR"] == 0).all()
    aware = pd.read_csv(run / "table_aware.csv", keep_default_na=False)
    assert aware.loc[aware["Filter"] == "compatible"].empty  # nothing compatible is left
    assert "n/a" in (run / "summary.md").read_text()


def test_single_planner_and_unconditioned_only(tmp_path):
    single = write_run(
        tmp_path / "single", synthetic_records(3, planners=(("cond", True),), hands=("allegro",))
    )
    names = {p.name for p in report.write_report(single)}
    assert {"type_freq_cond_allegro.png", "per_topology_sr_allegro.png"} <= names

    unc = write_run(
        tmp_path / "unc", synthetic_records(4, planners=(("u", False),), hands=("shadow",))
    )
    names = {p.name for p in report.write_report(unc)}
    assert not any(n.startswith("per_topology_sr_") and n.endswith(".png") for n in names)
    aware = pd.read_csv(unc / "table_aware.csv", keep_default_na=False)
    assert aware.empty
    unaware = pd.read_csv(unc / "table_unaware.csv", keep_default_na=False)
    assert set(unaware["Conditioned"]) == {"no"} and (unaware["H_TC"] != "").all()


def test_errors_only_and_minimal_records(tmp_path):
    records = [
        {
            "episode_key": "e1",
            "planner": "p",
            "hand": "shadow",
            "object": "o",
            "requested_topology": "m1",
            "status": "object_error",
            "error": "bad mesh",
        },
        {
            "episode_key": "e2",
            "planner": "p",
            "hand": "shadow",
            "object": "o",
            "requested_topology": "m2",
            "status": "planner_error",
            "error": "ValueError",
        },
    ]
    run = write_run(tmp_path / "run", records)
    report.write_report(run, plots=False)
    failures = pd.read_csv(run / "failures.csv", keep_default_na=False)
    none = failures[failures["Filter"] == "none"]
    assert dict(zip(none["Value"], none["Count"])) == {"object_error": 1, "planner_error": 1}
    raw = pd.read_csv(run / "metrics.csv")
    assert raw.loc[raw["Filter"] == "none", "n_errors"].iloc[0] == 2


def test_cli(tmp_path, capsys):
    run = write_run(tmp_path / "run", synthetic_records(6, hands=("shadow",), attempts=1))
    assert report.main([str(run), "--no-plots", "--compat-scope", "planner"]) == 0
    out = capsys.readouterr().out
    assert "summary.md" in out and ".png" not in out
    assert "compatibility filter scope: planner" in (run / "summary.md").read_text()
    assert report.main([str(tmp_path / "nowhere")]) == 2
    with pytest.raises(FileNotFoundError):
        report.write_report(tmp_path / "nowhere")


def test_markdown_table_formatting():
    frame = pd.DataFrame({"a": ["1", ""], "b|c": ["x|y", "z"]})
    assert (
        report.markdown_table(frame) == "| a | b\\|c |\n| --- | --- |\n| 1 | x\\|y |\n| n/a | z |\n"
    )
    assert report.pct(0.123456) == "12.35" and report.pct(math.nan) == "" and report.dec(None) == ""
