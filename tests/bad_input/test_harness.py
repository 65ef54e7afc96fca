"""Bad input to the benchmark harness: each test
reproduces one reported case and asserts the new behaviour. Add a case as one more test."""

from __future__ import annotations

import gzip
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from cotograsp_gym.benchmarks.harness.episodes import episode_seed, plan_episodes

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
RUN = BENCHMARKS / "run.py"
# one episode: the cheapest run that writes a record
ONE = ["--planners", "template", "--hands", "shadow", "--objects", "primitives/box_3cm",
       "--topologies", "m3", "--attempts", "1", "--no-report"]


@pytest.fixture(scope="module")
def harness():
    """benchmarks/run.py and benchmarks/harness/run_folder.py as modules (the benchmarks package)."""
    from cotograsp_gym.benchmarks import run
    from cotograsp_gym.benchmarks.harness import run_folder

    return run, run_folder


@pytest.fixture(scope="module")
def one_run(harness, tmp_path_factory) -> Path:
    run, _ = harness
    out = tmp_path_factory.mktemp("harness") / "one"
    assert run.main([*ONE, "--out", str(out)]) == 0
    return out


def plain_text(run: Path) -> str:
    """The records of a run (written in the compact layout) as the plain layout's text."""
    return gzip.decompress((run / "episodes.jsonl.gz").read_bytes()).decode()


def copy_run(source: Path, target: Path, *, manifest: bool = True) -> Path:
    """A copy of ``source`` in the plain layout of older runs (a resume keeps that layout)."""
    target.mkdir()
    (target / "episodes.jsonl").write_text(plain_text(source))
    if manifest:
        (target / "manifest.json").write_text((source / "manifest.json").read_text())
    return target


def parse_error(harness, capsys, *argv: str) -> str:
    run, _ = harness
    with pytest.raises(SystemExit) as exit_info:
        run.parse_args(list(argv))
    assert exit_info.value.code == 2
    return capsys.readouterr().err


# ------------------------------------------------------------------ item 3


def test_item3_json_lines_that_are_not_records_are_skipped_and_counted(harness, one_run, tmp_path, capsys):
    run, run_folder = harness
    out = copy_run(one_run, tmp_path / "junk")
    record_line = plain_text(one_run)
    with open(out / "episodes.jsonl", "a") as sink:
        sink.write('{"note": 1}\nnull\n[1, 2]\n"text"\n{"episode_key": 3}\n{"episode_key": "cu')
    found = run_folder.read_episode_file(out / "episodes.jsonl")
    assert len(found.records) == 1 and found.not_records == 5 and found.cut_lines == 1
    assert run.read_records(out / "episodes.jsonl") == found.records  # the old name still works
    assert run.main([*ONE, "--out", str(out), "--resume"]) == 0
    printed = capsys.readouterr().out
    assert "skipped 6 line(s)" in printed and "1 on file, 0 to run" in printed
    assert (out / "episodes.jsonl").read_text() == record_line  # rewritten, records only


# ------------------------------------------------------------------ item 4


def hold_lock(folder: Path) -> subprocess.Popen:
    """Another process holding ``folder``'s lock (as a running run would)."""
    code = ("import time; from cotograsp_gym.benchmarks.harness import run_folder; "
            f"lock = run_folder.RunFolderLock({str(folder)!r}).acquire(); print('held', flush=True); "
            "time.sleep(600)")
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    return holder


def test_item4_a_second_writer_of_a_run_folder_is_refused(harness, one_run, tmp_path):
    run, run_folder = harness
    out = copy_run(one_run, tmp_path / "busy")
    before = (out / "episodes.jsonl").read_text()
    holder = hold_lock(out)
    try:
        with pytest.raises(run_folder.RunFolderBusyError, match=f"process {holder.pid} on "):
            run.main([*ONE, "--out", str(out), "--resume"])
        assert (out / "episodes.jsonl").read_text() == before
    finally:
        holder.send_signal(signal.SIGKILL)  # a killed writer must not block the next resume
        holder.wait()
    assert (out / "run.lock").is_file()  # left behind by the kill ...
    assert run.main([*ONE, "--out", str(out), "--resume"]) == 0  # ... and taken over
    assert not (out / "run.lock").exists()  # released at the end


def test_item4_lock_refuses_in_one_process_too(harness, tmp_path):
    _, run_folder = harness
    with run_folder.RunFolderLock(tmp_path):
        assert json.loads((tmp_path / "run.lock").read_text())["pid"] == os.getpid()
        with pytest.raises(run_folder.RunFolderBusyError, match="wait for that run to finish"):
            run_folder.RunFolderLock(tmp_path).acquire()
    with run_folder.RunFolderLock(tmp_path):  # free again once released
        pass


# ------------------------------------------------------------------ item 5


@pytest.mark.parametrize(
    ("changed", "named"),
    [
        (["--seed", "7"], "--seed"),
        (["--protocol", "bench"], "--protocol"),
        (["--topologies", "m3,m21"], "--topologies"),
        (["--attempts", "2"], "--attempts"),
        (["--objects", "primitives/box_3cm,primitives/can"], "--objects"),
    ],
)
def test_item5_resume_with_arguments_that_change_the_records_is_refused(harness, one_run, tmp_path, changed, named):
    run, run_folder = harness
    out = copy_run(one_run, tmp_path / "changed")
    argv = [*ONE, "--out", str(out), "--resume"]
    if changed[0] in argv:  # replace the option's value, else add the option
        at = argv.index(changed[0])
        argv[at: at + 2] = changed
    else:
        argv += changed
    with open(out / "episodes.jsonl", "a") as sink:
        sink.write('{"note": 1}\n')  # a refused resume rewrites nothing, not even this line
    before = (out / "episodes.jsonl").read_text()
    with pytest.raises(run_folder.ResumeMismatchError, match=f"{named} was "):
        run.main(argv)
    assert (out / "manifest.json").read_text() == (one_run / "manifest.json").read_text()
    assert (out / "episodes.jsonl").read_text() == before


def test_item5_records_are_checked_when_the_manifest_is_missing(harness, one_run, tmp_path):
    run, run_folder = harness
    out = copy_run(one_run, tmp_path / "bare", manifest=False)
    argv = [*ONE, "--out", str(out), "--resume"]
    with pytest.raises(run_folder.ResumeMismatchError, match="--seed differs"):
        run.main([*argv, "--seed", "7"])
    with pytest.raises(run_folder.ResumeMismatchError, match="--protocol was 'paper'"):
        run.main([*argv, "--protocol", "bench"])


def test_item5_workers_backend_and_report_may_change_on_resume(harness, one_run):
    run, run_folder = harness
    records = run_folder.read_records(one_run / "episodes.jsonl")  # the plain name finds the .gz
    args = run.parse_args([*ONE[:-1], "--out", str(one_run), "--resume", "--workers", "3", "--backend", "ray"])
    run_folder.check_resume(one_run, vars(args), records, lambda key: episode_seed(args.seed, key))
    # spelled differently, resolved the same: `--planners template` vs the same list
    args = run.parse_args([*ONE, "--out", str(one_run), "--resume", "--hands", "shadow,"])
    run_folder.check_resume(one_run, vars(args), records, lambda key: episode_seed(args.seed, key))


# ------------------------------------------------------------------ item 8 and 12


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["--hands", "allegro", "--topologies", "m6"], "hand allegro's library has none of them"),
        (["--topologies", ","], "--topologies ',' names no topology; valid: all, m1,"),
        (["--planners", ","], "--planners ',' names no planner; valid: all, "),
        (["--hands", ","], "--hands ',' names no hand; valid: "),
        (["--objects", ","], "--objects ',' gives no usable object"),
        (["--planners", "cotograsp-rl-step", "--hands", "allegro"], "no planner of --planners cotograsp-rl-step supports --hands allegro"),
    ],
)
def test_item8_runs_that_plan_nothing_are_refused(harness, capsys, argv, said):
    assert said in parse_error(harness, capsys, *argv)


def test_item12_allegro_m6_says_the_library_lacks_it_and_lists_it(harness, capsys):
    from cotograsp_gym.hands import load_hand

    said = parse_error(harness, capsys, "--hands", "allegro", "--topologies", "m6")
    assert ", ".join(load_hand("allegro").topology_ids) in said
    assert "did you mean" not in said and "unknown topology" not in said


# ------------------------------------------------------------------ item 10


def test_item10_an_object_given_twice_is_planned_once(harness, capsys):
    run, _ = harness
    args = run.parse_args([*ONE[:4], "--objects", "primitives/can,primitives/box_3cm,primitives/can",
                           "--topologies", "m3,m3", "--attempts", "1"])
    assert args.object_ids == ["primitives/can", "primitives/box_3cm"]
    assert args.topology_ids == ["m3"]
    err = capsys.readouterr().err
    assert "--objects: 'primitives/can' is given more than once" in err
    keys = [e.key for e in plan_episodes(args)]
    assert len(keys) == len(set(keys)) == 2


# ------------------------------------------------------------------ item 13


def test_item13_seed_and_out_and_workers_are_checked(harness, capsys, tmp_path):
    assert "--seed must be >= 0, got -1" in parse_error(harness, capsys, "--seed", "-1")
    assert "--workers must be >= 1, got 0" in parse_error(harness, capsys, "--workers", "0")
    a_file = tmp_path / "file"
    a_file.write_text("")
    assert f"--out {a_file} is a file" in parse_error(harness, capsys, "--out", str(a_file))


def test_item13_unknown_names_print_one_line_not_a_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, str(RUN), "--planners", "template", "--topologies", "m3,m99", "--out", str(tmp_path / "x")],
        capture_output=True, text=True,
    )
    assert result.returncode == 1
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines() == [
        "run.py: error: unknown topology 'm99'; valid choices: "
        + ", ".join(f"m{i}" for i in range(1, 22)) + " (did you mean 'm9'?)"
    ]
    assert not (tmp_path / "x").exists()
