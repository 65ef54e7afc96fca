"""Importers of the field's grasp files: DexGraspNet and DexGraspBench / BODex (Shadow).

Fixtures are made here (tiny ``.npy`` files written with numpy). The forward-kinematics checks
compare fingertips of our Shadow model with kinematics fixtures of the two public models
(``tests/data/kinematics/*.xml``, each header names the public file its numbers come from) on
100 random joint vectors. Residuals (also in docs/conventions.md):

* DexGraspNet's synthesis model: every fingertip within 1.2e-7 m (0.0001 mm on the thumb,
  0.00004 mm on the little finger: their thumb-base quaternion and metacarpal axis are written
  with 6 digits, ours are axisangle 0.785 rad and axis 0.571 0 0.821).
* DexGraspBench's Menagerie model: index, middle, ring exact (< 1e-12 m); thumb 0.42 mm
  (thumb base at y = -0.00858 m, ours -0.009 m); little finger 1.84 mm (metacarpal joint and
  knuckle placed differently: knuckle at z = 0.0865 m, ours 0.088 m). Neither can be removed by
  a joint sign or a palm transform (the other three fingers fix the palm frame exactly).
"""

from __future__ import annotations

import io
import os
import pickle
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cotograsp_gym.grasp_files.conventions import (
    GraspImportError,
    euler_sxyz_to_matrix,
    load_import_map,
    matrix_to_euler_sxyz,
    pose_matrix,
)
from cotograsp_gym.grasp_files.dexgraspbench import read_dexgraspbench
from cotograsp_gym.grasp_files.dexgraspnet import read_dexgraspnet
from cotograsp_gym.grasp_files.safe_pickle import load_npy
from cotograsp_gym.hands.spec import load_hand
from cotograsp_gym.paths import gymnasium_robotics_hand_dir

FIXTURES = Path(__file__).parent / "data" / "kinematics"
# Fingertip test points: distal body and distance along its z axis (the gymnasium-robotics
# S_xxtip sites; the same points in both fixtures).
TIPS = {
    "ff": ("robot0:ffdistal", 0.026),
    "mf": ("robot0:mfdistal", 0.026),
    "rf": ("robot0:rfdistal", 0.026),
    "lf": ("robot0:lfdistal", 0.026),
    "th": ("robot0:thdistal", 0.0275),
}
TETRAHEDRON_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


@pytest.fixture(scope="module")
def shadow():
    return load_hand("shadow")


# --------------------------------------------------------------------------- helpers


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    return Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()


def random_our_grasps(rng, hand, n):
    """n grasps in our convention: rotations, translations (m), joints inside our limits."""
    lower, upper = hand.joint_lower_rad, hand.joint_upper_rad
    return random_rotations(rng, n), rng.uniform(-0.15, 0.15, (n, 3)), rng.uniform(lower, upper, (n, hand.n_joints))


def dexgraspnet_dict(mapping, rotation, translation, our_joints, scale):
    """One DexGraspNet grasp dict expressing a grasp given in our convention."""
    palm = pose_matrix(rotation, translation)
    root = palm @ np.linalg.inv(mapping.root_to_palm)
    euler = matrix_to_euler_sxyz(root[:3, :3])
    qpos = dict(zip(mapping.section["translation_keys"], root[:3, 3].tolist()))
    qpos.update(zip(mapping.section["rotation_keys"], euler.tolist()))
    qpos.update(zip(mapping.file_joint_names, mapping.to_file(our_joints).tolist()))
    return {"qpos": qpos, "scale": float(scale)}


def save_objects(path: Path, items) -> Path:
    array = np.empty(len(items), dtype=object)
    for i, item in enumerate(items):
        array[i] = item
    np.save(path, array, allow_pickle=True)
    return path


def dexgraspnet_layout(tmp_path: Path, items, code="core_mug_1") -> Path:
    """DexGraspNet's layout: data/dataset/<code>.npy and data/meshdata/<code>/coacd/decomposed.obj."""
    mesh = tmp_path / "data" / "meshdata" / code / "coacd" / "decomposed.obj"
    mesh.parent.mkdir(parents=True)
    mesh.write_text(TETRAHEDRON_OBJ)
    (tmp_path / "data" / "dataset").mkdir(parents=True)
    return save_objects(tmp_path / "data" / "dataset" / f"{code}.npy", items)


def quat_of(rotation) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(rotation, dtype=np.float64).reshape(9))
    return q


def bench_qpos(world_from_root, file_joints) -> np.ndarray:
    return np.concatenate([world_from_root[:3, 3], quat_of(world_from_root[:3, :3]), file_joints])


def bench_dict(mapping, object_pose, palm_in_object, our_joints, obj_path="assets/DGNObj/core_mug_1", scale=0.08,
               pregrasp_joints=None, squeeze_joints=None):
    """One DexGraspBench grasp dict expressing a grasp given in our convention.

    object_pose: (4, 4) object in the world; palm_in_object: (4, 4) palm in the object frame.
    """
    world_from_root = object_pose @ palm_in_object @ np.linalg.inv(mapping.root_to_palm)
    pre = our_joints if pregrasp_joints is None else pregrasp_joints
    sq = our_joints if squeeze_joints is None else squeeze_joints
    return {
        "obj_path": obj_path,
        "obj_scale": np.float64(scale),
        "obj_pose": np.concatenate([object_pose[:3, 3], quat_of(object_pose[:3, :3])]),
        "pregrasp_qpos": bench_qpos(world_from_root, mapping.to_file(pre)),
        "grasp_qpos": bench_qpos(world_from_root, mapping.to_file(our_joints)),
        "squeeze_qpos": bench_qpos(world_from_root, mapping.to_file(sq)),
    }


def bench_layout(tmp_path: Path, grasps: dict[str, dict], code="core_mug_1") -> Path:
    """DexGraspBench's layout: <repo>/assets/DGNObj/<code>/mesh/coacd.obj and
    <repo>/output/exp_shadow/graspdata/<code>/scale008_pose000/<i>.npy; returns graspdata/."""
    mesh = tmp_path / "assets" / "DGNObj" / code / "mesh" / "coacd.obj"
    mesh.parent.mkdir(parents=True)
    mesh.write_text(TETRAHEDRON_OBJ)
    root = tmp_path / "output" / "exp_shadow" / "graspdata"
    for name, grasp in grasps.items():
        file = root / code / "scale008_pose000" / name
        file.parent.mkdir(parents=True, exist_ok=True)
        np.save(file, grasp, allow_pickle=True)
    return root


def random_pose(rng) -> np.ndarray:
    return pose_matrix(random_rotations(rng, 1)[0], rng.uniform(-0.5, 0.5, 3))


def our_tips(hand, joints) -> dict[str, np.ndarray]:
    """Fingertips of our Shadow model, palm frame, for (N, J) joint vectors -> {tip: (N, 3)}."""
    model = hand.standalone_model
    data = mujoco.MjData(model)
    out = {k: [] for k in TIPS}
    for q in joints:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for key, (body, offset) in TIPS.items():
            b = model.body(hand.model_name(body)).id
            out[key].append(data.xpos[b] + data.xmat[b].reshape(3, 3) @ [0.0, 0.0, offset])
    return {k: np.array(v) for k, v in out.items()}


def fixture_tips(model, joints) -> dict[str, np.ndarray]:
    """Tip sites of a kinematics fixture, in its world (= root) frame -> {tip: (N, 3)}."""
    data = mujoco.MjData(model)
    out = {k: [] for k in TIPS}
    for q in joints:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for key in TIPS:
            out[key].append(data.site_xpos[model.site(f"{key}tip").id].copy())
    return {k: np.array(v) for k, v in out.items()}


def transform(pose, points):
    """(4, 4) or (N, 4, 4) poses applied to (N, 3) points."""
    pose = np.broadcast_to(pose, (len(points), 4, 4))
    return np.einsum("nij,nj->ni", pose[:, :3, :3], points) + pose[:, :3, 3]


# --------------------------------------------------------------------------- Euler angles


def test_euler_sxyz_is_rz_ry_rx_about_static_axes():
    quarter = np.pi / 2
    rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)
    rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=float)
    np.testing.assert_allclose(euler_sxyz_to_matrix([quarter, 0, 0]), rx, atol=1e-15)
    np.testing.assert_allclose(euler_sxyz_to_matrix([0, 0, quarter]), rz, atol=1e-15)
    # x first, then z about the fixed axes: Rz @ Rx (the other order gives Rx @ Rz)
    np.testing.assert_allclose(euler_sxyz_to_matrix([quarter, 0, quarter]), rz @ rx, atol=1e-15)
    assert not np.allclose(rz @ rx, rx @ rz)


def test_euler_sxyz_matches_mujoco_and_scipy_extrinsic_xyz():
    rng = np.random.default_rng(1)
    angles = rng.uniform(-np.pi, np.pi, (50, 3))
    ours = euler_sxyz_to_matrix(angles)
    np.testing.assert_allclose(ours, Rotation.from_euler("xyz", angles).as_matrix(), atol=1e-12)
    for a, r in zip(angles, ours):
        q, m = np.zeros(4), np.zeros(9)
        mujoco.mju_euler2Quat(q, a, "XYZ")  # upper case: axes fixed in the parent frame
        mujoco.mju_quat2Mat(m, q)
        np.testing.assert_allclose(m.reshape(3, 3), r, atol=1e-12)


def test_matrix_to_euler_sxyz_inverts_it_including_gimbal_lock():
    rng = np.random.default_rng(2)
    rotations = random_rotations(rng, 200)
    np.testing.assert_allclose(euler_sxyz_to_matrix(matrix_to_euler_sxyz(rotations)), rotations, atol=1e-12)
    for pitch in (np.pi / 2, -np.pi / 2):
        locked = euler_sxyz_to_matrix([0.4, pitch, -1.1])
        np.testing.assert_allclose(euler_sxyz_to_matrix(matrix_to_euler_sxyz(locked)), locked, atol=1e-12)


# --------------------------------------------------------------------------- safe pickle


class _RunsShell:
    """A pickle payload that runs a shell command when unpickled."""

    def __init__(self, command):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


class _OpensFile:
    """A pickle payload that creates a file when unpickled (builtins.open)."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def _payloads(marker: Path):
    return {
        "os.system at the top": [_RunsShell(f"touch {marker}")],
        "open inside qpos": [{"qpos": {"robot0:FFJ3": _OpensFile(str(marker))}, "scale": 0.1}],
    }


@pytest.mark.parametrize("payload", ["os.system at the top", "open inside qpos"])
def test_pickle_carrying_code_is_refused_even_with_the_flag(tmp_path, payload):
    marker = tmp_path / "executed"
    path = save_objects(tmp_path / "evil.npy", _payloads(marker)[payload])
    with pytest.raises(GraspImportError, match="not plain numeric data"):
        read_dexgraspnet(path, allow_pickle=True, object_mesh=__file__)
    with pytest.raises(GraspImportError, match="allow_pickle=True"):
        read_dexgraspnet(path, object_mesh=__file__)
    assert not marker.exists()


@pytest.mark.skipif(sys.platform == "win32", reason="the payload uses the POSIX touch command")
def test_the_code_payload_is_real(tmp_path):
    """The same file through an unrestricted unpickler does run the payload (so the test above
    could fail): a harmless file appears."""
    marker = tmp_path / "executed"
    path = save_objects(tmp_path / "evil.npy", _payloads(marker)["os.system at the top"])
    np.load(path, allow_pickle=True)
    assert marker.exists()


def test_pickled_npy_without_the_flag_names_the_flag_and_why(tmp_path, shadow):
    rng = np.random.default_rng(3)
    rotation, translation, joints = random_our_grasps(rng, shadow, 1)
    mapping = load_import_map("shadow", "dexgraspnet")
    path = dexgraspnet_layout(tmp_path, [dexgraspnet_dict(mapping, rotation[0], translation[0], joints[0], 0.1)])
    with pytest.raises(GraspImportError) as error:
        read_dexgraspnet(path)
    message = str(error.value)
    assert "allow_pickle=True" in message and "execute code" in message and str(path) in message


def test_load_npy_reads_numeric_arrays_without_the_flag_and_refuses_object_arrays_inside(tmp_path):
    numbers = np.arange(6.0).reshape(2, 3)
    np.save(tmp_path / "numbers.npy", numbers)
    np.testing.assert_array_equal(load_npy(tmp_path / "numbers.npy", allow_pickle=False, what="numbers"), numbers)
    inner = np.empty(1, dtype=object)
    inner[0] = "x"
    save_objects(tmp_path / "nested.npy", [{"inner": inner}])
    with pytest.raises(GraspImportError, match="dtype object"):
        load_npy(tmp_path / "nested.npy", allow_pickle=True, what="test data")
    (tmp_path / "junk.npy").write_bytes(b"not a numpy file at all")
    with pytest.raises(GraspImportError, match="not a valid .npy"):
        load_npy(tmp_path / "junk.npy", allow_pickle=True, what="test data")


def _npy_with_pickle(path: Path, body: bytes, n: int) -> Path:
    """An object-array .npy of shape (n,) whose pickle is ``body``."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "|O", "fortran_order": False, "shape": (n,)})
    path.write_bytes(header.getvalue() + body)  # the header writer adds the magic bytes
    return path


@pytest.mark.parametrize("protocol", [2, 3])
def test_files_written_by_numpy_1_load(tmp_path, shadow, protocol):
    """numpy 1.x names its reconstructor numpy.core.multiarray (numpy 2: numpy._core) and
    np.save wrote pickle protocol 3 (Python 2 era files: protocol 2, bytes via _codecs.encode)."""
    mapping = load_import_map("shadow", "dexgraspnet")
    items = [dexgraspnet_dict(mapping, np.eye(3), np.zeros(3), shadow.pose("canonical"), np.float64(0.1))]
    array = np.empty(1, dtype=object)
    array[0] = items[0]
    body = pickle.dumps(array, protocol=protocol)
    assert b"numpy._core.multiarray" in body or b"numpy.core.multiarray" in body
    body = body.replace(b"numpy._core.multiarray", b"numpy.core.multiarray")
    path = _npy_with_pickle(tmp_path / "old.npy", body, 1)
    table = read_dexgraspnet(path, allow_pickle=True, object_mesh=__file__)
    np.testing.assert_allclose(table.joint_angles_rad[0], shadow.pose("canonical"), atol=1e-12)


def test_protocol_2_bytes_only_through_latin1(tmp_path):
    """Protocol 2 rebuilds bytes with _codecs.encode(text, "latin1") (the protocol-2 case of
    the test above loads); a call with another codec is refused."""
    assert b"_codecs" in pickle.dumps(np.zeros(2), protocol=2)
    evil = b"\x80\x02c_codecs\nencode\nX\x01\x00\x00\x00aX\x06\x00\x00\x00rot_13\x86R."
    assert pickle.loads(evil) == "n"  # what an unrestricted unpickler makes of it
    with pytest.raises(GraspImportError, match="only latin1"):
        load_npy(_npy_with_pickle(tmp_path / "rot13.npy", evil, 1), allow_pickle=True, what="test data")


def test_pickle_with_persistent_ids_is_refused(tmp_path):
    class Persistent(pickle.Pickler):
        def persistent_id(self, obj):
            return "ref" if obj == "secret" else None

    header = tmp_path / "header.npy"
    save_objects(header, ["placeholder"])
    raw = header.read_bytes()
    body_start = raw.index(b"\n") + 1
    array = np.empty(1, dtype=object)
    array[0] = "secret"
    buffer = io.BytesIO()
    Persistent(buffer, protocol=4).dump(array)
    (tmp_path / "persistent.npy").write_bytes(raw[:body_start] + buffer.getvalue())
    with pytest.raises(GraspImportError, match="persistent ids"):
        load_npy(tmp_path / "persistent.npy", allow_pickle=True, what="test data")


# --------------------------------------------------------------------------- hand data


def test_import_maps_cover_every_joint_once(shadow):
    for format_name in ("dexgraspnet", "dexgraspbench"):
        mapping = load_import_map("shadow", format_name)
        assert sorted(mapping.our_index.tolist()) == list(range(shadow.n_joints))
        q = np.random.default_rng(4).normal(size=shadow.n_joints)
        np.testing.assert_array_equal(mapping.to_ours(mapping.to_file(q)), q)


def test_coupling_data_matches_the_upstream_tendons(shadow):
    """imports.toml [[coupling]] = the T_xxJ1c tendons of the gymnasium-robotics MJCF that
    hand.toml deletes."""
    upstream = mujoco.MjModel.from_xml_path(str(gymnasium_robotics_hand_dir() / "reach.xml"))
    couplings = load_import_map("shadow", "dexgraspnet").couplings
    assert {c.tendon for c in couplings} == {
        t for t in shadow.model_edits["delete_tendons"] if t.endswith("J1c")
    }
    for coupling in couplings:
        t = upstream.tendon(coupling.tendon).id
        adr, num = upstream.tendon_adr[t], upstream.tendon_num[t]
        names = [upstream.joint(upstream.wrap_objid[w]).name for w in range(adr, adr + num)]
        assert names == [shadow.joint_names[j] for j in coupling.joint_index]
        np.testing.assert_allclose(upstream.wrap_prm[adr:adr + num], coupling.coef_m)
        np.testing.assert_allclose(upstream.tendon_range[t], coupling.range_m)


def test_a_hand_without_a_mapping_says_which_formats_it_has():
    with pytest.raises(GraspImportError, match="no \\[dexgraspnet\\] mapping"):
        load_import_map("allegro", "dexgraspnet")
    with pytest.raises(GraspImportError, match="it can import: dexgraspbench, dexgraspnet"):
        load_import_map("shadow", "dexonomy")


# --------------------------------------------------------------------------- forward kinematics


def test_dexgraspnet_model_fingertips_match_ours(shadow, tmp_path):
    """Their files posed on their model == the import posed on ours, 100 random grasps."""
    fixture = mujoco.MjModel.from_xml_path(str(FIXTURES / "dexgraspnet_shadow_hand.xml"))
    mapping = load_import_map("shadow", "dexgraspnet")
    assert tuple(fixture.joint(j).name for j in range(fixture.njnt)) == mapping.file_joint_names
    rng = np.random.default_rng(5)
    their_joints = rng.uniform(fixture.jnt_range[:, 0], fixture.jnt_range[:, 1], (100, fixture.njnt))
    euler = rng.uniform(-np.pi, np.pi, (100, 3))
    translation = rng.uniform(-0.2, 0.2, (100, 3))
    items = []
    for e, t, q in zip(euler, translation, their_joints):
        qpos = dict(zip(mapping.section["translation_keys"], t.tolist()))
        qpos.update(zip(mapping.section["rotation_keys"], e.tolist()))
        qpos.update(zip(mapping.file_joint_names, q.tolist()))
        items.append({"qpos": qpos, "scale": 0.1})
    table = read_dexgraspnet(dexgraspnet_layout(tmp_path, items), allow_pickle=True)
    # Their side: tips on their model, posed by the Euler convention as MuJoCo reads it.
    world_from_palm = np.array([pose_matrix(Rotation.from_euler("xyz", e).as_matrix(), t) for e, t in zip(euler, translation)])
    theirs = {k: transform(world_from_palm, v) for k, v in fixture_tips(fixture, their_joints).items()}
    ours_palm = our_tips(shadow, table.joint_angles_rad)
    ours = {k: transform(pose_matrix(table.rotation, table.translation_m), v) for k, v in ours_palm.items()}
    residual_m = {k: float(np.linalg.norm(ours[k] - theirs[k], axis=1).max()) for k in TIPS}
    # 1.1e-7 m on the thumb, 4e-8 m on the little finger: 6-digit rounding in their file.
    for finger in ("ff", "mf", "rf"):
        assert residual_m[finger] < 1e-12, residual_m
    assert max(residual_m.values()) < 2e-7, residual_m


def _menagerie_residuals(shadow, mapping, fixture, their_joints, root_to_palm=None):
    """Per-tip max residual (m) of fixture tips (palm frame) vs ours on mapped joints."""
    root_to_palm = mapping.root_to_palm if root_to_palm is None else root_to_palm
    theirs = fixture_tips(fixture, their_joints)
    ours = our_tips(shadow, mapping.to_ours(their_joints))
    palm_from_root = np.linalg.inv(root_to_palm)
    return {k: float(np.linalg.norm(ours[k] - transform(palm_from_root, theirs[k]), axis=1).max()) for k in TIPS}


def test_dexgraspbench_model_fingertips_match_ours_with_stated_residuals(shadow):
    fixture = mujoco.MjModel.from_xml_path(str(FIXTURES / "menagerie_shadow_right_hand.xml"))
    mapping = load_import_map("shadow", "dexgraspbench")
    assert tuple(fixture.joint(j).name for j in range(fixture.njnt)) == mapping.file_joint_names
    rng = np.random.default_rng(6)
    their_joints = rng.uniform(fixture.jnt_range[:, 0], fixture.jnt_range[:, 1], (100, fixture.njnt))
    residual_m = _menagerie_residuals(shadow, mapping, fixture, their_joints)
    for finger in ("ff", "mf", "rf"):
        assert residual_m[finger] < 1e-12, residual_m
    # Model differences, not conversion errors (docs/conventions.md): thumb base 0.42 mm off in
    # y; little-finger metacarpal joint and knuckle placed differently (1.5 mm at the knuckle).
    assert 0.40e-3 < residual_m["th"] < 0.43e-3, residual_m
    assert 1.70e-3 < residual_m["lf"] < 1.85e-3, residual_m


def test_dexgraspbench_signs_and_palm_offset_are_the_ones_fk_derives(shadow):
    """Each sign in imports.toml is the one that fits (flipping any one moves a tip by more
    than 1 mm), and the palm frame fitted to the index/middle/ring tips is the stated offset."""
    fixture = mujoco.MjModel.from_xml_path(str(FIXTURES / "menagerie_shadow_right_hand.xml"))
    mapping = load_import_map("shadow", "dexgraspbench")
    rng = np.random.default_rng(7)
    their_joints = rng.uniform(fixture.jnt_range[:, 0], fixture.jnt_range[:, 1], (100, fixture.njnt))
    base = _menagerie_residuals(shadow, mapping, fixture, their_joints)
    for j, name in enumerate(mapping.file_joint_names):
        sign = mapping.sign.copy()
        sign[j] = -sign[j]
        flipped = _menagerie_residuals(
            shadow, type(mapping)(**{**mapping.__dict__, "sign": sign}), fixture, their_joints
        )
        assert max(flipped[k] - base[k] for k in TIPS) > 1e-3, (name, flipped)
    # Fit palm-from-root (rotation and translation, Kabsch) on the three exact fingers.
    theirs = fixture_tips(fixture, their_joints)
    ours = our_tips(shadow, mapping.to_ours(their_joints))
    a = np.concatenate([theirs[k] for k in ("ff", "mf", "rf")])
    b = np.concatenate([ours[k] for k in ("ff", "mf", "rf")])
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    rotation = (u @ vt).T
    translation = cb - rotation @ ca
    fitted_root_to_palm = np.linalg.inv(pose_matrix(rotation, translation))
    np.testing.assert_allclose(fitted_root_to_palm, mapping.root_to_palm, atol=1e-12)


# --------------------------------------------------------------------------- DexGraspNet


def test_dexgraspnet_round_trip_of_known_poses(tmp_path, shadow):
    rng = np.random.default_rng(8)
    mapping = load_import_map("shadow", "dexgraspnet")
    rotation, translation, joints = random_our_grasps(rng, shadow, 20)
    scales = np.where(np.arange(20) % 2, 0.08, 0.12)
    items = [dexgraspnet_dict(mapping, r, t, q, s) for r, t, q, s in zip(rotation, translation, joints, scales)]
    table = read_dexgraspnet(dexgraspnet_layout(tmp_path, items), allow_pickle=True)
    assert table.hand == "shadow" and len(table) == 20
    np.testing.assert_allclose(table.rotation, rotation, atol=1e-9, rtol=0)
    np.testing.assert_allclose(table.translation_m, translation, atol=1e-9, rtol=0)
    np.testing.assert_allclose(table.joint_angles_rad, joints, atol=1e-9, rtol=0)
    assert [o.scale for o in table.objects] == [0.08, 0.12]
    np.testing.assert_array_equal(table.object_index, (np.arange(20) % 2 == 0).astype(int))
    mesh = tmp_path / "data" / "meshdata" / "core_mug_1" / "coacd" / "decomposed.obj"
    assert all(o.mesh_path == str(mesh.resolve()) and o.predecomposed for o in table.objects)
    assert table.pregrasp_joints_rad is None and table.squeeze_joints_rad is None
    assert all(n["beyond_limits_rad"] == {} and not n["clipped"] for n in table.notes)
    assert [n["index"] for n in table.notes] == list(range(20))
    table.grasp(0)  # rows are valid Grasps


def _one_grasp(shadow, **joint_values):
    mapping = load_import_map("shadow", "dexgraspnet")
    joints = shadow.pose("canonical").copy()
    for name, value in joint_values.items():
        joints[shadow.joint_names.index(f"robot0:{name}")] = value
    return dexgraspnet_dict(mapping, np.eye(3), np.array([0.0, -0.1, 0.0]), joints, 0.1)


def test_dexgraspnet_limits_keep_clip_refuse(tmp_path, shadow):
    path = dexgraspnet_layout(tmp_path, [_one_grasp(shadow), _one_grasp(shadow, FFJ2=1.9, THJ0=0.2)])
    upper_ffj2 = shadow.joint_upper_rad[shadow.joint_names.index("robot0:FFJ2")]
    kept = read_dexgraspnet(path, allow_pickle=True)
    assert kept.notes[0]["beyond_limits_rad"] == {}
    beyond = kept.notes[1]["beyond_limits_rad"]
    assert set(beyond) == {"robot0:FFJ2", "robot0:THJ0"}
    assert beyond["robot0:FFJ2"] == pytest.approx(1.9 - upper_ffj2)
    assert beyond["robot0:THJ0"] == pytest.approx(0.2)  # THJ0's upper limit is 0
    assert kept.joint_angles_rad[1, shadow.joint_names.index("robot0:FFJ2")] == pytest.approx(1.9)
    assert not kept.notes[1]["clipped"]

    clipped = read_dexgraspnet(path, allow_pickle=True, limits="clip")
    assert clipped.joint_angles_rad[1, shadow.joint_names.index("robot0:FFJ2")] == pytest.approx(upper_ffj2)
    assert clipped.joint_angles_rad[1, shadow.joint_names.index("robot0:THJ0")] == 0.0
    assert clipped.notes[1]["clipped"] and clipped.notes[1]["beyond_limits_rad"] == beyond
    np.testing.assert_array_equal(clipped.joint_angles_rad[0], kept.joint_angles_rad[0])

    with pytest.raises(GraspImportError) as error:
        read_dexgraspnet(path, allow_pickle=True, limits="refuse")
    assert "grasp 1" in str(error.value) and "robot0:FFJ2 = 1.9" in str(error.value)
    with pytest.raises(ValueError, match="valid choices: keep, clip, refuse"):
        read_dexgraspnet(path, allow_pickle=True, limits="wrap")


def test_dexgraspnet_records_the_upstream_coupling(tmp_path, shadow):
    coupled = _one_grasp(shadow, FFJ1=0.5, FFJ0=0.5 * 0.00805 / 0.00705, MFJ1=0.0, MFJ0=0.0, RFJ1=0.3,
                         RFJ0=0.3 * 0.00805 / 0.00705, LFJ1=0.0, LFJ0=0.0)
    uncoupled = _one_grasp(shadow, FFJ1=1.0, FFJ0=0.0, MFJ1=0.0, MFJ0=0.0, RFJ1=0.0, RFJ0=0.0, LFJ1=0.0, LFJ0=0.0)
    table = read_dexgraspnet(dexgraspnet_layout(tmp_path, [coupled, uncoupled]), allow_pickle=True)
    assert table.notes[0]["coupling_holds"] and table.notes[0]["coupling_excess_m"] == {}
    assert not table.notes[1]["coupling_holds"]
    # length 0.00705 * 0 - 0.00805 * 1 = -0.00805 m, 0.00705 m below the range's -0.001
    assert table.notes[1]["coupling_excess_m"] == {"robot0:T_FFJ1c": pytest.approx(-0.00705)}
    # the joints are kept as stored: the coupling is recorded, never imposed
    assert table.joint_angles_rad[1, shadow.joint_names.index("robot0:FFJ0")] == 0.0


def _bad(item_change, shadow):
    item = _one_grasp(shadow)
    item_change(item)
    return item


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda g: g.pop("scale"), r"grasp 1: missing key\(s\) \['scale'\]"),
        (lambda g: g.pop("qpos"), r"grasp 1: missing key\(s\) \['qpos'\]"),
        (lambda g: g["qpos"].pop("robot0:THJ0"), r"missing names \['robot0:THJ0'\]"),
        (lambda g: g["qpos"].update({"robot0:WRJ1": 0.0}), r"unknown names \['robot0:WRJ1'\]"),
        (lambda g: g["qpos"].update({"rh_FFJ4": g["qpos"].pop("robot0:FFJ3")}), r"unknown names \['rh_FFJ4'\]"),
        (lambda g: g["qpos"].update({"robot0:FFJ2": float("nan")}), r"'qpos'\['robot0:FFJ2'\]: value nan is not a finite"),
        (lambda g: g["qpos"].update({"WRJTx": float("inf")}), r"'qpos'\['WRJTx'\]: value inf"),
        (lambda g: g["qpos"].update({"WRJRz": "0.1"}), r"'qpos'\['WRJRz'\]: value '0.1' is not a finite number"),
        (lambda g: g.update({"scale": -0.1}), r"key 'scale': value -0.1 is not a positive"),
        (lambda g: g.update({"scale": float("nan")}), r"key 'scale': value nan"),
        (lambda g: g.update({"qpos": [0.0] * 28}), r"key 'qpos' is a list, not a dict of 28 named numbers"),
    ],
)
def test_dexgraspnet_bad_grasps_are_refused_naming_file_grasp_key_value(tmp_path, shadow, change, message):
    path = dexgraspnet_layout(tmp_path, [_one_grasp(shadow), _bad(change, shadow)])
    with pytest.raises(GraspImportError, match=message) as error:
        read_dexgraspnet(path, allow_pickle=True)
    assert str(path) in str(error.value)


def test_dexgraspnet_bad_files(tmp_path, shadow):
    np.save(tmp_path / "numbers.npy", np.zeros((3, 28)))
    with pytest.raises(GraspImportError, match="1-D object array of grasp dicts"):
        read_dexgraspnet(tmp_path / "numbers.npy", object_mesh=__file__)
    np.save(tmp_path / "one.npy", _one_grasp(shadow), allow_pickle=True)  # a 0-d array
    with pytest.raises(GraspImportError, match="shape \\(\\)"):
        read_dexgraspnet(tmp_path / "one.npy", allow_pickle=True, object_mesh=__file__)
    save_objects(tmp_path / "strings.npy", ["a grasp"])
    with pytest.raises(GraspImportError, match="grasp 0: is a str"):
        read_dexgraspnet(tmp_path / "strings.npy", allow_pickle=True, object_mesh=__file__)
    save_objects(tmp_path / "empty.npy", [])
    with pytest.raises(GraspImportError, match="holds no grasps"):
        read_dexgraspnet(tmp_path / "empty.npy", allow_pickle=True, object_mesh=__file__)
    with pytest.raises(FileNotFoundError, match="no file"):
        read_dexgraspnet(tmp_path / "absent.npy", allow_pickle=True, object_mesh=__file__)


def test_dexgraspnet_object_mesh(tmp_path, shadow):
    path = save_objects(tmp_path / "core_cup_2.npy", [_one_grasp(shadow)])
    with pytest.raises(FileNotFoundError, match="meshdata/core_cup_2/coacd/decomposed.obj.*object_mesh="):
        read_dexgraspnet(path, allow_pickle=True)
    with pytest.raises(FileNotFoundError, match="object_mesh .*missing.obj does not exist"):
        read_dexgraspnet(path, allow_pickle=True, object_mesh=tmp_path / "missing.obj")
    mesh = tmp_path / "cup.obj"
    mesh.write_text(TETRAHEDRON_OBJ)
    table = read_dexgraspnet(path, allow_pickle=True, object_mesh=mesh)
    assert table.objects[0].mesh_path == str(mesh.resolve()) and table.objects[0].predecomposed is None
    assert read_dexgraspnet(path, allow_pickle=True, object_mesh=mesh, predecomposed=True).objects[0].predecomposed
    with pytest.raises(TypeError, match="unknown option\\(s\\) \\['scale'\\]"):
        read_dexgraspnet(path, allow_pickle=True, object_mesh=mesh, scale=2.0)


def test_dexgraspnet_extra_keys_are_listed_not_dropped_silently(tmp_path, shadow):
    item = _one_grasp(shadow)
    item.update({"energy": 1.5, "E_fc": 0.3})
    table = read_dexgraspnet(dexgraspnet_layout(tmp_path, [item]), allow_pickle=True)
    assert table.notes[0]["ignored_keys"] == ["E_fc", "energy"]


# --------------------------------------------------------------------------- DexGraspBench


def test_dexgraspbench_model_fingertips_through_the_importer(tmp_path, shadow):
    """Files posed on the Menagerie model (object anywhere in the world) == the import posed on
    ours, object frame, 100 random grasps; residuals as in the kinematics test."""
    fixture = mujoco.MjModel.from_xml_path(str(FIXTURES / "menagerie_shadow_right_hand.xml"))
    mapping = load_import_map("shadow", "dexgraspbench")
    assert tuple(fixture.joint(j).name for j in range(fixture.njnt)) == mapping.file_joint_names
    rng = np.random.default_rng(9)
    n = 100
    their_joints = rng.uniform(fixture.jnt_range[:, 0], fixture.jnt_range[:, 1], (n, fixture.njnt))
    objects = [random_pose(rng) for _ in range(n)]
    roots = [random_pose(rng) for _ in range(n)]
    grasps = {}
    for i in range(n):
        qpos = bench_qpos(roots[i], their_joints[i])
        grasps[f"{i:03d}.npy"] = {
            "obj_path": "assets/DGNObj/core_mug_1", "obj_scale": 0.08,
            "obj_pose": np.concatenate([objects[i][:3, 3], quat_of(objects[i][:3, :3])]),
            "pregrasp_qpos": qpos, "grasp_qpos": qpos, "squeeze_qpos": qpos,
        }
    table = read_dexgraspbench(bench_layout(tmp_path, grasps), allow_pickle=True)
    object_from_root = np.array([np.linalg.inv(o) @ r for o, r in zip(objects, roots)])
    theirs = {k: transform(object_from_root, v) for k, v in fixture_tips(fixture, their_joints).items()}
    ours = {k: transform(pose_matrix(table.rotation, table.translation_m), v)
            for k, v in our_tips(shadow, table.joint_angles_rad).items()}
    residual_m = {k: float(np.linalg.norm(ours[k] - theirs[k], axis=1).max()) for k in TIPS}
    for finger in ("ff", "mf", "rf"):
        assert residual_m[finger] < 1e-9, residual_m
    assert residual_m["th"] < 0.43e-3 and residual_m["lf"] < 1.85e-3, residual_m


def test_dexgraspbench_round_trip_of_known_poses(tmp_path, shadow):
    rng = np.random.default_rng(10)
    mapping = load_import_map("shadow", "dexgraspbench")
    rotation, translation, joints = random_our_grasps(rng, shadow, 12)
    lower, upper = shadow.joint_lower_rad, shadow.joint_upper_rad
    pregrasp = np.clip(joints - 0.1, lower, upper)
    squeeze = np.clip(joints + 0.1, lower, upper)
    grasps = {}
    for i in range(12):
        grasps[f"{i:02d}.npy"] = bench_dict(
            mapping, random_pose(rng), pose_matrix(rotation[i], translation[i]), joints[i],
            scale=0.06 if i < 6 else 0.1, pregrasp_joints=pregrasp[i], squeeze_joints=squeeze[i],
        )
    root = bench_layout(tmp_path, grasps)
    table = read_dexgraspbench(root, allow_pickle=True)
    assert len(table) == 12
    np.testing.assert_allclose(table.rotation, rotation, atol=1e-9, rtol=0)
    np.testing.assert_allclose(table.translation_m, translation, atol=1e-9, rtol=0)
    np.testing.assert_allclose(table.joint_angles_rad, joints, atol=1e-9, rtol=0)
    np.testing.assert_allclose(table.pregrasp_joints_rad, pregrasp, atol=1e-9, rtol=0)
    np.testing.assert_allclose(table.squeeze_joints_rad, squeeze, atol=1e-9, rtol=0)
    mesh = (tmp_path / "assets" / "DGNObj" / "core_mug_1" / "mesh" / "coacd.obj").resolve()
    assert [(o.mesh_path, o.scale, o.predecomposed) for o in table.objects] == [(str(mesh), 0.06, True), (str(mesh), 0.1, True)]
    np.testing.assert_array_equal(table.object_index, [0] * 6 + [1] * 6)
    assert all("pregrasp_pose_offset" not in n and "squeeze_pose_offset" not in n for n in table.notes)
    # one file alone gives its row
    single = read_dexgraspbench(root / "core_mug_1" / "scale008_pose000" / "03.npy", allow_pickle=True)
    np.testing.assert_allclose(single.rotation[0], rotation[3], atol=1e-9, rtol=0)
    table.grasp(11)


def _bench_one(shadow, **changes):
    mapping = load_import_map("shadow", "dexgraspbench")
    grasp = bench_dict(mapping, np.eye(4), pose_matrix(np.eye(3), [0.0, -0.1, 0.0]), shadow.pose("canonical"))
    grasp.update(changes)
    return grasp


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda g: g.pop("squeeze_qpos"), r"missing key\(s\) \['squeeze_qpos'\]"),
        (lambda g: g.pop("obj_pose"), r"missing key\(s\) \['obj_pose'\]"),
        (lambda g: g.update(grasp_qpos=g["grasp_qpos"][:-1]), r"'grasp_qpos': has shape \(28,\), expected \(29,\)"),
        (lambda g: g.update(grasp_qpos=np.append(g["grasp_qpos"], 0.0)), r"'grasp_qpos': has shape \(30,\)"),
        (lambda g: g["pregrasp_qpos"].__setitem__(9, np.nan), r"'pregrasp_qpos': entry 9 is nan"),
        (lambda g: g["obj_pose"].__setitem__(0, np.inf), r"'obj_pose': entry 0 is inf"),
        (lambda g: g.update(obj_pose=np.array([0, 0, 0, 1.0, 0.1, 0, 0])), r"'obj_pose': quaternion .* has norm 1.00499"),
        (lambda g: g["grasp_qpos"].__setitem__(slice(3, 7), [0.5, 0.5, 0.5, 0.0]), r"'grasp_qpos' \(root quaternion\): quaternion .* norm 0.866"),
        (lambda g: g.update(obj_scale=0.0), r"'obj_scale': value 0.0 is not a positive"),
        (lambda g: g.update(obj_path=3), r"'obj_path': value 3 is not a string"),
        (lambda g: g.update(obj_pose="0 0 0 1 0 0 0"), r"'obj_pose': value '0 0 0 1 0 0 0' is not 7 numbers"),
        (lambda g: g.update(grasp_qpos=g["grasp_qpos"].astype(bool)), r"'grasp_qpos': dtype bool"),
    ],
)
def test_dexgraspbench_bad_grasps_are_refused_naming_file_key_value(tmp_path, shadow, change, message):
    grasp = _bench_one(shadow)
    change(grasp)
    root = bench_layout(tmp_path, {"0.npy": _bench_one(shadow), "1.npy": grasp})
    with pytest.raises(GraspImportError, match=message) as error:
        read_dexgraspbench(root, allow_pickle=True)
    assert "1.npy" in str(error.value)


def test_dexgraspbench_flag_code_and_structure(tmp_path, shadow):
    root = bench_layout(tmp_path, {"0.npy": _bench_one(shadow)})
    with pytest.raises(GraspImportError, match="allow_pickle=True"):
        read_dexgraspbench(root)
    marker = tmp_path / "executed"
    evil = _bench_one(shadow, obj_path=_RunsShell(f"touch {marker}"))
    np.save(root / "core_mug_1" / "scale008_pose000" / "1.npy", evil, allow_pickle=True)
    with pytest.raises(GraspImportError, match="posix.system|os.system|not plain numeric data"):
        read_dexgraspbench(root, allow_pickle=True)
    assert not marker.exists()
    save_objects(root / "core_mug_1" / "scale008_pose000" / "1.npy", [_bench_one(shadow)])
    with pytest.raises(GraspImportError, match="one dict per file"):
        read_dexgraspbench(root, allow_pickle=True)


def test_dexgraspbench_objects_resolve_without_the_working_directory(tmp_path, shadow, monkeypatch):
    root = bench_layout(tmp_path, {"0.npy": _bench_one(shadow)})
    monkeypatch.chdir(tmp_path / "output")  # a cwd where assets/... does not exist
    mesh = (tmp_path / "assets" / "DGNObj" / "core_mug_1" / "mesh" / "coacd.obj").resolve()
    assert read_dexgraspbench(root, allow_pickle=True).objects[0].mesh_path == str(mesh)
    assert read_dexgraspbench(root, allow_pickle=True, object_root=tmp_path).objects[0].mesh_path == str(mesh)
    with pytest.raises(FileNotFoundError, match="obj_path 'assets/DGNObj/core_mug_1' does not exist.*object_root="):
        read_dexgraspbench(root, allow_pickle=True, object_root=tmp_path / "output")
    other = tmp_path / "elsewhere.obj"
    other.write_text(TETRAHEDRON_OBJ)
    overridden = read_dexgraspbench(root, allow_pickle=True, object_mesh=other)
    assert overridden.objects[0].mesh_path == str(other.resolve()) and overridden.objects[0].predecomposed is None


def test_dexgraspbench_missing_meshes_and_paths(tmp_path, shadow):
    root = bench_layout(tmp_path, {"0.npy": _bench_one(shadow, obj_path="assets/DGNObj/not_there")})
    with pytest.raises(FileNotFoundError, match="obj_path 'assets/DGNObj/not_there' does not exist"):
        read_dexgraspbench(root, allow_pickle=True)
    (tmp_path / "assets" / "DGNObj" / "no_mesh").mkdir()
    np.save(root / "core_mug_1" / "scale008_pose000" / "0.npy", _bench_one(shadow, obj_path="assets/DGNObj/no_mesh"), allow_pickle=True)
    with pytest.raises(FileNotFoundError, match="has no mesh/coacd.obj"):
        read_dexgraspbench(root, allow_pickle=True)
    with pytest.raises(FileNotFoundError, match="object_mesh .* does not exist"):
        read_dexgraspbench(root, allow_pickle=True, object_mesh=tmp_path / "missing.obj")
    with pytest.raises(FileNotFoundError, match="no grasp file or folder"):
        read_dexgraspbench(tmp_path / "absent", allow_pickle=True)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no .npy grasp files"):
        read_dexgraspbench(tmp_path / "empty", allow_pickle=True)


def test_dexgraspbench_limits_and_pose_offsets_are_recorded(tmp_path, shadow):
    mapping = load_import_map("shadow", "dexgraspbench")
    joints = shadow.pose("canonical").copy()
    ffj2 = shadow.joint_names.index("robot0:FFJ2")
    grasp = _bench_one(shadow)
    # rh_FFJ3 (our FFJ2) at -0.2 rad: inside the Menagerie range, below our limit 0
    grasp["grasp_qpos"][7 + list(mapping.file_joint_names).index("rh_FFJ3")] = -0.2
    moved = grasp["pregrasp_qpos"].copy()
    moved[:3] += [0.0, 0.0, 0.02]
    grasp["pregrasp_qpos"] = moved
    root = bench_layout(tmp_path, {"0.npy": grasp})
    kept = read_dexgraspbench(root, allow_pickle=True)
    assert kept.notes[0]["beyond_limits_rad"] == {"robot0:FFJ2": pytest.approx(-0.2)}
    assert kept.notes[0]["pregrasp_beyond_limits_rad"] == {} and kept.notes[0]["squeeze_beyond_limits_rad"] == {}
    assert kept.notes[0]["pregrasp_pose_offset"] == {"translation_m": pytest.approx(0.02), "rotation_rad": pytest.approx(0.0)}
    assert "squeeze_pose_offset" not in kept.notes[0]
    assert kept.joint_angles_rad[0, ffj2] == pytest.approx(-0.2)
    clipped = read_dexgraspbench(root, allow_pickle=True, limits="clip")
    assert clipped.joint_angles_rad[0, ffj2] == 0.0 and clipped.notes[0]["clipped"]
    np.testing.assert_allclose(clipped.pregrasp_joints_rad[0], joints, atol=1e-12)
    with pytest.raises(GraspImportError, match="'grasp_qpos': joints beyond .* robot0:FFJ2 = -0.2"):
        read_dexgraspbench(root, allow_pickle=True, limits="refuse")
    with pytest.raises(TypeError, match="unknown option"):
        read_dexgraspbench(root, allow_pickle=True, object_dir=tmp_path)
