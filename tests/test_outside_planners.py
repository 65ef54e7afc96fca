"""Planners from outside: installed entry points, ``package.module:Class`` specs, and the
example package ``examples/my_planner`` run through the harness and the report.

The example is made "installed" without network or a build: the test writes the
``.dist-info`` folder that ``pip install`` would write for it (``METADATA`` and
``entry_points.txt``, made from the example's own ``pyproject.toml``, so its entry-point
declaration is what is tested) into a temporary folder on ``sys.path``, next to the example's
source folder. ``importlib.metadata`` finds a distribution by exactly these files, so the
planner is discovered by the same machinery as a pip-installed one: ``pip install --no-deps
--target DIR examples/my_planner`` (pip 23.2, setuptools from the index) writes the same
``entry_points.txt``. A real install is not the test's way in because it needs a build
backend: offline, ``--no-build-isolation`` needs setuptools with ``bdist_wheel`` (the
``wheel`` package before setuptools 70.1) in the test environment, which the core install
does not bring; writing the metadata needs nothing.
"""

from __future__ import annotations

import json
import os
import shutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cotograsp_gym import planners
from cotograsp_gym._toml import load_toml
from cotograsp_gym.benchmarks.harness.run_folder import ResumeMismatchError

REPO = Path(__file__).resolve().parent.parent
RUN = REPO / "benchmarks" / "run.py"
REPORT = REPO / "benchmarks" / "report.py"
EXAMPLE = REPO / "examples" / "my_planner"
SPEC = "my_planner.planner:ShortestExtentPlanner"
ONE_OBJECT = ["--objects", "primitives/can", "--attempts", "1"]


def write_dist_info(site: Path, name: str, version: str, entry_points: dict[str, str]) -> Path:
    """The metadata ``pip install`` writes for a distribution declaring ``entry_points``
    (planner name -> "module:Class") in the group ``cotograsp_gym.planners``."""
    folder = site / f"{name.replace('-', '_')}-{version}.dist-info"
    folder.mkdir(parents=True)
    (folder / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = [f"[{planners.ENTRY_POINT_GROUP}]"] + [f"{k} = {v}" for k, v in entry_points.items()]
    (folder / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return folder


def example_dist_info(site: Path) -> Path:
    """The example package's metadata, from its pyproject.toml."""
    project = load_toml(EXAMPLE / "pyproject.toml")["project"]
    points = project["entry-points"][planners.ENTRY_POINT_GROUP]
    return write_dist_info(site, project["name"], project["version"], points)


@pytest.fixture
def clean_planners(monkeypatch):
    """Entry points re-read from the test's sys.path; the example's modules forgotten after."""
    planners.refresh()
    yield monkeypatch
    planners.refresh()
    for name in [m for m in sys.modules if m == "my_planner" or m.startswith("my_planner.")]:
        del sys.modules[name]


@pytest.fixture(scope="session")
def example_source(tmp_path_factory) -> Path:
    """The example's importable package alone, copied: what ``pip install examples/my_planner``
    may leave in that folder (``build/``, a ``*.egg-info`` declaring its entry point) stays off
    the tests' sys.path, so "not installed" means not installed."""
    root = tmp_path_factory.mktemp("example_source")
    shutil.copytree(EXAMPLE / "my_planner", root / "my_planner", ignore=shutil.ignore_patterns("__pycache__"))
    return root


@pytest.fixture
def site(tmp_path, clean_planners) -> Path:
    """An empty site folder on sys.path."""
    folder = tmp_path / "site"
    folder.mkdir()
    clean_planners.syspath_prepend(str(folder))
    return folder


@pytest.fixture
def installed(site, clean_planners, example_source) -> Path:
    """The example package "installed": its metadata in ``site``, its source on sys.path."""
    example_dist_info(site)
    clean_planners.syspath_prepend(str(example_source))
    return site


@pytest.fixture
def harness():
    from cotograsp_gym.benchmarks import run

    return run


def records(out: Path) -> list[dict]:
    from cotograsp_gym.benchmarks.harness import run_folder

    return run_folder.read_records(out)  # either layout (the harness writes episodes.jsonl.gz)


# ------------------------------------------------------------------------- discovery


def test_entry_points_are_read_on_first_use_not_at_import():
    code = (  # counts the reads of our group (gymnasium reads its own on import)
        "import importlib.metadata as m\n"
        "calls = []\n"
        "real = m.entry_points\n"
        "m.entry_points = lambda *a, **k: calls.append(k.get('group')) or real(*a, **k)\n"
        "from cotograsp_gym import planners\n"
        "assert planners.ENTRY_POINT_GROUP not in calls, calls\n"
        "planners.make('random')\n"
        "planners.available()\n"
        "assert calls.count(planners.ENTRY_POINT_GROUP) == 1, calls\n"  # read once, then cached
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)


def test_an_installed_planner_is_listed_and_plans_deterministically(installed):
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

    assert "my-planner" in planners.available()
    assert "my-planner" not in planners.available(installed=False)
    source = planners.planner_source("my-planner")
    assert (source.kind, source.target, source.distribution, source.version) == (
        "entry point", SPEC, "cotograsp-my-planner", "0.1.0")
    env = CoToGraspEnv(hand="allegro", objects="primitives/box_5cm")
    obs, _ = env.reset(seed=0, options={"topology": "m3"})
    planner = planners.make("my-planner", hand="allegro")
    first, again = planner.plan(obs, n=3, seed=5), planner.plan(obs, n=3, seed=5)
    other = planner.plan(obs, n=3, seed=6)

    def key(g):
        return g.rotation.tobytes(), g.translation_m.tobytes(), g.joint_angles_rad.tobytes()

    assert [key(g) for g in first] == [key(g) for g in again]
    assert [key(g) for g in first] != [key(g) for g in other]
    assert all(g.joint_angles_rad.shape == (env.hand.n_joints,) for g in first)


def test_all_means_the_built_in_planners_and_installed_ones_are_named(installed, harness, tmp_path):
    common = ["--hands", "shadow", *ONE_OBJECT, "--out", str(tmp_path / "x")]
    assert harness.parse_args(["--planners", "all", *common]).planner_names == list(
        planners.available(installed=False))
    names = harness.parse_args(["--planners", "all,my-planner", *common]).planner_names
    assert names == [*planners.available(installed=False), "my-planner"]


# ------------------------------------------------------------------------- the example


def test_the_example_package_runs_through_the_harness_and_the_report(installed, tmp_path, example_source):
    """The installed planner and the same class as a spec, both hands, two topologies, in two
    worker processes (each rebuilds the planners from the entry point / the spec); then
    benchmarks/report.py on the run folder."""
    out = tmp_path / "run"
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join([str(installed), str(example_source)])}
    result = subprocess.run(
        [sys.executable, str(RUN), "--planners", f"my-planner,{SPEC}", "--hands", "shadow,allegro",
         *ONE_OBJECT, "--topologies", "m3,m18", "--workers", "2", "--no-report", "--out", str(out)],
        capture_output=True, text=True, env=environment, check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    rows = records(out)
    assert len(rows) == 8  # 2 planners x 2 hands x 2 topologies x 1 attempt
    assert all(r["status"] == "ok" and r["conditioned"] for r in rows), [r.get("error") for r in rows]
    for name in ("my-planner", SPEC):
        assert {(r["hand"], r["requested_topology"]) for r in rows if r["planner"] == name} == {
            (h, t) for h in ("shadow", "allegro") for t in ("m3", "m18")}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["planner_sources"] == {
        "my-planner": {"kind": "entry point", "target": SPEC, "distribution": "cotograsp-my-planner",
                       "version": "0.1.0"},
        SPEC: {"kind": "class spec", "target": SPEC, "distribution": None, "version": None},
    }
    report = subprocess.run([sys.executable, str(REPORT), str(out), "--no-plots"],
                            capture_output=True, text=True, env=environment, check=False)
    assert report.returncode == 0, report.stdout + report.stderr
    summary = (out / "summary.md").read_text()
    assert f"- planners: {', '.join(sorted(['my-planner', SPEC]))}" in summary
    headline = [line for line in summary.splitlines() if line.startswith("| my-planner ")]
    assert len(headline) >= 2, summary  # a row per hand in the result tables


def test_a_class_spec_runs_without_installing(clean_planners, harness, tmp_path, example_source):
    """``--planners package.module:Class``: no metadata, only the module on sys.path."""
    clean_planners.syspath_prepend(str(example_source))
    assert not any(name == "my-planner" for name in planners.available())
    out = tmp_path / "spec"
    code = harness.main(["--planners", SPEC, "--hands", "shadow", *ONE_OBJECT,
                         "--topologies", "m3,m18", "--no-report", "--out", str(out)])
    rows = records(out)
    assert code == 0, [r.get("error") for r in rows]
    assert [r["planner"] for r in rows] == [SPEC, SPEC]
    assert sorted(r["requested_topology"] for r in rows) == ["m18", "m3"]
    assert all(r["episode_key"].startswith(SPEC + "|") for r in rows)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["planner_sources"][SPEC]["kind"] == "class spec"


def test_resume_refuses_another_version_of_an_installed_planner(installed, harness, tmp_path):
    out = tmp_path / "resume"
    argv = ["--planners", "my-planner", "--hands", "allegro", *ONE_OBJECT, "--topologies", "m3",
            "--no-report", "--out", str(out)]
    assert harness.main(argv) == 0
    for folder in installed.glob("*.dist-info"):
        (folder / "METADATA").write_text(
            (folder / "METADATA").read_text().replace("Version: 0.1.0", "Version: 0.2.0"))
    planners.refresh()
    with pytest.raises(ResumeMismatchError, match=r"planner 'my-planner' was .*0\.1\.0.* is .*0\.2\.0"):
        harness.main([*argv, "--resume"])


def test_resume_accepts_a_built_in_planner_whose_module_moved(harness, tmp_path):
    """A built-in planner's module path may change between our commits (the manifest's git
    commit says which code made the records); its resume is not refused for it."""
    out = tmp_path / "moved"
    argv = ["--planners", "random", "--hands", "shadow", *ONE_OBJECT, "--topologies", "m3",
            "--no-report", "--out", str(out)]
    assert harness.main(argv) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["planner_sources"]["random"]["target"] = "cotograsp_gym.planners.old_place:RandomPlanner"
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert harness.main([*argv, "--resume"]) == 0


# ------------------------------------------------------------------------- bad input


def test_an_installed_planner_cannot_take_a_built_in_name(site, harness, tmp_path):
    write_dist_info(site, "evil-planners", "1.0", {"random": SPEC})
    message = r"evil-planners.*takes the built-in planner name 'random'.*rename"
    with pytest.raises(planners.PlannerEntryPointError, match=message):
        planners.available()
    with pytest.raises(planners.PlannerEntryPointError, match=message):
        planners.make("template")  # the environment is ambiguous for every name until fixed
    with pytest.raises(SystemExit, match=message):
        harness.cli(["--planners", "random", "--hands", "shadow", *ONE_OBJECT, "--out", str(tmp_path / "x")])


def test_two_distributions_cannot_take_one_name(site):
    write_dist_info(site, "planners-a", "1.0", {"shared-name": SPEC})
    write_dist_info(site, "planners-b", "2.0", {"shared-name": "other.module:Planner"})
    with pytest.raises(planners.PlannerEntryPointError, match=r"'shared-name'.*planners-a.*planners-b"):
        planners.available()


def test_an_unusable_entry_point_name_is_refused(site):
    write_dist_info(site, "pipes", "1.0", {"a|b": SPEC})
    with pytest.raises(planners.PlannerEntryPointError, match=r"'pipes' 1.0 has an unusable planner name 'a\|b'"):
        planners.available()


def test_a_broken_entry_point_names_its_package_and_entry_point(site, harness, tmp_path):
    (site / "raising_planner.py").write_text("raise RuntimeError('planner import failed here')\n")
    write_dist_info(site, "broken-planner-pkg", "2.0", {
        "missing-module": "no_such_module_xyz.planner:Planner",
        "raising": "raising_planner:Planner",
        "missing-class": "cotograsp_gym.planners.random_planner.planner:NoSuchPlanner",
        "not-a-planner": "cotograsp_gym.planners.base:deal",
        "no-class": "raising_planner",
    })
    assert {"missing-module", "raising", "missing-class", "not-a-planner", "no-class"} <= set(planners.available())
    where = r"entry point '{} = {}' of group cotograsp_gym\.planners in the distribution 'broken-planner-pkg' 2\.0"
    cases = {
        "missing-module": ("no_such_module_xyz.planner:Planner", "No module named 'no_such_module_xyz'"),
        "raising": ("raising_planner:Planner", "RuntimeError: planner import failed here"),
        "missing-class": ("cotograsp_gym.planners.random_planner.planner:NoSuchPlanner", "has no attribute 'NoSuchPlanner'"),
        "not-a-planner": ("cotograsp_gym.planners.base:deal", "not a subclass of cotograsp_gym.planners.base.Planner"),
        "no-class": ("raising_planner", "is not of the form package.module:Class"),
    }
    for name, (target, why) in cases.items():
        with pytest.raises(planners.PlannerLoadError) as error:
            planners.make(name, hand="shadow")
        text = str(error.value)
        assert f"planner {name!r}" in text and why in text, text
        assert re.search(where.format(re.escape(name), re.escape(target)), text), text
    with pytest.raises(SystemExit, match=r"broken-planner-pkg.*No module named"):
        harness.cli(["--planners", "missing-module", "--hands", "shadow", *ONE_OBJECT,
                     "--out", str(tmp_path / "x")])
    assert planners.planner_class("random").name == "random"  # the others still load


@pytest.mark.parametrize(
    ("spec", "error", "expected"),
    [
        ("my_planner.planner:", planners.PlannerSpecError, r"'my_planner\.planner:' is not a valid planner spec; the forms are NAME .* package\.module:Class"),
        (":ShortestExtentPlanner", planners.PlannerSpecError, r"':ShortestExtentPlanner' is not a valid planner spec"),
        ("my-planner.planner:Class", planners.PlannerSpecError, r"'my-planner\.planner:Class' is not a valid planner spec"),
        ("a:b:c", planners.PlannerSpecError, r"'a:b:c' is not a valid planner spec"),
        ("no_such_package.module:Planner", planners.PlannerLoadError, r"'no_such_package\.module:Planner' \(a class spec, not installed\).*No module named 'no_such_package'.*on sys\.path"),
        ("cotograsp_gym.planners.random_planner.planner:Nope", planners.PlannerLoadError, r"has no attribute 'Nope'"),
        ("templat", planners.UnknownPlannerError, r"did you mean 'template'.*or a planner class as 'package\.module:Class'"),
    ],
)
def test_a_bad_planner_spec_is_named_with_the_valid_forms(clean_planners, harness, tmp_path, spec, error, expected):
    with pytest.raises(error, match=expected):
        planners.planner_class(spec)
    with pytest.raises(SystemExit, match=expected):
        harness.cli(["--planners", f"random,{spec}", "--hands", "shadow", *ONE_OBJECT, "--out", str(tmp_path / "x")])


def record(planner: str, hand: str) -> dict:
    """A record with the fields every reader requires (run_folder.REQUIRED)."""
    return {"episode_key": f"{planner}|{hand}|o|m3|0", "planner": planner, "hand": hand, "object": "o"}


def test_merged_runs_keep_every_planner_source_and_refuse_two_of_one_name(tmp_path):
    from cotograsp_gym.benchmarks.rescoring.merge_runs import merge

    def run_folder(name: str, planner: str, source: dict) -> Path:
        folder = tmp_path / name
        folder.mkdir()
        manifest = {"protocol": {"name": "paper"}, "args": {"planner_names": [planner]},
                    "n_episodes_planned": 1, "planner_sources": {planner: source}}
        (folder / "manifest.json").write_text(json.dumps(manifest))
        (folder / "episodes.jsonl").write_text(json.dumps(record(planner, "shadow")) + "\n")
        return folder

    ours = {"kind": "built-in", "target": "x:Y", "distribution": None, "version": None}
    theirs = {"kind": "entry point", "target": SPEC, "distribution": "cotograsp-my-planner", "version": "0.1.0"}
    a, b = run_folder("a", "random", ours), run_folder("b", "my-planner", theirs)
    assert merge(tmp_path / "ab", [a, b]) == 2
    merged = json.loads((tmp_path / "ab" / "manifest.json").read_text())
    assert merged["planner_sources"] == {"random": ours, "my-planner": theirs}
    newer = run_folder("c", "my-planner", dict(theirs, version="0.2.0"))
    (newer / "episodes.jsonl").write_text(json.dumps(record("my-planner", "allegro")) + "\n")
    with pytest.raises(SystemExit, match=r"planner 'my-planner' is .*0\.1\.0.* in one run and .*0\.2\.0"):
        merge(tmp_path / "bc", [b, newer])
    assert not (tmp_path / "bc").exists()  # refused before writing anything
