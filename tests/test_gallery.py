"""The grasp gallery (benchmarks/reporting/gallery.py): which grasp each cell shows, and a contact sheet
re-simulated from records (rendering in a subprocess with MUJOCO_GL=egl, skipped without EGL)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cotograsp_gym.benchmarks.reporting import gallery
from cotograsp_gym.records import EpisodeRecord

ROOT = Path(__file__).resolve().parent.parent
HANDMADE = Path(__file__).resolve().parent / "data" / "handmade_grasps.json"


def _reference(name: str) -> dict:
    return next(g for g in json.loads(HANDMADE.read_text())["grasps"] if g["name"] == name)


def _record(name: str, requested: str | None, attempt: int, *, success: bool, label: str, tversky: float,
            planner: str = "template") -> dict:
    grasp = _reference(name)
    return EpisodeRecord(
        episode_key=f"{planner}|{grasp['hand']}|{grasp['object']}|{requested or '-'}|{attempt}",
        planner=planner, conditioned=requested is not None, hand=grasp["hand"], n_templates=21,
        object=grasp["object"], requested_topology=requested, attempt=attempt, seed=attempt,
        protocol="paper", squeeze_rule=None, is_success=success, topology_label=label,
        topology_match=bool(success and label == requested), tversky=tversky,
        grasp={k: grasp[k] for k in ("rotation", "translation_m", "joint_angles_rad")},
    ).to_json_dict()


def records() -> list[dict]:
    return [
        _record("shadow_can_power", "m21", 0, success=True, label="m21", tversky=0.78),  # compliant
        _record("shadow_can_power", "m21", 1, success=True, label="m21", tversky=0.60),  # worse score
        _record("shadow_box_3cm_pinch", "m2", 0, success=True, label="m12", tversky=0.40),  # best attempt
        _record("shadow_can_power", "m2", 1, success=False, label="none", tversky=0.90),  # failed
        {**_record("shadow_can_power", "m6", 0, success=False, label="none", tversky=0.0),
         "status": "planner_error", "grasp": None},  # no grasp: no cell
        _record("shadow_can_power", None, 0, success=True, label="m21", tversky=0.0, planner="dfc"),
    ]


def test_picks_one_grasp_per_topology():
    picks = {(p.planner, p.topology): p for p in gallery.pick_grasps(records())}
    assert set(picks) == {("template", "m2"), ("template", "m21"), ("dfc", "m21")}
    m21 = picks[("template", "m21")]
    assert m21.kind == "compliant" and m21.episode_key.endswith("m21|0")
    m2 = picks[("template", "m2")]  # no compliant success: the success beats a better score
    assert m2.kind == "best attempt" and m2.episode_key.endswith("m2|0") and m2.effective == "m12"
    assert picks[("dfc", "m21")].requested == "-"  # unconditioned: one cell per achieved label
    assert [p.topology for p in gallery.pick_grasps(records(), ["m2"])] == ["m2"]


SCRIPT = """
import json, sys
from pathlib import Path
from cotograsp_gym.benchmarks.reporting import gallery
records = json.loads(Path(sys.argv[1]).read_text())
for path in gallery.write_gallery(sys.argv[2], records, planners=["template"], topologies=["m21"]):
    print(path)
import matplotlib  # another figure of the process changed the defaults: the sheet must not change
matplotlib.rcParams["font.size"] = 20
again = Path(sys.argv[2]) / "again"
again.mkdir()
gallery.write_gallery(again, records, planners=["template"], topologies=["m21"])
"""


def test_gallery_writes_a_resimulated_contact_sheet(tmp_path):
    source = tmp_path / "records.json"
    source.write_text(json.dumps(records()))
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(source), str(tmp_path)], capture_output=True, text=True, env=env,
        check=False,
        cwd=tmp_path,
    )
    if result.returncode != 0 and "EGL" in result.stderr and "gl" in result.stderr.lower():
        pytest.skip(f"no EGL on this machine: {result.stderr.splitlines()[-1]}")
    assert result.returncode == 0, result.stderr
    sheet = tmp_path / "gallery_template_shadow.png"
    assert sheet.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "again" / sheet.name).read_bytes() == sheet.read_bytes()  # deterministic
    (pick,) = json.loads((tmp_path / "gallery.json").read_text())["picks"]
    assert pick["kind"] == "compliant" and pick["topology"] == "m21"
    assert pick["resimulated"]["is_success"] and pick["resimulated"]["topology_label"] == "m21"


def test_gallery_keeps_only_the_protocols_asked_for(tmp_path):
    # every fixture record is of the paper protocol: asking for bench picks nothing (and
    # renders nothing, so no GL is needed)
    paths = gallery.write_gallery(tmp_path, records(), protocols=["bench"])
    assert [p.name for p in paths] == ["gallery.json"]
    assert json.loads((tmp_path / "gallery.json").read_text())["picks"] == []
