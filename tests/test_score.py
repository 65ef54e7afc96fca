"""The score command and cotograsp_gym.score: outside grasps scored into a harness run folder."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cotograsp_gym.benchmarks import run as harness
from cotograsp_gym.benchmarks import score as score_cli

import cotograsp_gym
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.grasp_files import GraspTable, ObjectRef
from cotograsp_gym.grasp_files.format import read_grasp_file, table_from_records, write_grasp_file
from cotograsp_gym.records import score_fields

GOLDEN = Path(__file__).resolve().parent / "data" / "engine_golden.json"
OBJECT = "primitives/box_3cm"
# Every field the score writes into a record (records.score_fields), plus what the harness
# records of the object, the protocol and the grasp itself.
SCORE_FIELDS = (
    "is_success", "failure_reason", "topology_label", "topology_ties", "topology_label_pre", "topology_match",
    "topology_match_pre", "tversky", "achieved_zones", "achieved_zones_pre", "displacement_m", "rotation_rad",
    "penetration_m", "squeeze_source", "pregrasp_source", "object", "object_convexity", "requested_topology",
    "conditioned", "group", "hand", "n_templates", "protocol", "squeeze_rule", "status", "grasp",
)


def same(a, b) -> bool:
    """Equal, or both missing (a data frame holds a missing number as NaN)."""
    missing = [x is None or (isinstance(x, float) and np.isnan(x)) for x in (a, b)]
    return all(missing) or (not any(missing) and a == b)


def lines(path: Path) -> list[dict]:
    """The records of a run folder (either layout)."""
    from cotograsp_gym.benchmarks.harness import run_folder

    return run_folder.read_records(path)


def without_times(records: list[dict]) -> dict[str, dict]:
    out = {}
    for record in records:
        record = dict(record)
        record.pop("sim_time_s", None)
        out[record["episode_key"]] = record
    return out


def _info_of(record: dict) -> dict:
    """An env info with the record's score values (to list score_fields' keys)."""
    return {**record, "topology_match": record["topology_match"], "tversky": 0.0}


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory):
    """The harness's records of template and random on one object (both hands, 2 topologies,
    1 attempt), their grasps written to our format per hand, and those files scored."""
    root = tmp_path_factory.mktemp("round_trip")
    code = harness.main(["--planners", "template,random", "--hands", "shadow,allegro", "--objects", OBJECT,
                         "--topologies", "m3,m21", "--attempts", "1", "--out", str(root / "harness"), "--no-report"])
    assert code == 0
    records = lines(root / "harness")
    scored = {}
    for hand in ("shadow", "allegro"):
        mine = [r for r in records if r["hand"] == hand]
        path = write_grasp_file(root / f"{hand}.npz", table_from_records(mine))
        out = root / f"{hand}.score"
        assert score_cli.main([str(path), "--out", str(out), "--protocol", "paper", "--no-progress"]) == 0
        scored[hand] = (mine, lines(out), out)
    return root, scored


def test_round_trip_gives_the_harness_records_on_every_score_field(round_trip):
    _, scored = round_trip
    assert set(score_fields(_info_of(scored["shadow"][0][0]), "m3")) <= set(SCORE_FIELDS)
    for hand, (harness_records, score_records, _) in scored.items():
        assert len(score_records) == len(harness_records) == 4  # 2 template + 2 random
        by_row = {r["attempt"]: r for r in score_records}
        for row, expected in enumerate(harness_records):
            got = by_row[row]
            for field in SCORE_FIELDS:
                assert got[field] == expected[field], (hand, row, field)
        assert {r["requested_topology"] for r in score_records} == {"m3", "m21", None}


def test_score_run_folder_is_a_harness_report(round_trip):
    _, scored = round_trip
    out = scored["shadow"][2]
    for name in ("manifest.json", "summary.md", "metrics.csv", "per_topology.csv", "grasp_notes.jsonl"):
        assert (out / name).is_file(), name
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["args"]["format"] == "cotograsp" and manifest["args"]["n_grasps"] == 4
    assert len(manifest["args"]["grasps_sha256"]) == 64
    summary = (out / "summary.md").read_text()
    assert "partly (2 of 4)" in summary  # 2 requested grasps, 2 unrequested
    notes = lines(out / "grasp_notes.jsonl")
    assert sorted(n["row"] for n in notes) == [0, 1, 2, 3] and all("joints_clipped" in n for n in notes)


def test_resume_after_a_kill_scores_only_what_is_missing(round_trip, tmp_path):
    root, scored = round_trip
    out = tmp_path / "killed"
    out.mkdir()
    full = gzip.decompress((scored["shadow"][2] / "episodes.jsonl.gz").read_bytes()).decode().splitlines(keepends=True)
    first = gzip.compress(full[0].encode())
    second = gzip.compress(full[1].encode())
    (out / "episodes.jsonl.gz").write_bytes(first + second[: len(second) // 2])  # a kill mid-write: a torn member
    args = [str(root / "shadow.npz"), "--out", str(out), "--no-progress", "--no-report", "--chunk", "1"]
    with pytest.raises(SystemExit, match="not empty: pass --resume"):
        score_cli.main(args)
    assert score_cli.main([*args, "--resume"]) == 0
    assert without_times(lines(out)) == without_times(lines(scored["shadow"][2]))
    with pytest.raises(SystemExit, match="--protocol was 'paper'"):
        score_cli.main([*args, "--resume", "--protocol", "bench"])


def test_two_workers_give_the_same_records(round_trip, tmp_path):
    root, scored = round_trip
    out = tmp_path / "two"
    assert score_cli.main([str(root / "allegro.npz"), "--out", str(out), "--workers", "2", "--chunk", "2",
                           "--no-progress", "--no-report"]) == 0
    assert without_times(lines(out)) == without_times(lines(scored["allegro"][2]))


def test_hand_is_checked_against_the_file(round_trip, tmp_path):
    root, _ = round_trip
    with pytest.raises(SystemExit, match="--hand 'allegro' differs from the grasp file's hand 'shadow'"):
        score_cli.main([str(root / "shadow.npz"), "--hand", "allegro", "--out", str(tmp_path / "x")])
    with pytest.raises(SystemExit, match="unknown hand 'shadoww'"):
        score_cli.main([str(root / "shadow.npz"), "--hand", "shadoww", "--out", str(tmp_path / "y")])


def test_bad_command_lines_name_the_valid_values(tmp_path, capsys):
    cases = {
        ("--protocol", "papr"): "is not one of paper",
        ("--workers", "0"): "--workers must be >= 1",
        ("--format", "graspit"): "invalid choice: 'graspit'",
    }
    (tmp_path / "g.npz").write_bytes(b"")
    for extra, message in cases.items():
        with pytest.raises(SystemExit):
            score_cli.main([str(tmp_path / "g.npz"), *extra])
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        score_cli.main([str(tmp_path / "missing.npz")])
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="not an .npz or .npy file; give the format"):
        score_cli.main([str(tmp_path / "g.npz"), "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="not a cotograsp-grasps file"):
        score_cli.main([str(tmp_path / "g.npz"), "--format", "cotograsp", "--out", str(tmp_path / "o")])


def test_python_m_and_the_console_script_reach_the_command():
    for command in ([sys.executable, "-m", "cotograsp_gym", "score", "--help"],
                    [str(Path(sys.executable).with_name("cotograsp-score")), "--help"]):
        result = subprocess.run(command, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0 and "--allow-pickle" in result.stdout, result.stderr


# ------------------------------------------------------------------------- the one-liner


def golden(hand: str = "shadow", obj: str = "primitives/can") -> list[dict]:
    cases = json.loads(GOLDEN.read_text())["cases"]
    return [c for c in cases if c["hand"] == hand and c["protocol"] == "paper" and c["object"] == obj]


def test_one_liner_on_grasps_matches_the_env_and_reports_unrequested_labels():
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

    cases = golden()[:6]
    grasps = [Grasp.from_record(c["grasp"]) for c in cases]
    topologies = [c["topology"] if i % 2 == 0 else None for i, c in enumerate(cases)]
    frame = cotograsp_gym.score(grasps, hand="shadow", objects="primitives/can", topologies=topologies)
    assert list(frame["row"]) == list(range(6)) and (frame["status"] == "ok").all()
    env = CoToGraspEnv(hand="shadow", objects=["primitives/can"], protocol="paper")
    env.reset(seed=0, options={"object": "primitives/can"})
    infos = env.score_grasps(grasps, [c["topology"] for c in cases])
    assert any(info["is_success"] for info in infos)
    for i, info in enumerate(infos):
        expected = score_fields(info, topologies[i])
        for key, value in expected.items():
            assert same(frame.iloc[i][key], value), (i, key)
        if topologies[i] is None:  # classified all the same: the achieved label is reported
            assert frame.iloc[i]["topology_label"] == info["topology_label"]
            assert same(frame.iloc[i]["tversky"], None) and not frame.iloc[i]["topology_match"]


def test_one_liner_takes_a_table_and_a_path(tmp_path):
    cases = golden()[:2]
    grasps = [Grasp.from_record(c["grasp"]) for c in cases]
    table = GraspTable(hand="shadow", objects=(ObjectRef(object_id="primitives/can"),), object_index=np.zeros(2, np.int64),
                       topologies=(cases[0]["topology"], None), rotation=np.stack([g.rotation for g in grasps]),
                       translation_m=np.stack([g.translation_m for g in grasps]),
                       joint_angles_rad=np.stack([g.joint_angles_rad for g in grasps]),
                       notes=({"importer": "clipped robot0:FFJ0"}, {}))
    from_table = cotograsp_gym.score(table, hand="shadow")
    path = write_grasp_file(tmp_path / "g.npz", table)
    from_path = cotograsp_gym.score(str(path))
    columns = ["is_success", "topology_label", "topology_match", "displacement_m"]
    assert from_table[columns].equals(from_path[columns])
    assert from_table.iloc[0]["notes"] == {"importer": "clipped robot0:FFJ0"}
    assert read_grasp_file(path).notes[0] == {"importer": "clipped robot0:FFJ0"}


def test_one_liner_bad_arguments_name_what_is_expected(tmp_path):
    grasp = Grasp.from_record(golden()[0]["grasp"])
    with pytest.raises(ValueError, match="needs objects="):
        cotograsp_gym.score([grasp], hand="shadow")
    with pytest.raises(ValueError, match="needs hand="):
        cotograsp_gym.score([grasp], objects="primitives/can")
    with pytest.raises(ValueError, match="objects must be one object id or 1 of them"):
        cotograsp_gym.score([grasp], hand="shadow", objects=["primitives/can", "primitives/jar"])
    with pytest.raises(ValueError, match="grasps have 22 joints; hand allegro has 16"):
        cotograsp_gym.score([grasp], hand="allegro", objects="primitives/can")
    with pytest.raises(KeyError, match="unknown object 'primitives/cann'"):
        cotograsp_gym.score([grasp], hand="shadow", objects="primitives/cann")
    with pytest.raises(KeyError, match="unknown protocol"):
        cotograsp_gym.score([grasp], hand="shadow", objects="primitives/can", protocol="papr")
    with pytest.raises(KeyError, match="'m6' is not in hand allegro's library"):
        table = GraspTable(hand="allegro", objects=(ObjectRef(object_id="primitives/can"),), object_index=[0],
                           topologies=("m6",), rotation=np.eye(3)[None], translation_m=np.zeros((1, 3)),
                           joint_angles_rad=np.zeros((1, 16)))
        cotograsp_gym.score(table)


def test_bad_rows_and_bad_objects_are_recorded_not_raised(tmp_path):
    good = Grasp.from_record(golden()[0]["grasp"])
    mesh = tmp_path / "gone.obj"
    mesh.write_text("v 0 0 0\n")
    table = GraspTable(
        hand="shadow", objects=(ObjectRef(object_id="primitives/can"), ObjectRef(mesh_path=str(mesh), scale=1.0)),
        object_index=np.array([0, 0, 1]), topologies=(None, None, None),
        rotation=np.stack([good.rotation, np.diag([1.0, 1.0, -1.0]), good.rotation]),  # row 1: a reflection
        translation_m=np.zeros((3, 3)) + good.translation_m, joint_angles_rad=np.stack([good.joint_angles_rad] * 3),
    )
    frame = cotograsp_gym.score(table, cache_dir=str(tmp_path / "cache"))
    assert list(frame["status"]) == ["ok", "grasp_error", "object_error"]
    assert "proper rotation" in frame.iloc[1]["error"] and "gone.obj" in frame.iloc[2]["error"]


def test_a_mesh_file_grasp_is_shifted_into_the_processed_object_frame(tmp_path):
    corners = [(x, y, z) for x in (0, 4) for y in (0, 4) for z in (0, 4)]  # corner at the origin, 1 unit = 1 cm
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    mesh = tmp_path / "cube.obj"
    mesh.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in corners) + "".join(f"f {a} {b} {c} {d}\n" for a, b, c, d in faces))
    good = Grasp.from_record(golden()[0]["grasp"])
    table = GraspTable(hand="shadow", objects=(ObjectRef(mesh_path=str(mesh), scale=0.01),), object_index=[0],
                       topologies=(None,), rotation=good.rotation[None], translation_m=good.translation_m[None] + 0.02,
                       joint_angles_rad=good.joint_angles_rad[None])
    frame = cotograsp_gym.score(table, cache_dir=str(tmp_path / "cache"))
    assert frame.iloc[0]["object"] == f"mesh:{'/'.join(mesh.parts[-3:])}@0.01"
    assert np.allclose(frame.iloc[0]["grasp"]["translation_m"], good.translation_m, atol=1e-12)


# ------------------------------------------------------------------------- the report


def test_report_of_mixed_records_counts_unrequested_grasps_in_sr_and_h_tc_only():
    from cotograsp_gym import metrics

    def record(key, topology, success, label):
        return {"episode_key": key, "planner": "mine", "hand": "shadow", "object": "primitives/can",
                "requested_topology": topology, "conditioned": topology is not None, "is_success": success,
                "topology_label": label, "topology_match": success and label == topology, "status": "ok"}

    records = [record("a", "m3", True, "m3"), record("b", "m3", False, "none"),
               record("c", None, True, "m21"), record("d", None, False, "none")]
    row = metrics.summarise(records).iloc[0]
    assert row["SR"] == 0.5 and row["n_requested"] == 2 and row["n_episodes"] == 4
    assert row["TC"] == 0.5  # over the 2 requested grasps only
    assert row["H_TC"] > 0  # m3 and m21 both count among the successful labels
    assert not row["conditioned"]


def test_headline_shows_tc_for_mixed_groups(tmp_path):
    from cotograsp_gym.benchmarks.report import write_report

    grasp = golden()[0]["grasp"]
    rows = [{"episode_key": f"mine|shadow|primitives/can|{t or '-'}|{i}", "planner": "mine", "hand": "shadow",
             "object": "primitives/can", "requested_topology": t, "conditioned": t is not None, "is_success": True,
             "topology_label": "m3", "topology_match": t == "m3", "status": "ok", "grasp": grasp}
            for i, t in enumerate(["m3", None])]
    (tmp_path / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    write_report(tmp_path, plots=False)
    line = [x for x in harness.headline(tmp_path).splitlines() if x.startswith("mine")][0]
    assert "100.0 [" in line  # TC of the one requested grasp


def test_the_list_example_of_the_docs_page_runs():
    import re

    page = Path(__file__).resolve().parent.parent / "docs" / "score_your_grasps.md"
    blocks = re.findall(r"```python\n(.*?)```", page.read_text(), re.DOTALL)
    namespace: dict = {}
    exec(compile(blocks[1], str(page), "exec"), namespace)  # the list-of-Grasp example
    frame = namespace["frame"]
    assert len(frame) == 1 and frame.iloc[0]["requested_topology"] == "m3" and frame.iloc[0]["status"] == "ok"


def test_importer_options_reach_the_importer_and_its_notes_reach_the_notes_file(tmp_path, monkeypatch):
    from cotograsp_gym.grasp_files import formats

    grasp = Grasp.from_record(golden()[0]["grasp"])
    seen = {}

    def fake_importer(path, *, allow_pickle=False, limits="keep"):
        seen.update(path=str(path), allow_pickle=allow_pickle, limits=limits)
        return GraspTable(hand="shadow", objects=(ObjectRef(object_id="primitives/can"),), object_index=[0],
                          topologies=(None,), rotation=grasp.rotation[None], translation_m=grasp.translation_m[None],
                          joint_angles_rad=grasp.joint_angles_rad[None], notes=({"coupling_violated": ["FF"]},))

    monkeypatch.setattr(formats, "_reader", lambda name: fake_importer)
    source = tmp_path / "set.npy"
    np.save(source, np.zeros(3))  # a 1-D .npy: detected as dexgraspnet
    out = tmp_path / "out"
    assert score_cli.main([str(source), "--allow-pickle", "--limits", "clip", "--out", str(out),
                           "--no-progress", "--no-report"]) == 0
    assert seen == {"path": str(source), "allow_pickle": True, "limits": "clip"}
    assert json.loads((out / "manifest.json").read_text())["args"]["format"] == "dexgraspnet"
    assert lines(out / "grasp_notes.jsonl")[0]["notes"] == {"coupling_violated": ["FF"]}
    assert score_cli.main([str(source), "--out", str(tmp_path / "plain"), "--no-progress", "--no-report"]) == 0
    assert seen["allow_pickle"] is False and seen["limits"] == "keep"  # nothing passed: the importer's defaults
