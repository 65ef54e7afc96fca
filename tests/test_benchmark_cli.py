"""The benchmark harness: manifest, episodes, resume, workers, errors."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path

import pytest

RUN = Path(__file__).resolve().parent.parent / "benchmarks" / "run.py"
SMALL = ["--hands", "shadow", "--objects", "primitives/box_3cm,primitives/can",
         "--topologies", "m3,m21", "--attempts", "2", "--no-report"]


def run(out: Path, *extra: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, str(RUN), "--planners", "random,template", *SMALL, "--out", str(out), *extra],
        capture_output=True, text=True,
    )
    if check:
        assert result.returncode == 0, result.stdout + result.stderr
    return result


def plain_text(out: Path) -> str:
    """The records of a run (written in the compact layout) as the plain layout's text."""
    return gzip.decompress((out / "episodes.jsonl.gz").read_bytes()).decode()


def records(out: Path) -> dict[str, dict]:
    from cotograsp_gym.benchmarks.harness.run_folder import read_records

    rows = read_records(out)
    for row in rows:  # wall times differ between runs; everything else must not
        row.pop("planner_time_s")
        row.pop("sim_time_s")
    return {row["episode_key"]: row for row in rows}


@pytest.fixture(scope="module")
def full_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "full"
    run(out)
    return out


def test_run_writes_manifest_and_one_record_per_episode(full_run):
    manifest = json.loads((full_run / "manifest.json").read_text())
    assert manifest["args"]["planner_names"] == ["random", "template"]
    assert manifest["protocol"]["name"] == "paper"
    assert manifest["versions"]["mujoco"] == "4.0.1"
    assert manifest["n_episodes_planned"] == 16  # template 2 obj x 2 topo x 2 + random 2 obj x 4
    rows = records(full_run)
    assert len(rows) == 16
    template = [r for r in rows.values() if r["planner"] == "template"]
    assert {r["requested_topology"] for r in template} == {"m3", "m21"}
    assert all(r["requested_topology"] is None and not r["conditioned"]
               for r in rows.values() if r["planner"] == "random")
    assert all(r["status"] == "ok" for r in rows.values())


def test_resume_adds_nothing_to_a_finished_run(full_run):
    assert not (full_run / "episodes.jsonl").exists()  # a new run writes the compact layout
    before = (full_run / "episodes.jsonl.gz").read_bytes()
    result = run(full_run, "--resume")
    assert "0 to run" in result.stdout
    assert (full_run / "episodes.jsonl.gz").read_bytes() == before


def test_killed_run_resumes_to_the_same_records(full_run, tmp_path):
    out = tmp_path / "killed"
    out.mkdir()
    lines = plain_text(full_run).splitlines(keepends=True)
    # an older run (plain layout): 5 complete records and half of the sixth, as a kill
    # during a write leaves it; it resumes in its own layout
    (out / "episodes.jsonl").write_text("".join(lines[:5]) + lines[5][: len(lines[5]) // 2])
    result = run(out, "--resume")
    assert "5 on file, 11 to run" in result.stdout
    assert records(out) == records(full_run)


def test_two_workers_give_the_same_records(full_run, tmp_path):
    out = tmp_path / "two"
    run(out, "--workers", "2")
    assert records(out) == records(full_run)


def test_episodes_have_their_own_seeds_and_grasps(full_run, tmp_path):
    """What makes the workers and resume checks worth something: every episode has its own
    seed and the seeded planner its own grasp, and another run seed gives other grasps."""
    rows = records(full_run)
    assert len({r["seed"] for r in rows.values()}) == len(rows)
    grasps = [json.dumps(r["grasp"]) for r in rows.values()]
    assert len(set(grasps)) == len(rows) == 16  # across attempts, objects and both planners
    out = tmp_path / "seed1"
    subprocess.run(
        [sys.executable, str(RUN), "--planners", "random", *SMALL, "--seed", "1", "--out", str(out)],
        capture_output=True, text=True, check=True,
    )
    reseeded = records(out)
    assert reseeded.keys() == {k for k, r in rows.items() if r["planner"] == "random"}
    for key, row in reseeded.items():
        assert row["seed"] != rows[key]["seed"] and row["grasp"] != rows[key]["grasp"], key


def test_refuses_to_overwrite_a_run_without_resume(full_run):
    result = run(full_run, check=False)
    assert result.returncode != 0 and "--resume" in result.stderr


def test_bad_arguments_name_the_valid_choices(tmp_path):
    result = subprocess.run(
        [sys.executable, str(RUN), "--planners", "templat", "--out", str(tmp_path / "x")],
        capture_output=True, text=True,
    )
    assert result.returncode != 0 and "template" in result.stderr and "did you mean" in result.stderr


@pytest.fixture
def harness():
    """benchmarks/run.py imported in this process (the benchmarks package)."""
    from cotograsp_gym.benchmarks import run

    return run


def test_planner_errors_are_recorded_and_the_run_goes_on(tmp_path, monkeypatch, harness):

    from cotograsp_gym import planners
    from cotograsp_gym.planners.random_planner.planner import RandomPlanner

    class Broken(RandomPlanner):
        name = "broken"

        def plan(self, obs, n=1, seed=None):
            raise RuntimeError("no grasp today")

    monkeypatch.setattr(sys.modules["cotograsp_gym.planners.random_planner.planner"], "Broken", Broken, raising=False)
    planners.register("broken", "cotograsp_gym.planners.random_planner.planner:Broken")
    try:
        code = harness.main(["--planners", "broken,random", "--hands", "shadow", "--objects",
                             "primitives/can", "--topologies", "m3", "--attempts", "1",
                             "--no-report", "--out", str(tmp_path / "err")])
    finally:
        planners._REGISTRY.pop("broken")
    rows = harness.read_records(tmp_path / "err")
    broken = [r for r in rows if r["planner"] == "broken"]
    assert code == 1
    assert broken and all(r["status"] == "planner_error" and "no grasp today" in r["error"] for r in broken)
    assert any(r["planner"] == "random" and r["status"] == "ok" for r in rows)


ONE_EPISODE = ["--planners", "random", "--hands", "shadow", "--objects", "primitives/can",
               "--topologies", "m3", "--attempts", "1", "--no-report"]


def test_exit_code_is_1_when_an_object_was_skipped(tmp_path, monkeypatch, harness):
    skipped = {"id": "folder:x/broken", "file": "broken.obj", "reason": "not watertight"}
    from cotograsp_gym.benchmarks.harness import object_specs

    real_object_ids = object_specs.object_ids
    monkeypatch.setattr(object_specs, "object_ids", lambda spec, workers=1: (real_object_ids(spec, workers)[0], [skipped]))
    out = tmp_path / "skipped"
    assert harness.main([*ONE_EPISODE, "--out", str(out)]) == 1
    rows = harness.read_records(out / "episodes.jsonl")
    assert [r["status"] for r in rows] == ["ok"]  # the usable object still ran
    assert json.loads((out / "manifest.json").read_text())["skipped_objects"] == [skipped]


def test_exit_code_is_0_when_every_episode_ran(tmp_path, harness):
    assert harness.main([*ONE_EPISODE, "--out", str(tmp_path / "clean")]) == 0


@pytest.mark.parametrize(
    ("target", "status"),
    [("cotograsp_gym.envs.cotograsp_env.CoToGraspEnv.reset", "object_error"),
     ("cotograsp_gym.sim.shake.ShakeTest.run_batch", "sim_error")],
)
def test_object_and_simulator_errors_are_recorded_with_exit_code_1(tmp_path, monkeypatch, harness, target, status):
    def broken(*_args, **_kwargs):
        raise RuntimeError(f"{status} today")

    monkeypatch.setattr(target, broken)
    out = tmp_path / status
    assert harness.main([*ONE_EPISODE, "--out", str(out)]) == 1
    (row,) = harness.read_records(out / "episodes.jsonl")
    assert row["status"] == status and row["error"] == f"RuntimeError: {status} today"
    assert row["is_success"] is False


def test_quick_sets_its_objects_topologies_and_attempts(harness):
    args = harness.parse_args(["--quick", "--planners", "random"])
    assert args.objects == harness.QUICK["objects"]
    assert args.topology_ids == harness.QUICK["topologies"].split(",")
    assert args.attempts == 1 and args.out.name.endswith("-quick")
    # explicit arguments win over the --quick defaults
    args = harness.parse_args(["--quick", "--planners", "random", "--attempts", "3", "--topologies", "m4"])
    assert args.attempts == 3 and args.topology_ids == ["m4"]
    # the former quick preset lives on as --quick-full
    args = harness.parse_args(["--quick-full", "--planners", "random"])
    assert args.objects == harness.QUICK_FULL["objects"] and len(args.topology_ids) == 6
    assert args.out.name.endswith("-quick-full")
    with pytest.raises(SystemExit):
        harness.parse_args(["--quick", "--quick-full", "--planners", "random"])


def test_quick_run_of_the_cheap_planners_exits_0(tmp_path):
    """--quick-full end to end, report included (4 objects x 6 topologies x both hands; ~25 s)."""
    out = tmp_path / "quick"
    result = subprocess.run(
        [sys.executable, str(RUN), "--quick-full", "--planners", "random,template", "--out", str(out)],
        capture_output=True, text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    rows = records(out)
    assert len(rows) == 2 * 2 * 4 * 6  # planners x hands x objects x topologies, 1 attempt
    assert all(r["status"] == "ok" for r in rows.values())
    assert (out / "summary.md").is_file()


@pytest.mark.slow
def test_ray_backend_gives_the_same_records(full_run, tmp_path):
    pytest.importorskip("ray", reason="--backend ray needs the ray extra: pip install 'cotograsp-gym[ray]'")
    out = tmp_path / "ray"
    run(out, "--backend", "ray", "--workers", "2")
    assert records(out) == records(full_run)


def test_killed_and_resumed_run_gives_the_same_tables(full_run, tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("report", RUN.parent / "report.py")
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    out = tmp_path / "killed"
    out.mkdir()
    lines = plain_text(full_run).splitlines(keepends=True)
    (out / "episodes.jsonl").write_text("".join(lines[:7]))
    run(out, "--resume")
    report.write_report(full_run, plots=False)
    report.write_report(out, plots=False)
    import pandas as pd

    for table in ("table_unaware.csv", "table_aware.csv", "per_topology_sr.csv", "tc_stages.csv"):
        # everything but wall-time columns (planner seconds differ between any two runs)
        resumed, uninterrupted = (pd.read_csv(d / table) for d in (out, full_run))
        timing = [c for c in resumed.columns if "speed" in c.lower() or "time" in c.lower()]
        pd.testing.assert_frame_equal(resumed.drop(columns=timing), uninterrupted.drop(columns=timing))
