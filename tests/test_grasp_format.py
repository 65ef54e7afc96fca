"""The cotograsp-grasps v1 file format, the format registry and object resolution."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from cotograsp_gym.errors import CoToGraspError
from cotograsp_gym.grasp_files import GraspTable, ObjectRef, formats
from cotograsp_gym.grasp_files import objects as grasp_objects
from cotograsp_gym.grasp_files.format import (
    QUATERNION_NORM_TOLERANCE,
    GraspFileError,
    quaternion_to_matrix,
    read_grasp_file,
    table_from_records,
    write_grasp_file,
)
from cotograsp_gym.hands import load_hand

DOCS = Path(__file__).resolve().parent.parent / "docs" / "grasp_format.md"
SHADOW = load_hand("shadow")


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def cube_obj(path: Path, low: float = -2.0, high: float = 2.0) -> Path:
    corners = [(x, y, z) for x in (low, high) for y in (low, high) for z in (low, high)]
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in corners)
                    + "".join(f"f {a} {b} {c} {d}\n" for a, b, c, d in faces))
    return path


def header(**changes) -> dict:
    base = {
        "format": "cotograsp-grasps", "version": 1, "hand": "shadow", "palm_body": "robot0:palm",
        "frame": "palm_body_in_object", "objects": [{"id": "primitives/can"}], "topologies": ["m3", "m21"],
    }
    base.update(changes)
    return {k: v for k, v in base.items() if v is not None}


def members(n: int = 3, **changes) -> dict:
    rng = np.random.default_rng(0)
    base = {
        "header": header(),
        "object_index": np.zeros(n, np.int64),
        "topology_index": np.array([0, 1, -1][:n], np.int64),
        "rotation": np.stack([rotation_z(0.3 * i) for i in range(n)]),
        "translation_m": rng.uniform(-0.1, 0.1, (n, 3)),
        "joint_angles_rad": rng.uniform(0.0, 0.5, (n, SHADOW.n_joints)),
    }
    base.update(changes)
    return {k: v for k, v in base.items() if v is not None}


def save(path: Path, arrays: dict) -> Path:
    """``arrays`` as an .npz (a dict header as JSON bytes; object members pickled, as numpy does)."""
    arrays = dict(arrays)
    if isinstance(arrays.get("header"), dict):
        arrays["header"] = np.frombuffer(json.dumps(arrays["header"]).encode(), np.uint8)
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)
    return path


# ------------------------------------------------------------------------- good files


def test_write_read_round_trip_is_exact(tmp_path):
    (tmp_path / "meshes").mkdir()
    mesh = cube_obj(tmp_path / "meshes" / "cube.obj")
    n = 4
    table = GraspTable(
        hand="shadow", objects=(ObjectRef(object_id="primitives/can"), ObjectRef(mesh_path=str(mesh), scale=0.01, predecomposed=True)),
        object_index=np.array([0, 1, 1, 0]), topologies=("m3", None, "m21", None),
        rotation=np.stack([rotation_z(a) for a in (0.1, 0.2, 0.3, 0.4)]),
        translation_m=np.arange(12.0).reshape(4, 3) / 100, joint_angles_rad=np.full((n, 22), 0.25),
        pregrasp_joints_rad=np.full((n, 22), 0.1), squeeze_joints_rad=np.full((n, 22), 0.4),
        notes=({"clipped": ["robot0:FFJ0"]}, {}, {}, {}), source="test",
    )
    path = write_grasp_file(tmp_path / "grasps.npz", table)
    with np.load(path, allow_pickle=False) as data:  # everything loads without pickle
        assert json.loads(data["header"].tobytes())["objects"][1]["mesh"] == "meshes/cube.obj"  # relative
    back = read_grasp_file(path)
    assert back.hand == "shadow" and back.topologies == table.topologies and back.objects == table.objects
    for name in ("rotation", "translation_m", "joint_angles_rad", "pregrasp_joints_rad", "squeeze_joints_rad"):
        assert np.array_equal(getattr(back, name), getattr(table, name)), name
    assert np.array_equal(back.object_index, table.object_index)
    assert back.notes[0] == {"clipped": ["robot0:FFJ0"]} and "test" in back.source


def test_quaternions_and_named_columns_are_converted(tmp_path):
    angles = np.array([0.0, 0.7, -2.0])
    quaternions = np.stack([[np.cos(a / 2), 0, 0, np.sin(a / 2)] for a in angles])
    names = list(SHADOW.joint_names)[::-1]
    joints = np.tile(np.arange(22.0) / 100, (3, 1))  # column k holds names[k]'s value
    path = save(tmp_path / "q.npz", members(rotation=None, quaternion_wxyz=quaternions, joint_angles_rad=joints,
                                             header=header(joint_names=names)))
    table = read_grasp_file(path)
    assert np.allclose(table.rotation, np.stack([rotation_z(a) for a in angles]), atol=1e-12)
    for j, name in enumerate(SHADOW.joint_names):  # hand order after reading
        assert table.joint_angles_rad[0, j] == joints[0, names.index(name)]


def test_quaternion_within_tolerance_is_normalised(tmp_path):
    q = np.array([[1.0 + 0.5 * QUATERNION_NORM_TOLERANCE, 0.0, 0.0, 0.0]] * 3)
    table = read_grasp_file(save(tmp_path / "q.npz", members(rotation=None, quaternion_wxyz=q)))
    assert np.allclose(table.rotation, np.eye(3), atol=1e-15)
    assert np.allclose(quaternion_to_matrix(np.array([[0.0, 1.0, 0.0, 0.0]]))[0], np.diag([1.0, -1.0, -1.0]))


def test_worked_example_of_the_docs_page_runs_and_reads(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", DOCS.read_text(), re.S)
    assert len(blocks) == 1
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0], str(DOCS), "exec"), {})
    table = read_grasp_file(tmp_path / "grasps.npz")
    assert table.topologies == ("m3", None) and table.objects[1].scale == 0.01
    assert table.joint_angles_rad[0, SHADOW.joint_names.index("robot0:FFJ2")] == 0.6
    assert np.allclose(table.rotation[0], rotation_z(np.pi / 2))


def test_table_from_records_keeps_the_recorded_grasps():
    grasp = {"rotation": rotation_z(0.2).tolist(), "translation_m": [0.0, 0.1, 0.0], "joint_angles_rad": [0.1] * 22}
    records = [{"hand": "shadow", "object": "primitives/can", "requested_topology": "m3", "grasp": grasp},
               {"hand": "shadow", "object": "primitives/jar", "requested_topology": None, "grasp": grasp},
               {"hand": "shadow", "object": "primitives/jar", "grasp": None}]  # a planner error: left out
    table = table_from_records(records)
    assert len(table) == 2 and table.topologies == ("m3", None)
    assert [r.object_id for r in table.objects] == ["primitives/can", "primitives/jar"]
    with pytest.raises(GraspFileError, match="one hand"):
        table_from_records([records[0], {**records[1], "hand": "allegro"}])


# ------------------------------------------------------------------------- bad files


BAD = {
    "missing member": (dict(translation_m=None), "translation_m", r"missing members \['translation_m'\]"),
    "missing header key": (dict(header=header(hand=None)), "hand", r"header lacks \['hand'\]"),
    "unknown member": (dict(extra=np.zeros(3)), None, r"unknown members \['extra'\]; valid members"),
    "unknown header key": (dict(header=header(colour="red")), "colour", "unknown header keys"),
    "wrong format name": (dict(header=header(format="other")), "format", "is not 'cotograsp-grasps'"),
    "wrong version": (dict(header=header(version=2)), "version", "valid: 1"),
    "wrong frame": (dict(header=header(frame="world")), "frame", "palm_body_in_object"),
    "unknown hand": (dict(header=header(hand="shadoww")), "hand", "unknown hand 'shadoww'.*did you mean 'shadow'"),
    "wrong palm body": (dict(header=header(palm_body="palm")), "palm_body", "valid: 'robot0:palm'"),
    "unknown topology": (dict(header=header(topologies=["m3", "m99"])), "topologies[1]", "unknown topology 'm99'.*valid: m1"),
    "topology index out of range": (dict(topology_index=np.array([0, 2, -1])), "topology_index", r"index 2 is out of range; valid: -1\.\.1"),
    "object index out of range": (dict(object_index=np.array([0, 0, 1])), "object_index", r"index 1 is out of range; valid: 0\.\.0"),
    "unknown object id": (dict(header=header(objects=[{"id": "primitives/cann"}])), "objects[0]", "unknown object 'primitives/cann'.*did you mean 'primitives/can'"),
    "mesh that does not exist": (dict(header=header(objects=[{"mesh": "nowhere/cup.obj", "scale": 1.0}])), "objects[0]", "mesh file 'nowhere/cup.obj' does not exist"),
    "bad scale": (dict(header=header(objects=[{"mesh": "cube.obj", "scale": -1}])), "objects[0]", "scale -1 must be a positive"),
    "wrong joint count": (dict(joint_angles_rad=np.zeros((3, 16))), "joint_angles_rad", "has 16 joint columns; hand shadow has 22 joints"),
    "wrong pregrasp count": (dict(pregrasp_joints_rad=np.zeros((3, 20))), "pregrasp_joints_rad", "has 20 joint columns"),
    "NaN joint": (dict(joint_angles_rad=np.where(np.eye(3, 22, 5) > 0, np.nan, 0.1)), "joint_angles_rad", "not finite"),
    "inf translation": (dict(translation_m=np.array([[0, 0, 0], [0, np.inf, 0], [0, 0, 0.0]])), "translation_m", "not finite"),
    "unknown joint names": (dict(header=header(joint_names=["robot0:XXJ0", *SHADOW.joint_names[1:]])), "joint_names", r"unknown joint names \['robot0:XXJ0'\].*valid: robot0:FFJ3"),
    "repeated joint names": (dict(header=header(joint_names=[SHADOW.joint_names[1], *SHADOW.joint_names[1:]])), "joint_names", "more than once"),
    "non-unit quaternion": (dict(rotation=None, quaternion_wxyz=np.array([[1.0, 0, 0, 0], [1.01, 0, 0, 0], [1.0, 0, 0, 0]])), "quaternion_wxyz", r"norm 1\.01.*\|norm - 1\| <= 0\.0001"),
    "non-rotation matrix": (dict(rotation=np.stack([np.eye(3), np.diag([1.0, 1.0, -1.0]), np.eye(3)])), "rotation", "not a proper rotation.*tolerance 1e-06"),
    "both rotations": (dict(quaternion_wxyz=np.tile([1.0, 0, 0, 0], (3, 1))), "rotation", "exactly one of"),
    "wrong rotation shape": (dict(rotation=np.zeros((3, 9))), "rotation", r"must have shape \(3, 3, 3\)"),
    "float object index": (dict(object_index=np.zeros(3)), "object_index", "must be an integer array"),
    "header not JSON": (dict(header=np.frombuffer(b"{not json", np.uint8)), "header", "not UTF-8 JSON"),
    "string member": (dict(translation_m=np.array(["a", "b", "c"])), "translation_m", "not numeric"),
}
ROW_OF = {"topology index out of range": 1, "object index out of range": 2, "NaN joint": 0, "inf translation": 1,
          "non-unit quaternion": 1, "non-rotation matrix": 1}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_file_names_file_row_field_and_choices(tmp_path, case):
    changes, field, message = BAD[case]
    cube_obj(tmp_path / "cube.obj")
    path = save(tmp_path / "bad.npz", members(**changes))
    with pytest.raises(GraspFileError, match=message) as raised:
        read_grasp_file(path)
    error = raised.value
    assert isinstance(error, ValueError) and isinstance(error, CoToGraspError)
    assert str(path) in str(error)
    assert error.field == field
    assert error.row == ROW_OF.get(case)
    if case in ROW_OF:
        assert f"row {ROW_OF[case]}" in str(error)


class _Payload:
    """Unpickling this runs code: it writes the file named by its argument."""

    def __init__(self, target: str):
        self.target = target

    def __reduce__(self):
        return (Path.write_text, (Path(self.target), "ran"))


def test_a_pickle_that_carries_code_is_refused_and_never_run(tmp_path):
    target = tmp_path / "pwned.txt"
    arrays = members()
    arrays["translation_m"] = np.array([_Payload(str(target))] * 3, dtype=object)
    path = save(tmp_path / "evil.npz", arrays)
    with pytest.raises(GraspFileError, match="pickled or object members are refused") as raised:
        read_grasp_file(path)
    assert raised.value.field == "translation_m"
    assert not target.exists()


def test_a_damaged_or_foreign_file_is_refused(tmp_path):
    good = save(tmp_path / "good.npz", members())
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    with pytest.raises(GraspFileError):
        read_grasp_file(cut)
    text = tmp_path / "grasps.txt"
    text.write_text("not an archive")
    with pytest.raises(GraspFileError, match="not a cotograsp-grasps file"):
        read_grasp_file(text)
    with pytest.raises(GraspFileError, match="no such grasp file"):
        read_grasp_file(tmp_path / "missing.npz")


def test_writing_a_topology_outside_the_library_is_refused(tmp_path):
    table = read_grasp_file(save(tmp_path / "g.npz", members()))
    allegro = GraspTable(hand="allegro", objects=table.objects, object_index=table.object_index,
                         topologies=("m6", None, None), rotation=table.rotation, translation_m=table.translation_m,
                         joint_angles_rad=np.zeros((3, 16)))
    with pytest.raises(GraspFileError, match=r"unknown topologies \['m6'\] for hand allegro"):
        write_grasp_file(tmp_path / "a.npz", allegro)


# ------------------------------------------------------------------------- registry


def test_read_grasps_auto_reads_our_format_and_refuses_pickle_options(tmp_path):
    path = save(tmp_path / "g.npz", members())
    assert len(formats.read_grasps(path)) == 3
    assert len(formats.read_grasps(path, "cotograsp", allow_pickle=False)) == 3
    with pytest.raises(GraspFileError, match=r"options \['allow_pickle'\] do not apply"):
        formats.read_grasps(path, "cotograsp", allow_pickle=True)


def test_unknown_format_names_the_valid_ones(tmp_path):
    with pytest.raises(formats.UnknownFormatError, match="valid: auto, cotograsp, dexgraspnet, dexgraspbench"):
        formats.read_grasps(tmp_path / "g.npz", format="graspit")


def test_missing_importer_module_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(formats.READERS, "dexgraspnet", "cotograsp_gym.grasp_files.not_here:read_it")
    with pytest.raises(CoToGraspError, match=r"importer cotograsp_gym.grasp_files.not_here:read_it is not installed"):
        formats.read_grasps(tmp_path / "x.npy", format="dexgraspnet")


def test_detect_format_reads_npy_headers_without_unpickling(tmp_path):
    target = tmp_path / "pwned.txt"
    one = tmp_path / "one.npy"
    np.save(one, np.array({"grasp_qpos": _Payload(str(target))}, dtype=object), allow_pickle=True)
    many = tmp_path / "many.npy"
    np.save(many, np.array([{"qpos": _Payload(str(target))}] * 2, dtype=object), allow_pickle=True)
    assert formats.detect_format(one) == "dexgraspbench"
    assert formats.detect_format(many) == "dexgraspnet"
    assert formats.detect_format(tmp_path) == "dexgraspbench"
    assert formats.detect_format(save(tmp_path / "g.npz", members())) == "cotograsp"
    assert not target.exists()
    (tmp_path / "g.json").write_text("{}")
    with pytest.raises(GraspFileError, match="give the format, one of cotograsp, dexgraspnet, dexgraspbench"):
        formats.detect_format(tmp_path / "g.json")


# ------------------------------------------------------------------------- objects


def test_registered_ids_resolve_through_the_registry():
    spec = grasp_objects.resolve_object(ObjectRef(object_id="primitives/can"))
    assert spec.id == "primitives/can"
    assert np.array_equal(grasp_objects.frame_offset_m(ObjectRef(object_id="primitives/can"), spec), np.zeros(3))


def test_mesh_scale_is_part_of_the_cache_key_and_the_frame_offset_is_reported(tmp_path):
    mesh = cube_obj(tmp_path / "off.obj", 0.0, 4.0)  # a 4-unit cube with a corner at the origin
    specs = {}
    for scale in (0.01, 0.0100000001):  # equal to 8 digits: still two objects
        ref = ObjectRef(mesh_path=str(mesh), scale=scale)
        specs[scale] = grasp_objects.resolve_object(ref, cache_dir=tmp_path / "cache")
        assert np.allclose(grasp_objects.frame_offset_m(ref, specs[scale]), [2 * scale] * 3)
        assert np.allclose(specs[scale].half_extent_m, [2 * scale] * 3)
    assert specs[0.01].entry.folder != specs[0.0100000001].entry.folder
    assert specs[0.01].id != specs[0.0100000001].id
    assert len(os.listdir(tmp_path / "cache" / "objects")) == 2


PREDECOMPOSED_L = Path(__file__).resolve().parent / "data" / "predecomposed_l.obj"


def test_a_predecomposed_mesh_keeps_its_pieces_and_its_frame(tmp_path):
    """A row flagged predecomposed loads the OBJ's 'o' groups as the collision pieces (no
    second decomposition); its grasps are shifted by the centring, as any mesh file's."""
    shifted = tmp_path / "l.obj"  # the fixture moved by +1 file unit along x: not centred
    shifted.write_text("".join(
        f"v {float(x) + 1.0} {y} {z}\n" if line.startswith("v ") else line + "\n"
        for line in PREDECOMPOSED_L.read_text().splitlines()
        for x, y, z in [line.split()[1:4] if line.startswith("v ") else (0, 0, 0)]
    ))
    ref = ObjectRef(mesh_path=str(shifted), scale=0.08, predecomposed=True)
    spec = grasp_objects.resolve_object(ref, cache_dir=tmp_path / "cache")
    assert spec.id.startswith("predecomposed/") and spec.meta["decomposition"] == "pre-decomposed"
    assert len(spec.meta["piece_names"]) == 2
    offset = grasp_objects.frame_offset_m(ref, spec)
    assert np.allclose(offset, spec.meta["centre_offset_m"]) and offset[0] == pytest.approx(0.08, abs=1e-9)
    # the same file unflagged goes through the mesh pipeline: another object
    plain = grasp_objects.resolve_object(ObjectRef(mesh_path=str(shifted), scale=0.08), cache_dir=tmp_path / "cache")
    assert plain.id != spec.id and plain.meta["decomposition"] != "pre-decomposed"
