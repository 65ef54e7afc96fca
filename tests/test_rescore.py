"""benchmarks/rescoring/rescore.py: recorded grasps re-scored under other protocols and squeeze rules."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from cotograsp_gym.benchmarks.rescoring import rescore
from cotograsp_gym.benchmarks.harness import run_folder
from cotograsp_gym.record_files import COMPACT, RESCORED_FROM
from cotograsp_gym.records import EpisodeRecord

HANDMADE = json.loads((Path(__file__).parent / "data" / "handmade_grasps.json").read_text())["grasps"]


@pytest.fixture()
def records_file(tmp_path) -> Path:
    """Two recorded Allegro grasps (conditioned) and one unconditioned copy."""
    lines = []
    for i, entry in enumerate(g for g in HANDMADE if g["hand"] == "allegro"):
        grasp = {k: entry[k] for k in ("rotation", "translation_m", "joint_angles_rad")}
        for planner, topology in (("p", "m3"), ("u", None)):
            record = EpisodeRecord(
                episode_key=f"{planner}|{i}", planner=planner, hand="allegro", object=entry["object"],
                requested_topology=topology, attempt=0, seed=i, protocol="paper", grasp=grasp, n_templates=20,
            ).to_json_dict()
            lines.append(json.dumps(record))
    path = tmp_path / "episodes.jsonl"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_rescoring_writes_one_run_per_pair_and_resumes(records_file, tmp_path):
    out = tmp_path / "rescored"
    argv = ["--records", str(records_file), "--protocols", "paper", "--squeeze-rules", "uniform,none,barycentre", "--out", str(out)]
    assert rescore.main(argv) == 0
    uniform = run_folder.read_records(out / "paper__uniform")
    assert len(uniform) == 4 and {r["squeeze_rule"] for r in uniform} == {"uniform"}
    assert {r["squeeze_source"] for r in uniform} == {"uniform"}
    none = run_folder.read_records(out / "paper__none")
    assert {r["squeeze_source"] for r in none} == {"none"}
    # Q_s* needs a requested template: only the conditioned grasps, each with the planner's squeeze
    supplied = run_folder.read_records(out / "paper__barycentre")
    assert len(supplied) == 2 and {r["squeeze_source"] for r in supplied} == {"planner"}
    table = (out / "comparison.csv").read_text()
    assert "paper,uniform,p,allegro" in table and "paper,barycentre,p,allegro" in table
    assert (out / "command.txt").read_text().startswith("python benchmarks/rescoring/rescore.py --records")
    # a second run without --resume is refused; with it, nothing is scored twice
    with pytest.raises(SystemExit, match="--resume"):
        rescore.main(argv)
    assert rescore.main([*argv, "--resume"]) == 0
    assert len(run_folder.read_records(out / "paper__uniform")) == 4
    # stored once: each pair holds only what differs from the source, joined back on reading
    stored = [json.loads(line) for line in gzip.decompress((out / "paper__uniform" / COMPACT).read_bytes()).splitlines()]
    assert len(stored) == 4 and all("grasp" not in r and "planner" not in r for r in stored)
    meta = json.loads((out / "paper__uniform" / RESCORED_FROM).read_text())
    assert (meta["source"], meta["folder"]) == (".", "rescored/paper__uniform")  # relative to tmp_path
    summary = rescore.summarise_folders(tmp_path)
    assert "## p, allegro" in summary.read_text()


def test_protocol_only_drops_the_planners_squeeze(tmp_path):
    """`protocol-only` scores a grasp that carries squeeze targets as if it carried none (the
    protocol's rule makes them), while `own` keeps the planner's."""
    squeezed = []
    for i, entry in enumerate(g for g in HANDMADE if g["hand"] == "allegro"):
        grasp = {k: entry[k] for k in ("rotation", "translation_m", "joint_angles_rad")}
        grasp["squeeze_joints_rad"] = [q + 0.3 for q in entry["joint_angles_rad"]]
        squeezed.append(EpisodeRecord(
            episode_key=f"p|{i}", planner="p", hand="allegro", object=entry["object"], requested_topology="m3",
            attempt=0, seed=i, protocol="paper", grasp=grasp, n_templates=20,
        ).to_json_dict())
    path = tmp_path / "episodes.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in squeezed))
    out = tmp_path / "rescored"
    argv = ["--records", str(path), "--protocols", "reference", "--squeeze-rules", "own,protocol-only,none", "--out", str(out)]
    assert rescore.main(argv) == 0

    def scored(pair):
        return run_folder.read_records(out / pair)

    own, only, none = scored("reference__own"), scored("reference__protocol-only"), scored("reference__none")
    assert {r["squeeze_source"] for r in own} == {"planner"}
    assert {r["squeeze_source"] for r in only} == {"none"} and {r["squeeze_rule"] for r in only} == {"none"}
    # `none` alone keeps the planner's targets (the rule only fills grasps that carry none)
    assert {r["squeeze_source"] for r in none} == {"planner"}
    # the recorded grasp itself is left as it was
    planned = {r["episode_key"]: r["grasp"]["squeeze_joints_rad"] for r in squeezed}
    assert len(only) == len(planned)
    for record in only:
        assert record["grasp"]["squeeze_joints_rad"] == pytest.approx(planned[record["episode_key"]])


def test_bad_choices_name_the_valid_ones(records_file, tmp_path):
    with pytest.raises(SystemExit, match="unknown squeeze rule .*valid: uniform, contact-chain"):
        rescore.main(["--records", str(records_file), "--squeeze-rules", "squish", "--out", str(tmp_path / "x")])
    with pytest.raises(SystemExit, match="unknown protocol"):
        rescore.main(["--records", str(records_file), "--protocols", "isaac", "--out", str(tmp_path / "x")])


def test_q_s_star_rescored_is_the_planners_own(tmp_path):
    """The pseudo-rule rebuilds the centre the planner squeezed toward (the mean of the unit's
    first observation, from its recorded seed), so re-scoring a run planned without Q_s*
    gives the Q_s* that ``cotograsp`` (which supplies it by default) would have attached."""
    import numpy as np

    from cotograsp_gym.benchmarks.harness import units
    from cotograsp_gym.benchmarks.harness.episodes import Episode
    from cotograsp_gym.grasp import Grasp

    episodes = [Episode(f"cotograsp|allegro|primitives/can|{t}|0", "cotograsp", "allegro", "primitives/can", t, 0, seed)
                for t, seed in (("m4", 11), ("m3", 7))]  # plan order: library index, m3 first
    episodes.sort(key=lambda e: e.topology)
    records = units.run_unit((episodes, frozenset()))
    assert all(r["status"] == "ok" for r in records)
    planned = [Grasp.from_record(r["grasp"]) for r in records]
    assert all(g.squeeze_joints_rad is not None for g in planned)
    bare = [Grasp(g.rotation, g.translation_m, g.joint_angles_rad) for g in planned]
    env = rescore._env("allegro", "primitives/can", "paper", "barycentre")
    requests = [(r["requested_topology"], r["attempt"], r["seed"]) for r in records]
    # a resumed or filtered re-scoring sees a part of the unit: the centre stays the unit's
    rebuilt = rescore._with_planner_squeeze(records[1:], bare[1:], env, requests)
    np.testing.assert_allclose(rebuilt[0].squeeze_joints_rad, planned[1].squeeze_joints_rad, atol=1e-12)
    wrong_first = rescore._with_planner_squeeze(records[1:], bare[1:], env, requests[1:])
    assert not np.allclose(wrong_first[0].squeeze_joints_rad, planned[1].squeeze_joints_rad, atol=1e-9)
