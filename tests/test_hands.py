"""Hand folders: contract, models, zones, templates, handprints, FK, self-collision."""

from __future__ import annotations

import re
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from cotograsp_gym import taxonomy
from cotograsp_gym.errors import UnknownHandError, UnknownTopologyError
from cotograsp_gym.hands import REQUIRED_FILES, available_hands, load_hand
from cotograsp_gym.hands.handprint import load_handprint, mujoco_body_poses
from cotograsp_gym.hands.self_collision import SelfCollisionChecker, sample_valid_joint_angles
from cotograsp_gym.sim.scene import hand_actuator_joint_index, hand_scene_spec

EXPECTED = {"shadow": (22, 22, 21), "allegro": (16, 20, 20)}  # joints, zones, templates


def test_both_hands_are_installed():
    assert set(available_hands()) >= set(EXPECTED)


def test_unknown_hand_lists_valid_names():
    with pytest.raises(UnknownHandError) as info:
        load_hand("shadw")
    message = str(info.value)
    assert "'shadw'" in message and "allegro" in message and "did you mean 'shadow'" in message


def test_folder_contract(hand_id):
    hand = load_hand(hand_id)
    for name in REQUIRED_FILES:
        assert (hand.folder / name).is_file()
    readme = (hand.folder / "README.md").read_text()
    assert "handprint.png" in readme and (hand.folder / "handprint.png").is_file()
    n_joints, n_zones, n_templates = EXPECTED[hand_id]
    assert hand.n_joints == n_joints
    assert hand.n_zones == n_zones
    assert len(hand.library) == n_templates
    model = hand.standalone_model
    assert model.njnt == n_joints and model.nq == n_joints
    assert model.nu == n_joints  # one position actuator per joint
    lower, upper = hand.joint_limits_rad.T
    assert np.all(lower < upper)
    for pose in ("open", "canonical", "opt_start"):
        q = hand.pose(pose)
        assert np.all((q >= lower) & (q <= upper)), pose


def test_templates_follow_the_taxonomy(hand_id):
    hand = load_hand(hand_id)
    table = taxonomy.topologies()
    present = [t for t in table if t in hand.library]
    if hand_id == "allegro":
        assert "m6" not in hand.library and len(present) == 20
    # per-hand index order is the taxonomy order with absent templates skipped
    assert list(hand.topology_ids) == present
    assert [hand.library_index[t] for t in present] == list(range(len(present)))
    for topology_id, zones in hand.library.items():
        assert set(zones) <= set(range(1, hand.n_zones + 1))
        touches_palm = any(z <= 7 for z in zones)  # palm zones are 1..7 on both hands
        assert touches_palm == table[topology_id].palm, topology_id
    assert hand.library["m21"] == tuple(range(1, hand.n_zones + 1))
    with pytest.raises(UnknownTopologyError, match="m21"):
        hand.template_zones("m99")


def test_every_zone_and_template_zone_has_points(hand_id):
    hand = load_hand(hand_id)
    for kind in ("dense", "learning"):
        handprint = load_handprint(hand, kind=kind)
        counts = np.bincount(handprint.zone, minlength=hand.n_zones + 1)
        assert np.all(counts[1:] > 0), (kind, counts)
        assert counts[0] == 0, "every palmar point belongs to a zone"
    assert len(load_handprint(hand, kind="dense")) >= 10_000
    assert len(load_handprint(hand)) == 2048


def test_hand_scene_steps_one_second_without_warnings(hand_id):
    hand = load_hand(hand_id)
    model = hand_scene_spec(hand).compile()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lower, upper = model.actuator_ctrlrange.T
    for step in range(int(round(1.0 / model.opt.timestep))):
        if step % 25 == 0:  # a new random target every 50 ms
            data.ctrl[:] = rng.uniform(lower, upper)
        mujoco.mj_step(model, data)
    assert data.time == pytest.approx(1.0)
    assert all(w.number == 0 for w in data.warning), [w.number for w in data.warning]
    assert np.all(np.isfinite(data.qpos))
    # every hand joint has exactly one actuator
    assert sorted(hand_actuator_joint_index(model, hand)) == list(range(hand.n_joints))


def test_palm_follows_the_mocap_weld(hand_id):
    hand = load_hand(hand_id)
    model = hand_scene_spec(hand).compile()
    data = mujoco.MjData(model)
    palm = model.body(hand.model_name(hand.palm_body)).id
    data.mocap_pos[0] = [0.05, -0.02, 0.03]
    for _ in range(500):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.xpos[palm], data.mocap_pos[0], atol=2e-3)


def test_torch_fk_matches_mujoco(hand_id):
    import torch
    from cotograsp_gym.hands.kinematics import HandKinematics

    hand = load_hand(hand_id)
    kinematics = HandKinematics(hand)  # float32, the dtype planners use
    rng = np.random.default_rng(1)
    q = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(100, hand.n_joints))
    transforms = kinematics.body_transforms(torch.tensor(q)).double().numpy()
    rotations, positions = mujoco_body_poses(hand, q)
    assert np.abs(transforms[..., :3, 3] - positions).max() < 1e-5
    assert np.abs(transforms[..., :3, :3] - rotations).max() < 1e-5


def test_posed_handprint_matches_numpy_and_normals_are_unit(hand_id):
    import torch
    from cotograsp_gym.hands.kinematics import HandKinematics

    hand = load_hand(hand_id)
    handprint = load_handprint(hand)
    kinematics = HandKinematics(hand, dtype=torch.float64)
    rng = np.random.default_rng(2)
    q = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(8, hand.n_joints))
    points, normals = kinematics.pose_handprint(torch.tensor(q), handprint)
    expected_points, expected_normals = handprint.pose(*mujoco_body_poses(hand, q))
    np.testing.assert_allclose(points.numpy(), expected_points, atol=1e-9)
    np.testing.assert_allclose(normals.numpy(), expected_normals, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(normals.numpy(), axis=-1), 1.0, atol=1e-9)


def test_handprint_normals_point_out_of_the_geom_surface(hand_id):
    from cotograsp_gym.geometry import primitive_signed_distance_m as _signed_distance_m
    from cotograsp_gym.geometry import quat_to_matrix

    hand = load_hand(hand_id)
    model = hand.standalone_model
    handprint = load_handprint(hand, kind="dense")
    np.testing.assert_allclose(np.linalg.norm(handprint.normals_body, axis=1), 1.0, atol=1e-12)
    step_m = 5e-4
    for g in hand.collision_geoms:
        name = model.geom(g).name.removeprefix(hand.prefix)
        on_geom = handprint.geom_names == name
        if not on_geom.any():
            continue
        rotation = quat_to_matrix(model.geom_quat[g])
        local = (handprint.points_body_m[on_geom] - model.geom_pos[g]) @ rotation
        local_normals = handprint.normals_body[on_geom] @ rotation
        kind, size = int(model.geom_type[g]), model.geom_size[g]
        assert np.abs(_signed_distance_m(kind, size, local)).max() < 1e-9, name
        outside = _signed_distance_m(kind, size, local + step_m * local_normals)
        inside = _signed_distance_m(kind, size, local - step_m * local_normals)
        assert np.all(outside > 0.9 * step_m), name
        assert np.all(inside < 0.0), name


def test_handprint_is_on_the_palmar_side(hand_id):
    hand = load_hand(hand_id)
    handprint = load_handprint(hand, kind="dense")
    points, normals = handprint.pose(*mujoco_body_poses(hand, hand.pose("open")[None]))
    on_palm = np.asarray(handprint.body_names)[handprint.body_index] == hand.palm_body
    facing = normals[0][on_palm] @ hand.palm_normal
    # palm points look out of the palm; the rest are on the rims of the palm's side faces
    assert np.all(facing > -0.1) and np.mean(facing > 0.5) > 0.7
    fingers = (handprint.zone >= 8) & np.isin(
        np.asarray(handprint.body_names)[handprint.body_index], [hand.palm_body], invert=True
    )
    assert np.mean(normals[0][fingers] @ hand.palm_normal > -0.2) > 0.9


def test_handprint_is_deterministic(hand_id):
    from cotograsp_gym.hands.handprint import _sample_dense

    hand = load_hand(hand_id)
    again = _sample_dense(hand)
    np.testing.assert_array_equal(again.points_body_m, load_handprint(hand, "dense").points_body_m)


def test_self_collision_check_and_sampling(hand_id):
    hand = load_hand(hand_id)
    checker = SelfCollisionChecker(hand)
    for pose in ("open", "canonical", "opt_start"):
        assert checker.is_free(hand.pose(pose))[0], (pose, checker.colliding_pairs(hand.pose(pose)))
    rng = np.random.default_rng(3)
    uniform = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(300, hand.n_joints))
    free = checker.is_free(uniform)
    assert 0.05 < free.mean() < 0.98  # the check rejects some uniform samples, not all
    colliding = uniform[~free][0]
    assert checker.colliding_pairs(colliding)
    samples = sample_valid_joint_angles(hand, 50, np.random.default_rng(4), checker=checker)
    assert samples.shape == (50, hand.n_joints)
    assert checker.is_free(samples).all()
    again = sample_valid_joint_angles(hand, 50, np.random.default_rng(4), checker=checker)
    np.testing.assert_array_equal(samples, again)


def _hand_fact_offenders(root, files):
    """Files under ``root`` that hard-code a hand fact: a quoted joint or palm body name, a
    branch or table keyed on a hand id, or a literal integer range (zone ranges)."""
    from cotograsp_gym.hands import available_hands

    names = set()
    for hand_id in available_hands():
        hand = load_hand(hand_id)
        names |= set(hand.joint_names) | {hand.model_name(hand.palm_body)}
    quoted_ids = "|".join(rf"[\"']{re.escape(h)}[\"']" for h in available_hands())
    patterns = {
        "joint or body name": re.compile("|".join(re.escape(f'"{n}"') for n in sorted(names))),
        "hand-id branch": re.compile(rf"(==|!=)\s*({quoted_ids})|({quoted_ids})\s*(==|!=|:)|\bin\s*[(\[{{][^)\]}}]*({quoted_ids})"),
        "literal range": re.compile(r"range\(\s*\d+\s*,\s*\d+\s*\)"),
    }
    offenders = []
    for path in files:
        text = path.read_text()
        offenders += [f"{path.relative_to(root)}: {kind}" for kind, pattern in patterns.items() if pattern.search(text)]
    return offenders


def _guarded_files(root):
    """cotograsp_gym/ except hands.py (which reads the hand folders), planners/ (with metrics.py
    in cotograsp_gym/)."""
    files = [p for p in sorted((root / "cotograsp_gym").rglob("*.py")) if p.name != "hands.py"]
    return files + sorted((root / "planners").rglob("*.py"))


def test_hand_facts_live_only_in_hand_folders():
    """No module of cotograsp_gym/ (hands.py reads the folders) or planners/ hard-codes a body
    or joint name, a hand-id branch or table, or a zone range (the hand-folder rule of docs/hands.md#hand-folders)."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    assert _hand_fact_offenders(root, _guarded_files(root)) == []


def test_hand_fact_guard_finds_each_kind(tmp_path):
    (tmp_path / "bad.py").write_text(
        'PALM_ZONES = range(1, 8)\nW = {"shadow": 21, "allegro": 20}\n'
        'def f(hand_id):\n    return hand_id == "allegro"\nJ = "robot0:FFJ3"\n'
    )
    (tmp_path / "good.py").write_text('def f(hand="shadow", n=3):\n    return range(1, n + 1)\n')
    found = _hand_fact_offenders(tmp_path, [tmp_path / "bad.py", tmp_path / "good.py"])
    assert found == ["bad.py: joint or body name", "bad.py: hand-id branch", "bad.py: literal range"]


def test_import_does_not_pull_torch():
    code = "import sys, cotograsp_gym; cotograsp_gym.load_hand('shadow'); print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
