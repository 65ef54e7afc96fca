"""Robot export (``cotograsp_gym/grasp_files/robot_export.py``): the waypoints are what the lift
runs, a file round trip replays to the same verdict on both hands, every kind of damage is
refused naming its field, and the ``export`` command writes a file that reads back."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cotograsp_gym.__main__ import main as cli
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.grasp_files.robot_export import (
    FORMAT_NAME,
    WAYPOINTS,
    RobotExportError,
    export_grasp,
    read_robot_export,
    replay_export,
    replayed_grasp,
    verdict_of,
    write_robot_export,
)
from cotograsp_gym.hands.spec import load_hand
from cotograsp_gym.objects.sets import get_object
from cotograsp_gym.sim.lift import LiftTest
from cotograsp_gym.sim.protocols import get_protocol
from cotograsp_gym.sim.shake import rotation_to_quat
from cotograsp_gym.validation import InvalidArgumentError

LIFT = get_protocol("lift")
HANDMADE = Path(__file__).parent / "data" / "handmade_grasps.json"
# the handmade grasps under lift (tests/test_lift.py): the Shadow wrap lifts the can, the
# Allegro wrap's fingers sweep through the table on the way
CASES = {"shadow_can_power": None, "allegro_can_power": "table_collision", "shadow_own_targets": None}


def _case(name: str) -> tuple[dict, Grasp]:
    """A handmade grasp; ``shadow_own_targets`` is the Shadow wrap carrying its own pregrasp
    (the open joints the file was made from) and squeeze (the closing targets) targets."""
    own = name == "shadow_own_targets"
    entry = next(g for g in json.loads(HANDMADE.read_text())["grasps"]
                 if g["name"] == ("shadow_can_power" if own else name))
    grasp = Grasp(np.array(entry["rotation"]), np.array(entry["translation_m"]), np.array(entry["joint_angles_rad"]))
    if own:
        grasp = grasp.with_targets(entry["open_joint_angles_rad"], entry["target_joint_angles_rad"])
    return entry, grasp


@pytest.fixture(scope="module")
def made():
    """Per case: (lift test, grasp, the original's result, the export)."""
    out = {}
    for name in CASES:
        entry, grasp = _case(name)
        test = LiftTest(load_hand(entry["hand"]), get_object(entry["object"]), "lift")
        out[name] = (test, grasp, test.run(grasp), export_grasp(test.hand, test.obj, grasp))
    return out


def _poses(waypoint: dict, frame: str) -> tuple[np.ndarray, np.ndarray]:
    pose = waypoint[f"palm_in_{frame}"]
    return np.array(pose["position_m"]), np.array(pose["rotation"])


# ---------------------------------------------------------------- round trip


@pytest.mark.parametrize("name", list(CASES))
def test_round_trip_replays_to_the_same_verdict(made, name, tmp_path):
    test, grasp, original, export = made[name]
    assert original.failure_reason == CASES[name]
    assert export["verdict"] == verdict_of(original, "lift")
    back = read_robot_export(write_robot_export(tmp_path / "export.json", export))
    assert back == json.loads(json.dumps(export))
    replayed = replay_export(back)
    assert replayed.success == original.success
    assert replayed.failure_reason == original.failure_reason
    np.testing.assert_array_equal(replayed.displacement_m, original.displacement_m)  # the same slip, bit for bit
    # the replayed grasp's approach start and lift top are the file's
    again = replayed_grasp(back)
    np.testing.assert_array_equal(back["waypoints"][0]["palm_in_object"]["position_m"],
                                  test.pregrasp_palm_position_m(again))
    np.testing.assert_array_equal(back["waypoints"][3]["palm_in_object"]["position_m"],
                                  test.lift_palm_position_m(again))
    np.testing.assert_array_equal(again.rotation, grasp.rotation)
    np.testing.assert_array_equal(again.translation_m, grasp.translation_m)


def test_the_joint_targets_are_the_simulations(made):
    for name, (test, grasp, _, export) in made.items():
        hand = test.hand
        targets = dict(zip(("pregrasp", "grasp", "squeeze"), test.joint_targets(grasp)))
        targets["lift"] = targets["squeeze"]
        model_joints = {joint.name for joint in hand.source_spec().joints}
        for waypoint in export["waypoints"]:
            joints = waypoint["joint_targets_rad"]
            assert list(joints) == list(hand.joint_names) and set(joints) <= model_joints, name
            np.testing.assert_array_equal(list(joints.values()), targets[waypoint["name"]])
    _, grasp = _case("shadow_own_targets")
    hand = load_hand("shadow")
    own = made["shadow_own_targets"][3]["waypoints"]
    for index, given in ((0, grasp.pregrasp_joints_rad), (2, grasp.squeeze_joints_rad)):
        np.testing.assert_array_equal(list(own[index]["joint_targets_rad"].values()),
                                      np.clip(given, hand.joint_lower_rad, hand.joint_upper_rad))


@pytest.mark.parametrize("name", ["shadow_can_power", "allegro_can_power"])
def test_waypoint_geometry(made, name):
    test, grasp, _, export = made[name]
    pose = export["object"]["pose_in_table"]
    turn, shift = np.array(pose["rotation"]), np.array(pose["position_m"])
    np.testing.assert_array_equal(turn, test.placement.object_to_table_pose[:3, :3])
    np.testing.assert_array_equal(shift, test.placement.object_to_table_pose[:3, 3])
    np.testing.assert_array_equal(export["object"]["table_plane"]["normal"], test.placement.up)
    waypoints = export["waypoints"]
    assert [w["name"] for w in waypoints] == list(WAYPOINTS)
    for waypoint in waypoints:  # the two frames agree through object_to_table_pose
        position, rotation = _poses(waypoint, "object")
        table_position, table_rotation = _poses(waypoint, "table")
        np.testing.assert_allclose(table_position, turn @ position + shift, atol=1e-12)
        np.testing.assert_allclose(table_rotation, turn @ rotation, atol=1e-12)
        np.testing.assert_array_equal(waypoint["palm_in_object"]["quaternion_wxyz"], rotation_to_quat(rotation))
    start, at, squeezed, top = (_poses(w, "object")[0] for w in waypoints)
    direction = np.array(export["approach_direction"]["object"])
    np.testing.assert_allclose(direction, (at - start) / np.linalg.norm(at - start), atol=1e-12)
    assert np.linalg.norm(at - start) == pytest.approx(LIFT.approach_distance_m, abs=1e-12)
    np.testing.assert_allclose(export["approach_direction"]["table"], turn @ direction, atol=1e-12)
    np.testing.assert_array_equal(at, grasp.translation_m)
    np.testing.assert_array_equal(squeezed, at)
    np.testing.assert_allclose(top - at, LIFT.lift_height_m * test.placement.up, atol=1e-12)
    rise = _poses(waypoints[3], "table")[0] - _poses(waypoints[1], "table")[0]
    np.testing.assert_allclose(rise, [0.0, 0.0, LIFT.lift_height_m], atol=1e-12)  # straight up from the table
    segments = [(s["name"], s["moves"], s["duration_s"]) for w in waypoints for s in w["segments"]]
    assert segments == [("approach", "palm", 1.0), ("close", "joints", 0.4), ("squeeze", "joints", 0.4),
                        ("lift", "palm", 1.5)]
    assert [w["hold_s"] for w in waypoints] == [0.0, 0.0, 0.0, LIFT.hold_s]


def test_a_shake_protocol_has_no_waypoints():
    _, grasp = _case("allegro_can_power")
    with pytest.raises(InvalidArgumentError, match="'paper' is a shake protocol.*lift"):
        export_grasp("allegro", "primitives/can", grasp, "paper")


# ---------------------------------------------------------------- damaged files


def _set(path: str, value):
    """An edit that sets the field at a dotted path (``waypoints[1].hold_s``)."""
    def edit(export):
        *parents, last = path.replace("[", ".").replace("]", "").split(".")
        node = export
        for key in parents:
            node = node[int(key)] if key.isdigit() else node[key]
        node[int(last) if last.isdigit() else last] = value
    return edit


def _drop(key: str):
    return lambda export: export.pop(key)


def _rename_joint(export):
    joints = export["waypoints"][1]["joint_targets_rad"]
    joints["ffj9"] = joints.pop("ffj0")


def _drop_joint(export):
    export["waypoints"][2]["joint_targets_rad"].pop("thj3")


def _scale_rotation(export):
    rotation = export["waypoints"][1]["palm_in_object"]["rotation"]
    rotation[0] = [2.0 * v for v in rotation[0]]


def _shift_table_pose(export):
    export["waypoints"][2]["palm_in_table"]["position_m"][0] += 0.01


def _other_quaternion(export):
    export["waypoints"][0]["palm_in_table"]["quaternion_wxyz"] = [1.0, 0.0, 0.0, 0.0]


def _lower_lift(export):  # both frames moved together: only the lift's height is wrong
    for frame in ("palm_in_object", "palm_in_table"):
        export["waypoints"][3][frame]["position_m"][2] -= 0.05


DAMAGE = {
    "missing key": (_drop("waypoints"), r"lacks \['waypoints'\]"),
    "wrong format": (_set("format", "cotograsp-grasps"), r"field 'format'.*is not 'cotograsp-gym/robot-waypoints'"),
    "wrong version": (_set("version", 2), r"field 'version': version 2 is not supported; valid: 1"),
    "unknown key": (_set("colour", "red"), r"unknown keys \['colour'\]; valid keys: format, version"),
    "unknown hand": (_set("hand", "alegro"), r"field 'hand': unknown hand 'alegro'.*did you mean 'allegro'"),
    "wrong palm body": (_set("palm_body", "robot0:palm"), r"field 'palm_body'.*valid: 'palm'"),
    "unknown joint": (_rename_joint, r"waypoints\[1\].joint_targets_rad': unknown joint names \['ffj9'\] "
                                     r"for hand allegro; valid: ffj0"),
    "missing joint": (_drop_joint, r"waypoints\[2\].joint_targets_rad': hand allegro joints \['thj3'\] have no"),
    "NaN joint": (_set("waypoints[1].joint_targets_rad.ffj1", float("nan")),
                  r"'waypoints\[1\].joint_targets_rad.ffj1': must be finite, got nan"),
    "infinite position": (_set("waypoints[0].palm_in_object.position_m", [0.1, math.inf, 0.0]),
                          r"'waypoints\[0\].palm_in_object.position_m': must be finite; NaN or inf at indices \[1\]"),
    "joint beyond its limit": (_set("waypoints[2].joint_targets_rad.ffj1", 3.0),
                               r"'waypoints\[2\].joint_targets_rad.ffj1': 3.0 rad is outside the joint's limits"),
    "string number": (_set("protocol.hold_s", "3"), r"'protocol.hold_s': must be a real number, got '3'"),
    "bool number": (_set("object.table_plane.height_m", True), r"'object.table_plane.height_m': must be a real"),
    "wrong shape": (_set("waypoints[1].palm_in_object.position_m", [0.0, 0.0]),
                    r"'waypoints\[1\].palm_in_object.position_m': must have shape \(3,\), got \(2,\)"),
    "wrong matrix shape": (_set("object.pose_in_table.rotation", [[1.0, 0.0], [0.0, 1.0]]),
                           r"'object.pose_in_table.rotation': must have shape \(3, 3\), got \(2, 2\)"),
    "not a rotation": (_scale_rotation, r"'waypoints\[1\].palm_in_object.rotation': matrix .* is not a proper rotation"),
    "not a unit quaternion": (_set("waypoints[1].palm_in_table.quaternion_wxyz", [0.5, 0.5, 0.5, 0.0]),
                              r"quaternion_wxyz': quaternion \[w x y z\] \[0.5, 0.5, 0.5, 0.0\] has norm 0.866025"),
    "another rotation's quaternion": (_other_quaternion, r"waypoints\[0\].palm_in_table.quaternion_wxyz': quaternion "
                                                         r"\[w x y z\] \[1.0, 0.0, 0.0, 0.0\] is not the rotation"),
    "frames disagree": (_shift_table_pose, r"waypoints\[2\].palm_in_table.position_m'.* is not "
                                           r"object.pose_in_table applied to palm_in_object"),
    "lift not lift_height_m up": (_lower_lift, r"waypoints\[3\].palm_in_object.position_m'.*lift_height_m above"),
    "waypoints out of order": (_set("waypoints[1].name", "squeeze"), r"'waypoints\[1\].name': 'squeeze' is not "
                                                                     r"valid; valid: 'grasp'"),
    "segment missing": (_set("waypoints[1].segments", []), r"'waypoints\[1\].segments': must be a list of 2 "
                                                           r"segments \(approach, close\)"),
    "negative duration": (_set("waypoints[3].segments[0].duration_s", -1.5),
                          r"'waypoints\[3\].segments\[0\].duration_s': must be >= 0"),
    "success with a reason": (_set("verdict.success", True), r"'verdict.failure_reason': 'table_collision' does "
                                                              r"not go with success True"),
}


@pytest.fixture(scope="module")
def allegro_export(made) -> dict:
    return made["allegro_can_power"][3]


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_damaged_files_are_refused_naming_the_field(allegro_export, tmp_path, kind):
    edit, message = DAMAGE[kind]
    export = copy.deepcopy(allegro_export)
    edit(export)
    path = tmp_path / "damaged.json"
    path.write_text(json.dumps(export))  # NaN and Infinity as Python's json writes them
    with pytest.raises(RobotExportError, match=message) as caught:
        read_robot_export(path)
    assert str(path) in str(caught.value)


@pytest.mark.parametrize("text, message", [
    ('{"format": 1, "format": 2}', r"not a strict JSON object \(keys \['format'\] appear more than once"),
    ('{"format": "cotograsp-gym/robot-waypoints", ', r"not a strict JSON object \(Expecting"),
    ("[1, 2]", r"must be a JSON object with keys format, version"),
])
def test_text_that_is_not_one_json_object_is_refused(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(RobotExportError, match=message):
        read_robot_export(path)


def test_replay_refuses_waypoints_the_simulator_would_not_run(allegro_export):
    """A file that reads (each part well-formed and in agreement) but is not what the lift
    runs for its grasp: another protocol version, a lift that does not hold the squeeze."""
    longer = copy.deepcopy(allegro_export)
    longer["protocol"]["hold_s"] = 5.0
    with pytest.raises(RobotExportError, match=r"'protocol.hold_s': 5.0 is not what the simulator runs.*3.0"):
        replay_export(longer)
    loose = copy.deepcopy(allegro_export)
    loose["waypoints"][3]["joint_targets_rad"]["ffj1"] -= 0.1
    with pytest.raises(RobotExportError, match=r"'waypoints\[3\].joint_targets_rad.ffj1'.*not what the simulator"):
        replay_export(loose)
    with pytest.raises(RobotExportError, match=r"'object.id': 'primitives/can' is not the object given"):
        replay_export(allegro_export, get_object("primitives/box_3cm"))


# ---------------------------------------------------------------- the command


def test_the_export_command_writes_a_file_that_reads_back(tmp_path, capsys):
    entry, grasp = _case("allegro_can_power")
    grasp_file = tmp_path / "grasp.json"
    grasp_file.write_text(json.dumps(grasp.to_record()))
    out = tmp_path / "export.json"
    assert cli(["export", "--hand", "allegro", "--object", "primitives/can", "--grasp", str(grasp_file),
                "--out", str(out)]) == 0
    assert "failure under lift: table_collision" in capsys.readouterr().out
    export = read_robot_export(out)
    assert export["format"] == FORMAT_NAME and export["verdict"]["failure_reason"] == "table_collision"
    assert replayed_grasp(export).allclose(Grasp(grasp.rotation, grasp.translation_m, grasp.joint_angles_rad,
                                                 *(list(export["waypoints"][i]["joint_targets_rad"].values())
                                                   for i in (0, 2))))


def test_the_export_command_reads_a_run_folder_record(tmp_path, capsys):
    _, grasp = _case("allegro_can_power")
    record = {"episode_key": "handmade|allegro|primitives/can|m21|0", "planner": "handmade", "hand": "allegro",
              "object": "primitives/can", "protocol": "paper", "is_success": True, "failure_reason": None,
              "displacement_m": 0.0009, "status": "ok", "grasp": grasp.to_record()}
    run = tmp_path / "run"
    run.mkdir()
    (run / "episodes.jsonl").write_text(json.dumps(record) + "\n")
    out = tmp_path / "from_run.json"
    assert cli(["export", "--run", str(run), "--episode-key", record["episode_key"], "--no-score",
                "--out", str(out)]) == 0
    assert "not scored" in capsys.readouterr().out
    export = read_robot_export(out)
    assert export["verdict"] is None
    assert export["source"] == {"run": str(run), "episode_key": record["episode_key"], "planner": "handmade",
                                "protocol": "paper", "success": True, "failure_reason": None,
                                "displacement_m": 0.0009}
    with pytest.raises(SystemExit, match=r"no record with episode_key 'handmade\|allegro\|primitives/can\|m21\|1'"
                                         r" \(1 records\); close: 'handmade"):
        cli(["export", "--run", str(run), "--episode-key", "handmade|allegro|primitives/can|m21|1",
             "--out", str(out)])
    with pytest.raises(SystemExit):  # argparse: one mode or the other
        cli(["export", "--run", str(run), "--hand", "allegro", "--episode-key", "x", "--out", str(out)])
    assert "goes with the other mode" in capsys.readouterr().err
