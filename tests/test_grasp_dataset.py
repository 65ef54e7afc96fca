"""The grasp-dataset format of the learned baselines: round trip, refusal of damaged files,
and a tiny generation run that resumes from its parts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cotograsp_gym.file_integrity import DamagedFileError
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.grasp_dataset import generate as generation
from cotograsp_gym.planners.grasp_dataset.dataset import (
    DatasetError,
    GraspDataset,
    load_grasp_dataset,
    object_surface,
    save_grasp_dataset,
)


def _grasps(hand_id, n, seed=0):
    hand = load_hand(hand_id)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        low, high = hand.joint_limits_rad.T
        out.append(Grasp(q, rng.normal(scale=0.05, size=3), rng.uniform(low, high)))
    return out


def _dataset(hand_id="shadow", n=5):
    objects = ["training/cube_t01", "training/can_t01", "training/cube_t01", "training/mug_t01", "training/can_t01"][:n]
    return GraspDataset.from_grasps(hand_id, objects, _grasps(hand_id, n), {"command": "test"})


@pytest.mark.parametrize("hand_id", ["shadow", "allegro"])
def test_round_trip(tmp_path, hand_id):
    data = _dataset(hand_id)
    save_grasp_dataset(data, tmp_path / hand_id)
    back = load_grasp_dataset(hand_id, tmp_path / hand_id)
    assert back.object_ids == ("training/can_t01", "training/cube_t01", "training/mug_t01")
    assert [back.object_of(i) for i in range(len(back))] == [data.object_of(i) for i in range(len(data))]
    np.testing.assert_array_equal(back.joint_angles_rad, data.joint_angles_rad)
    for a, b in zip(back.grasps(), _grasps(hand_id, 5)):
        np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-6)
        np.testing.assert_allclose(a.translation_m, b.translation_m, atol=1e-7)
    assert list(back.indices_of("training/can_t01")) == [1, 4]
    assert back.metadata["n_grasps"] == 5 and back.metadata["hand"] == hand_id


def test_missing_file_names_the_command(tmp_path):
    with pytest.raises(DatasetError, match="python -m cotograsp_gym.planners.grasp_dataset.generate --hand shadow"):
        load_grasp_dataset("shadow", tmp_path / "absent")


def test_flipped_byte_is_refused(tmp_path):
    save_grasp_dataset(_dataset(), tmp_path / "d")
    raw = bytearray((tmp_path / "d.npz").read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (tmp_path / "d.npz").write_bytes(bytes(raw))
    with pytest.raises(DamagedFileError, match="damaged or was replaced"):
        load_grasp_dataset("shadow", tmp_path / "d")


def test_other_hand_and_cut_metadata_are_refused(tmp_path):
    save_grasp_dataset(_dataset(), tmp_path / "d")
    with pytest.raises(DamagedFileError, match="hand 'shadow', not 'allegro'"):
        load_grasp_dataset("allegro", tmp_path / "d")
    text = (tmp_path / "d.json").read_text()
    (tmp_path / "d.json").write_text(text[: len(text) // 2])
    with pytest.raises(DamagedFileError, match="not valid JSON"):
        load_grasp_dataset("shadow", tmp_path / "d")


def test_bad_values_name_the_field():
    data = _dataset()
    joints = data.joint_angles_rad.copy()
    joints[2, 0] = np.nan
    with pytest.raises(ValueError, match="joint_angles_rad.*NaN"):
        GraspDataset("shadow", data.object_ids, data.object_index, data.rotation, data.translation_m, joints)
    with pytest.raises(ValueError, match="joint_angles_rad.*shape"):
        GraspDataset("shadow", data.object_ids, data.object_index, data.rotation, data.translation_m, joints[:, :5])
    rotation = data.rotation.copy()
    rotation[1] *= -1
    with pytest.raises(ValueError, match="not proper rotations.*grasp 1"):
        GraspDataset("shadow", data.object_ids, data.object_index, rotation, data.translation_m, data.joint_angles_rad)
    with pytest.raises(ValueError, match="object_index"):
        GraspDataset("shadow", data.object_ids[:1], data.object_index, data.rotation, data.translation_m, data.joint_angles_rad)
    with pytest.raises(Exception, match="leap"):
        GraspDataset("leap", data.object_ids, data.object_index, data.rotation, data.translation_m, data.joint_angles_rad)


def test_object_surface_is_the_env_pool():
    points, normals = object_surface("training/cube_t01")
    assert points.shape == normals.shape and points.shape[1] == 3
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
    few, _ = object_surface("training/cube_t01", 64, seed=3)
    again, _ = object_surface("training/cube_t01", 64, seed=3)
    np.testing.assert_array_equal(few, again)


def test_tiny_generation_keeps_successes_and_resumes(tmp_path, monkeypatch):
    out = tmp_path / "tiny"
    data = generation.generate("shadow", ["training/can_t01"], out, rounds=1, batch_rows=4, keep_rows=2, seed=0,
                               workers=1, protocol="paper", command="test", progress=False)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["n_candidates"] == 2 and meta["per_object"]["training/can_t01"]["candidates"] == 2
    assert len(data) == meta["per_object"]["training/can_t01"]["successes"] <= 2
    assert meta["item_cpu_s"] > 0 and meta["settings"]["keep_rows"] == 2

    def no_rerun(item):
        raise AssertionError(f"{item.key} was planned again")

    monkeypatch.setattr(generation, "run_item", no_rerun)
    again = generation.generate("shadow", ["training/can_t01"], out, rounds=1, batch_rows=4, keep_rows=2, seed=0,
                                workers=1, protocol="paper", command="test", progress=False)
    np.testing.assert_array_equal(again.joint_angles_rad, data.joint_angles_rad)
    part = next(out.with_suffix(".parts").glob("*.json"))
    part.write_text("{torn")  # a torn part is redone, not trusted
    with pytest.raises(AssertionError, match="planned again"):
        generation.generate("shadow", ["training/can_t01"], out, rounds=1, batch_rows=4, keep_rows=2, seed=0,
                            workers=1, protocol="paper", command="test", progress=False)
