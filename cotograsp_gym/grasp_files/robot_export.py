"""Robot export: a grasp as the waypoints of the ``lift`` protocol, in a versioned JSON file a
robot stack can consume, and its replay in the simulator (``docs/robot_export.md``).

The ``lift`` protocol (:mod:`cotograsp_gym.sim.lift`, docs/sources.md#paper-real-world) is
the paper's tabletop execution: the palm starts ``approach_distance_m`` back along its
normal with the fingers at the pregrasp targets, moves in a straight line to the grasp,
the fingers close to the planned joints and squeeze, the palm lifts ``lift_height_m`` along
the table normal and holds. :func:`export_grasp` writes down what the simulator runs for one
grasp, from the simulator's own computation (:class:`~cotograsp_gym.sim.lift.LiftTest`: its
approach start, lift top, joint targets and table placement; MuJoCo's quaternions), as a
JSON object ``cotograsp-gym/robot-waypoints`` version 1:

- ``hand``, ``palm_body``, ``palm_normal``, ``frame``: every palm pose is the pose of the hand
  MJCF's palm body frame (``frame`` = ``"palm_body"``);
- ``object``: its id, its resting pose on the table (``pose_in_table``: the object frame in
  the table frame, :attr:`~cotograsp_gym.sim.table.TablePlacement.object_to_table_pose`) and
  the table plane in the object frame;
- ``protocol``: the lift's name and numbers; ``approach_direction``: the unit vector the palm
  moves along from the pregrasp to the grasp, in both frames;
- ``waypoints``: ``pregrasp``, ``grasp``, ``squeeze``, ``lift``, each with the palm pose in
  the object and the table frame, joint targets by MJCF joint name (radians), the segments
  that lead to it (name, what moves linearly, seconds) and the seconds held still after it;
- ``verdict``: the lift's verdict of the grasp where it was scored (None otherwise),
  ``source``: where the grasp came from (optional), ``written_by``: package versions.

:func:`read_robot_export` reads a file strictly: JSON only (NaN, infinities and repeated keys
refused), every key known and present, every number finite and of its shape, rotations
proper, quaternions their rotation's, both frames and the table plane in agreement, joint
names the hand's and within its limits; each problem is a :class:`RobotExportError` naming
the file, the field, the bad value and what is valid. :func:`replayed_grasp` turns a file back
into the :class:`~cotograsp_gym.grasp.Grasp` it was made from (its planner targets are the
file's pregrasp and squeeze), and :func:`replay_export` scores it after checking that the
file's waypoints are what the lift runs for it: the same verdict as the original grasp.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym import __version__
from cotograsp_gym.errors import UnknownHandError
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.grasp_files.format import (
    QUATERNION_NORM_TOLERANCE,
    ROTATION_MATRIX_TOLERANCE,
    GraspFileError,
    quaternion_to_matrix,
    rotation_errors,
)
from cotograsp_gym.hands.spec import available_hands, load_hand
from cotograsp_gym.objects.sets import get_object
from cotograsp_gym.sim.lift import LiftTest
from cotograsp_gym.sim.protocols import PROTOCOLS, LiftProtocol, get_protocol
from cotograsp_gym.sim.shake import rotation_to_quat
from cotograsp_gym.validation import InvalidArgumentError, real, real_array

FORMAT_NAME = "cotograsp-gym/robot-waypoints"
FORMAT_VERSION = 1
# Every palm pose of the file is the pose of the hand MJCF's palm body frame (HandSpec.palm_body).
FRAME = "palm_body"
WAYPOINTS = ("pregrasp", "grasp", "squeeze", "lift")
# The segments that lead to each waypoint, in order, with what moves linearly over each (the
# other is held): LiftTest's approach (palm), close and squeeze (joint targets), lift (palm).
SEGMENTS = {
    "pregrasp": (),
    "grasp": (("approach", "palm"), ("close", "joints")),
    "squeeze": (("squeeze", "joints"),),
    "lift": (("lift", "palm"),),
}
KEYS = ("format", "version", "hand", "palm_body", "palm_normal", "frame", "object", "protocol",
        "approach_direction", "waypoints", "verdict", "source", "written_by")
OPTIONAL_KEYS = ("source",)
OBJECT_KEYS = ("id", "pose_in_table", "table_plane")
PLANE_KEYS = ("normal", "height_m")
POSE_KEYS = ("position_m", "rotation", "quaternion_wxyz")
PROTOCOL_KEYS = ("name", "timestep_s", "approach_distance_m", "approach_speed_m_s", "close_s", "squeeze_s",
                 "lift_height_m", "lift_speed_m_s", "hold_s")
DIRECTION_KEYS = ("object", "table")
WAYPOINT_KEYS = ("name", "palm_in_object", "palm_in_table", "joint_targets_rad", "segments", "hold_s")
SEGMENT_KEYS = ("name", "moves", "duration_s")
VERDICT_KEYS = ("protocol", "success", "failure_reason", "displacement_m")
# Ours: how far two numbers that say the same thing may differ (the palm in the two frames,
# a quaternion and its matrix, a waypoint and what the lift runs): Grasp's rotation tolerance,
# 1e-6 (a micrometre for positions). An export written here agrees to float rounding.
AGREEMENT_TOLERANCE = ROTATION_MATRIX_TOLERANCE


class RobotExportError(GraspFileError):
    """A robot export that cannot be read or replayed: names the file, the field (a path such
    as ``waypoints[1].joint_targets_rad``) and the problem, with the bad value and what is
    valid."""


# ------------------------------------------------------------------------- writing


def _pose(position_m: NDArray[np.float64], rotation: NDArray[np.float64]) -> dict[str, list]:
    """A pose as written: position, matrix (columns = the frame's axes) and MuJoCo's quaternion."""
    return {"position_m": np.asarray(position_m, np.float64).tolist(), "rotation": np.asarray(rotation).tolist(),
            "quaternion_wxyz": rotation_to_quat(rotation).tolist()}


def _lift_protocol(protocol) -> LiftProtocol:
    found = get_protocol(protocol)
    if not isinstance(found, LiftProtocol):
        lifts = [name for name, p in PROTOCOLS.items() if isinstance(p, LiftProtocol)]
        raise InvalidArgumentError(f"protocol {found.name!r} is a shake protocol; the export's waypoints are a "
                                   f"lift's: give one of {', '.join(lifts)}")
    return found


def _protocol_section(protocol) -> dict[str, Any]:
    return {"name": protocol.name, "timestep_s": protocol.physics.timestep_s,
            **{key: getattr(protocol, key) for key in PROTOCOL_KEYS[2:]}}


def _durations_s(protocol) -> dict[str, float]:
    """Seconds of each stage as the simulator runs it: whole steps of ``timestep_s``."""
    stages = {"approach": protocol.approach_s, "close": protocol.close_s, "squeeze": protocol.squeeze_s,
              "lift": protocol.lift_s, "hold": protocol.hold_s}
    return {name: protocol.steps(seconds) * protocol.physics.timestep_s for name, seconds in stages.items()}


def verdict_of(result, protocol: str) -> dict[str, Any]:
    """The ``verdict`` section of a :class:`~cotograsp_gym.sim.verdict.ShakeResult` of the
    lift: success, failure reason and the worst slip in the palm frame (None where the grasp
    failed before the lift)."""
    slip = np.asarray(result.displacement_m, np.float64).reshape(-1)
    slip_m = float(slip[0]) if slip.size and np.isfinite(slip[0]) else None
    return {"protocol": protocol, "success": bool(result.success), "failure_reason": result.failure_reason,
            "displacement_m": slip_m}


def _waypoints(test, grasp: Grasp) -> tuple[dict[str, Any], dict[str, Any]]:
    """The object section and what follows it (protocol, direction, waypoints) of ``grasp``
    under the lift test ``test``."""
    hand, placement, protocol = test.hand, test.placement, test.protocol
    to_table = placement.object_to_table_pose
    turn, shift = to_table[:3, :3], to_table[:3, 3]
    pregrasp, planned, squeeze = test.joint_targets(grasp)
    rotation, grasp_m = grasp.rotation, grasp.translation_m
    positions = {"pregrasp": test.pregrasp_palm_position_m(grasp), "grasp": grasp_m, "squeeze": grasp_m,
                 "lift": test.lift_palm_position_m(grasp)}
    joints = {"pregrasp": pregrasp, "grasp": planned, "squeeze": squeeze, "lift": squeeze}
    seconds = _durations_s(protocol)
    waypoints = []
    for name in WAYPOINTS:
        waypoints.append({
            "name": name,
            "palm_in_object": _pose(positions[name], rotation),
            "palm_in_table": _pose(turn @ positions[name] + shift, turn @ rotation),
            "joint_targets_rad": {joint: float(q) for joint, q in zip(hand.joint_names, joints[name])},
            "segments": [{"name": segment, "moves": moves, "duration_s": seconds[segment]}
                         for segment, moves in SEGMENTS[name]],
            "hold_s": seconds["hold"] if name == "lift" else 0.0,
        })
    direction = rotation @ hand.palm_normal  # LiftTest.pregrasp_palm_position_m's approach axis
    obj = {"id": test.obj.id, "pose_in_table": _pose(shift, turn),
           "table_plane": {"normal": placement.up.tolist(), "height_m": float(placement.height_m)}}
    rest = {"protocol": _protocol_section(protocol),
            "approach_direction": {"object": direction.tolist(), "table": (turn @ direction).tolist()},
            "waypoints": waypoints}
    return obj, rest


def export_grasp(hand, obj, grasp: Grasp, protocol="lift", *, score: bool = True,
                 source: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The robot export of one grasp: the waypoints the lift protocol runs for it.

    Args:
        hand: a :class:`~cotograsp_gym.hands.spec.HandSpec` or a hand id.
        obj: an :class:`~cotograsp_gym.objects.spec.ObjectSpec` or a registered object id;
            the grasp is in its frame (as every grasp the env scores).
        grasp: the grasp (its own pregrasp / squeeze targets are used where it has them, the
            protocol's squeeze rule makes them otherwise, as in the simulation).
        protocol: a lift protocol (name or :class:`~cotograsp_gym.sim.protocols.LiftProtocol`).
        score: score the grasp under ``protocol`` here and keep its verdict (else ``verdict``
            is None).
        source: where the grasp came from (a JSON object of plain values), kept as ``source``.

    Returns:
        The export as a JSON-ready dict (the module docstring; ``docs/robot_export.md``).

    Raises:
        InvalidArgumentError: a shake protocol, a grasp that is not a Grasp, or a ``source``
            that is not a JSON object.
    """
    return _export(_lift_test(hand, obj, protocol), grasp, score=score, source=source)


def _export(test, grasp: Grasp, *, score: bool, source: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """:func:`export_grasp` on the lift test ``test`` of the hand and object."""
    if not isinstance(grasp, Grasp):
        raise InvalidArgumentError(f"grasp must be a cotograsp_gym.Grasp, got {type(grasp).__name__}")
    if source is not None and not isinstance(source, Mapping):
        raise InvalidArgumentError(f"source must be a JSON object (a dict) or None, got {_shown(source)}")
    section, rest = _waypoints(test, grasp)
    export = {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "hand": test.hand.id, "palm_body": test.hand.palm_body,
        "palm_normal": test.hand.palm_normal.tolist(), "frame": FRAME, "object": section, **rest,
        "verdict": verdict_of(test.run(grasp), test.protocol.name) if score else None,
        "written_by": {"cotograsp_gym": __version__, "mujoco": mujoco.__version__},
    }
    if source is not None:
        export["source"] = dict(source)
    return export


def _lift_test(hand, obj, protocol) -> LiftTest:
    protocol = _lift_protocol(protocol)
    hand = load_hand(hand) if isinstance(hand, str) else hand
    obj = get_object(obj) if isinstance(obj, str) else obj
    return LiftTest(hand, obj, protocol)


def write_robot_export(path: str | os.PathLike, export: Mapping[str, Any]) -> Path:
    """Write ``export`` (checked first, as :func:`read_robot_export` reads it) as indented
    UTF-8 JSON; returns the path. Floats are written as the shortest text that reads back to
    the same float64, so a replay of the file scores the very grasp that was exported."""
    path = Path(path)
    check_robot_export(export, where=path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(_json_text(export) + "\n", encoding="utf-8")
    return path


def _json_text(value: Any, depth: int = 0) -> str:
    """Indented JSON with each list of numbers (a position, a matrix row) on one line."""
    pad, inner = "  " * depth, "  " * (depth + 1)
    if isinstance(value, Mapping) and value:
        items = [f"{inner}{json.dumps(key)}: {_json_text(item, depth + 1)}" for key, item in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(value, list) and value and not all(isinstance(x, (int, float)) for x in value):
        return "[\n" + ",\n".join(inner + _json_text(item, depth + 1) for item in value) + f"\n{pad}]"
    return json.dumps(value, allow_nan=False)


# ------------------------------------------------------------------------- reading


class _Checker:
    """The checks of one export; every failure names ``where`` and the field."""

    def __init__(self, where: str | os.PathLike):
        self.where = where

    def fail(self, field: str | None, problem: str):
        raise RobotExportError(self.where, problem, field=field)

    def _call(self, check, field: str, *args):
        """``check(field, value, ...)`` of :mod:`cotograsp_gym.validation`, its error as ours."""
        try:
            return check(field, *args)
        except InvalidArgumentError as error:
            self.fail(field, str(error).removeprefix(f"{field} "))

    def section(self, value: Any, field: str | None, keys: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
        if not isinstance(value, Mapping):
            self.fail(field, f"must be a JSON object with keys {', '.join(keys)}, got {_shown(value)}")
        unknown = sorted(set(value) - set(keys))
        if unknown:
            self.fail(field, f"unknown keys {unknown}; valid keys: {', '.join(keys)}")
        missing = [k for k in keys if k not in value and k not in optional]
        if missing:
            self.fail(field, f"lacks {missing}; required keys: {', '.join(k for k in keys if k not in optional)}")
        return dict(value)

    def array(self, value: Any, field: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
        return self._call(lambda name, v: real_array(name, v, shape, finite=True), field, value)

    def number(self, value: Any, field: str, minimum: float | None = None) -> float:
        number = self._call(real, field, value)
        if minimum is not None and number < minimum:
            self.fail(field, f"must be >= {minimum:g}, got {_shown(value)}")
        return number

    def text(self, value: Any, field: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str) or not value:
            self.fail(field, f"must be a non-empty string, got {_shown(value)}")
        if choices is not None and value not in choices:
            self.fail(field, f"{value!r} is not valid; valid: {', '.join(map(repr, choices))}")
        return value

    def agree(self, field: str, value: NDArray[np.float64], expected: NDArray[np.float64], what: str) -> None:
        gap = float(np.max(np.abs(np.asarray(value) - np.asarray(expected)), initial=0.0))
        if not gap <= AGREEMENT_TOLERANCE:
            self.fail(field, f"{np.asarray(value).tolist()!r} is not {what} ({np.asarray(expected).tolist()!r}): "
                             f"they differ by {gap:.3g} > {AGREEMENT_TOLERANCE:g}")

    def pose(self, value: Any, field: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(position (3,), rotation (3, 3)) of a pose section, its quaternion checked."""
        pose = self.section(value, field, POSE_KEYS)
        position = self.array(pose["position_m"], f"{field}.position_m", (3,))
        rotation = self.array(pose["rotation"], f"{field}.rotation", (3, 3))
        error = float(rotation_errors(rotation[None])[0])
        if error > ROTATION_MATRIX_TOLERANCE:
            self.fail(f"{field}.rotation", f"matrix {rotation.tolist()!r} is not a proper rotation (deviation "
                      f"{error:.3g} > tolerance {ROTATION_MATRIX_TOLERANCE:g} of max |R^T R - I| and |det R - 1|)")
        quaternion = self.array(pose["quaternion_wxyz"], f"{field}.quaternion_wxyz", (4,))
        norm = float(np.linalg.norm(quaternion))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            self.fail(f"{field}.quaternion_wxyz", f"quaternion [w x y z] {quaternion.tolist()!r} has norm {norm:.6g}; "
                      f"a unit quaternion is required (|norm - 1| <= {QUATERNION_NORM_TOLERANCE:g})")
        gap = float(np.max(np.abs(quaternion_to_matrix(quaternion[None])[0] - rotation)))
        if not gap <= AGREEMENT_TOLERANCE:  # q and -q are the same rotation: either is valid
            self.fail(f"{field}.quaternion_wxyz", f"quaternion [w x y z] {quaternion.tolist()!r} is not the rotation "
                      f"'rotation' (its matrix differs by {gap:.3g} > {AGREEMENT_TOLERANCE:g}); valid: "
                      f"{rotation_to_quat(rotation).tolist()!r} or its negative")
        return position, rotation

    def joints(self, value: Any, field: str, hand) -> NDArray[np.float64]:
        """(n_joints,) hand-order joint targets of a name -> radians mapping, within the limits."""
        valid = list(hand.joint_names)
        if not isinstance(value, Mapping):
            self.fail(field, f"must be a JSON object joint name -> radians, got {_shown(value)}")
        unknown = [name for name in value if name not in valid]
        if unknown:
            self.fail(field, f"unknown joint names {unknown} for hand {hand.id}; valid: {', '.join(valid)}")
        missing = [name for name in valid if name not in value]
        if missing:
            self.fail(field, f"hand {hand.id} joints {missing} have no target; give all {hand.n_joints}")
        q = np.array([self.number(value[name], f"{field}.{name}") for name in valid])
        for name, angle, low, high in zip(valid, q.tolist(), hand.joint_lower_rad.tolist(), hand.joint_upper_rad.tolist()):
            if not low <= angle <= high:
                self.fail(f"{field}.{name}", f"{angle!r} rad is outside the joint's limits [{low!r}, {high!r}] rad")
        return q


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _hand(check: _Checker, export: Mapping[str, Any]):
    name = export["hand"]
    try:
        if not isinstance(name, str):
            raise UnknownHandError(name, available_hands())
        hand = load_hand(name)
    except UnknownHandError as error:
        check.fail("hand", str(error))
    check.text(export["palm_body"], "palm_body", (hand.palm_body,))
    check.agree("palm_normal", check.array(export["palm_normal"], "palm_normal", (3,)), hand.palm_normal,
                f"hand {hand.id}'s palm normal (palm frame)")
    return hand


def _header(check: _Checker, export: Any) -> dict[str, Any]:
    export = check.section(export, None, KEYS, OPTIONAL_KEYS)
    if export["format"] != FORMAT_NAME:
        check.fail("format", f"format {_shown(export['format'])} is not {FORMAT_NAME!r}")
    version = export["version"]
    if type(version) is not int or version != FORMAT_VERSION:
        check.fail("version", f"version {_shown(version)} is not supported; valid: {FORMAT_VERSION}")
    check.text(export["frame"], "frame", (FRAME,))
    written = check.section(export["written_by"], "written_by", ("cotograsp_gym", "mujoco"))
    for key, value in written.items():
        check.text(value, f"written_by.{key}")
    if "source" in export:
        if not isinstance(export["source"], Mapping):
            check.fail("source", f"must be a JSON object (or absent), got {_shown(export['source'])}")
        _plain(check, export["source"], "source")
    return export


def _plain(check: _Checker, value: Any, field: str) -> None:
    """``value`` is plain JSON: objects with string keys, lists, strings, finite numbers,
    true, false and null."""
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, str):
                check.fail(field, f"key {_shown(key)} is not a string")
            _plain(check, item, f"{field}.{key}")
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _plain(check, item, f"{field}[{i}]")
    elif isinstance(value, float):
        check.number(value, field)
    elif not (value is None or isinstance(value, (str, bool, int))):
        check.fail(field, f"{_shown(value)} is not a JSON value (string, number, true, false, null, list, object)")


def _table(check: _Checker, section: Any) -> NDArray[np.float64]:
    """The (4, 4) object-to-table pose of the object section, checked against its plane."""
    obj = check.section(section, "object", OBJECT_KEYS)
    check.text(obj["id"], "object.id")
    position, rotation = check.pose(obj["pose_in_table"], "object.pose_in_table")
    plane = check.section(obj["table_plane"], "object.table_plane", PLANE_KEYS)
    normal = check.array(plane["normal"], "object.table_plane.normal", (3,))
    height = check.number(plane["height_m"], "object.table_plane.height_m")
    # the table frame's z is the plane's normal and its surface z = 0 (sim/table.py)
    check.agree("object.table_plane.normal", normal, rotation[2], "the table's z axis in the object frame "
                "(row 3 of object.pose_in_table.rotation)")
    check.agree("object.table_plane.height_m", np.array(height), -position[2],
                "the table surface's offset (-z of object.pose_in_table.position_m)")
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, position
    return pose


def _protocol(check: _Checker, section: Any) -> dict[str, float]:
    protocol = check.section(section, "protocol", PROTOCOL_KEYS)
    check.text(protocol["name"], "protocol.name")
    return {key: check.number(protocol[key], f"protocol.{key}", 0.0) for key in PROTOCOL_KEYS[1:]}


def _waypoint(check: _Checker, value: Any, index: int, hand, to_table: NDArray[np.float64]) -> dict[str, Any]:
    field = f"waypoints[{index}]"
    waypoint = check.section(value, field, WAYPOINT_KEYS)
    name = check.text(waypoint["name"], f"{field}.name", (WAYPOINTS[index],))
    position, rotation = check.pose(waypoint["palm_in_object"], f"{field}.palm_in_object")
    table_position, table_rotation = check.pose(waypoint["palm_in_table"], f"{field}.palm_in_table")
    turn, shift = to_table[:3, :3], to_table[:3, 3]
    what = "object.pose_in_table applied to palm_in_object"
    check.agree(f"{field}.palm_in_table.position_m", table_position, turn @ position + shift, what)
    check.agree(f"{field}.palm_in_table.rotation", table_rotation, turn @ rotation, what)
    joints = check.joints(waypoint["joint_targets_rad"], f"{field}.joint_targets_rad", hand)
    segments = waypoint["segments"]
    expected = SEGMENTS[name]
    if not isinstance(segments, list) or len(segments) != len(expected):
        check.fail(f"{field}.segments", f"must be a list of {len(expected)} segments "
                   f"({', '.join(s for s, _ in expected) or 'none: the start'}), got {_shown(segments)}")
    for k, (segment, (segment_name, moves)) in enumerate(zip(segments, expected)):
        where = f"{field}.segments[{k}]"
        entry = check.section(segment, where, SEGMENT_KEYS)
        check.text(entry["name"], f"{where}.name", (segment_name,))
        check.text(entry["moves"], f"{where}.moves", (moves,))
        check.number(entry["duration_s"], f"{where}.duration_s", 0.0)
    check.number(waypoint["hold_s"], f"{field}.hold_s", 0.0)
    return {"position_m": position, "rotation": rotation, "joints_rad": joints}


def _verdict(check: _Checker, value: Any) -> None:
    if value is None:
        return
    verdict = check.section(value, "verdict", VERDICT_KEYS)
    check.text(verdict["protocol"], "verdict.protocol")
    if not isinstance(verdict["success"], bool):
        check.fail("verdict.success", f"must be true or false, got {_shown(verdict['success'])}")
    reason = verdict["failure_reason"]
    if verdict["success"] != (reason is None):
        check.fail("verdict.failure_reason", f"{_shown(reason)} does not go with success "
                   f"{verdict['success']}: a success has null, a failure its reason")
    if reason is not None:
        check.text(reason, "verdict.failure_reason")
    if verdict["displacement_m"] is not None:
        check.number(verdict["displacement_m"], "verdict.displacement_m", 0.0)


def check_robot_export(export: Any, where: str | os.PathLike = "robot export") -> dict[str, Any]:
    """``export`` (a parsed JSON object) if it is a valid robot export, else the first problem.

    Args:
        export: the parsed file (or what :func:`export_grasp` returned).
        where: what the errors name (the file).

    Raises:
        RobotExportError: naming ``where``, the field, the bad value and what is valid.
    """
    check = _Checker(where)
    export = _header(check, export)
    hand = _hand(check, export)
    to_table = _table(check, export["object"])
    numbers = _protocol(check, export["protocol"])
    direction = check.section(export["approach_direction"], "approach_direction", DIRECTION_KEYS)
    in_object = check.array(direction["object"], "approach_direction.object", (3,))
    in_table = check.array(direction["table"], "approach_direction.table", (3,))
    check.agree("approach_direction.object", np.array(np.linalg.norm(in_object)), np.array(1.0),
                "of unit length (its norm)")
    check.agree("approach_direction.table", in_table, to_table[:3, :3] @ in_object,
                "object.pose_in_table's rotation applied to approach_direction.object")
    waypoints = export["waypoints"]
    if not isinstance(waypoints, list) or len(waypoints) != len(WAYPOINTS):
        check.fail("waypoints", f"must be a list of {len(WAYPOINTS)} waypoints ({', '.join(WAYPOINTS)}), "
                   f"got {_shown(waypoints)}")
    read = [_waypoint(check, value, i, hand, to_table) for i, value in enumerate(waypoints)]
    grasp = read[1]
    for i, one in enumerate(read):  # one palm orientation throughout
        check.agree(f"waypoints[{i}].palm_in_object.rotation", one["rotation"], grasp["rotation"],
                    "the grasp waypoint's palm rotation (the palm turns nowhere)")
    approach = grasp["position_m"] - numbers["approach_distance_m"] * in_object
    check.agree("waypoints[0].palm_in_object.position_m", read[0]["position_m"], approach,
                "protocol.approach_distance_m back from the grasp along approach_direction.object")
    check.agree("waypoints[2].palm_in_object.position_m", read[2]["position_m"], grasp["position_m"],
                "the grasp waypoint's palm position (the squeeze does not move the palm)")
    top = grasp["position_m"] + numbers["lift_height_m"] * to_table[2, :3]
    check.agree("waypoints[3].palm_in_object.position_m", read[3]["position_m"], top,
                "protocol.lift_height_m above the grasp along object.table_plane.normal")
    _verdict(check, export["verdict"])
    return export


def _no_repeats(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [key for key, _ in pairs]
    repeated = sorted({key for key in keys if keys.count(key) > 1})
    if repeated:
        raise ValueError(f"keys {repeated} appear more than once in one JSON object")
    return dict(pairs)


def read_robot_export(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a robot export file (UTF-8 JSON; nothing in it is executed).

    Raises:
        RobotExportError: naming the file, the field, the bad value and what is valid, for
            a missing file, text that is not strict JSON, or any problem
            :func:`check_robot_export` finds.
    """
    path = Path(path)
    if not path.is_file():
        raise RobotExportError(path, "no such robot export file")
    try:
        # NaN, Infinity and 1e999 parse (as Python's json reads them) and are refused by the
        # checks, which name their field
        export = json.loads(path.read_text(encoding="utf-8"), object_pairs_hook=_no_repeats)
    except UnicodeDecodeError as error:
        raise RobotExportError(path, f"not UTF-8 text ({error})") from None
    except ValueError as error:  # json.JSONDecodeError is one too
        raise RobotExportError(path, f"not a strict JSON object ({error})") from None
    return check_robot_export(export, where=path)


# ------------------------------------------------------------------------- replay


def replayed_grasp(export: Mapping[str, Any]) -> Grasp:
    """The grasp an export was made from: the palm pose in the object frame and the joints of
    its ``grasp`` waypoint, with the ``pregrasp`` and ``squeeze`` waypoints' joints as its
    planner targets (so that any squeeze rule leaves them as they are)."""
    export = check_robot_export(export)
    names = load_hand(export["hand"]).joint_names
    by_name = {w["name"]: w for w in export["waypoints"]}

    def joints(name: str) -> list[float]:
        return [by_name[name]["joint_targets_rad"][joint] for joint in names]

    palm = by_name["grasp"]["palm_in_object"]
    return Grasp(palm["rotation"], palm["position_m"], joints("grasp"), joints("pregrasp"), joints("squeeze"))


def _same_numbers(check: _Checker, field: str, found: Any, expected: Any) -> None:
    """``found`` (the file) is ``expected`` (what the simulator runs): equal strings and
    structure, numbers within :data:`AGREEMENT_TOLERANCE`."""
    if isinstance(expected, Mapping):
        for key in expected:
            _same_numbers(check, f"{field}.{key}" if field else key, found[key], expected[key])
    elif isinstance(expected, list) and expected and isinstance(expected[0], (list, Mapping)):
        for i, (a, b) in enumerate(zip(found, expected)):
            _same_numbers(check, f"{field}[{i}]", a, b)
    elif isinstance(expected, (str, bool)) or expected is None:
        if found != expected:
            check.fail(field, f"{_shown(found)} is not what the simulator runs for this grasp ({expected!r})")
    else:
        check.agree(field, np.asarray(found, np.float64), np.asarray(expected, np.float64),
                    "what the simulator runs for this grasp")


def replay_export(export: Mapping[str, Any], obj=None, *, where: str | os.PathLike = "robot export"):
    """Score an export's grasp in the simulator, under the protocol it names.

    First the export is made again from :func:`replayed_grasp` under that protocol (without
    scoring) and compared with the file: the protocol's numbers, the object's resting pose,
    the approach start (``LiftTest.pregrasp_palm_position_m``), the lift top
    (``lift_palm_position_m``), every joint target and duration must be what the simulator
    runs, so that the verdict is that of the file's waypoints.

    Args:
        export: a robot export (parsed JSON or :func:`export_grasp`'s dict).
        obj: the object (:class:`~cotograsp_gym.objects.spec.ObjectSpec`); default: the
            registered object of the export's ``object.id``.
        where: what the errors name (the file).

    Returns:
        The :class:`~cotograsp_gym.sim.verdict.ShakeResult` (:func:`verdict_of` gives its
        ``verdict`` section).

    Raises:
        RobotExportError: the export is invalid, names another object than ``obj``, or its
            waypoints are not what the simulator runs for its grasp (another protocol
            version, another resting pose, an edited waypoint), naming the field.
    """
    check = _Checker(where)
    export = check_robot_export(export, where)
    grasp = replayed_grasp(export)
    try:
        protocol = _lift_protocol(export["protocol"]["name"])
    except (InvalidArgumentError, KeyError) as error:
        check.fail("protocol.name", str(error))
    if obj is not None and obj.id != export["object"]["id"]:
        check.fail("object.id", f"{export['object']['id']!r} is not the object given ({obj.id!r})")
    test = _lift_test(export["hand"], export["object"]["id"] if obj is None else obj, protocol)
    expected = _export(test, grasp, score=False)
    for key in ("palm_normal", "object", "protocol", "approach_direction", "waypoints"):
        _same_numbers(check, key, export[key], expected[key])
    return test.run(grasp)
