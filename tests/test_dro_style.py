"""The DRO-Grasp-style planner: training targets, a tiny training run, checkpoints, recovery
from D(R, O) and the planning protocol on a box for both hands."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from cotograsp_gym import planners
from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.file_integrity import DamagedFileError
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.base import PlanRequest
from cotograsp_gym.planners.dro_style.grasp_recovery import fit_grasps, kabsch, multilaterate, rigidify
from cotograsp_gym.planners.dro_style.model import (
    SMALL_CPU_CONFIG,
    CheckpointError,
    DRONetwork,
    load_checkpoint,
    save_checkpoint,
    train_command,
)
from cotograsp_gym.planners.dro_style.planner import DROStylePlanner
from cotograsp_gym.planners.dro_style.robot_cloud import RobotCloud, canonical_joints
from cotograsp_gym.planners.dro_style.train import split_objects, train
from cotograsp_gym.planners.dro_style.training_data import GraspTargets, make_batch
from cotograsp_gym.planners.grasp_dataset.dataset import GraspDataset, object_surface

TINY = SMALL_CPU_CONFIG.with_(n_robot_points=32, n_object_points=32, encoder_widths=(8, 8), emb_dim=16,
                              latent_dim=4, kernel_hidden=(16,), encoder_k=8)


def tiny_dataset(hand_id: str, n: int = 6, seed: int = 0) -> GraspDataset:
    """Grasps near box_5cm: canonical joints, palm 12 cm from the centre facing it, random axes."""
    hand = load_hand(hand_id)
    rng = np.random.default_rng(seed)
    grasps, objects = [], []
    for i in range(n):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        z = -direction
        x = np.cross(z, rng.normal(size=3))
        x /= np.linalg.norm(x)
        rotation = np.stack([x, np.cross(z, x), z], axis=1)
        q = canonical_joints(hand, rng.uniform(0.6, 0.9))
        grasps.append(Grasp(rotation, 0.12 * direction, q))
        objects.append("primitives/box_5cm" if i % 2 == 0 else "primitives/can")
    return GraspDataset.from_grasps(hand_id, objects, grasps)


@pytest.fixture(scope="module")
def tiny_checkpoints(tmp_path_factory):
    """A tiny trained checkpoint per hand (path without suffix)."""
    import cotograsp_gym.planners.dro_style.train as train_module

    out = {}
    root = tmp_path_factory.mktemp("dro")
    for hand_id in ("shadow", "allegro"):
        saved = train_module.CONFIGS["small"]
        train_module.CONFIGS["small"] = TINY
        try:
            model, meta = train(tiny_dataset(hand_id), steps=2, batch=2, held_out=0, eval_every=2, log=lambda *_: None)
        finally:
            train_module.CONFIGS["small"] = saved
        meta["command"] = "test"
        save_checkpoint(model, root / hand_id, meta)
        out[hand_id] = root / hand_id
    return out


def test_is_registered_and_unconditioned():
    assert "dro-style" in planners.available()
    cls = planners.planner_class("dro-style")
    assert cls is DROStylePlanner and cls.conditioned is False


@pytest.mark.parametrize("hand_id", ["shadow", "allegro"])
def test_training_targets_are_the_posed_cloud_and_its_distances(hand_id):
    hand = load_hand(hand_id)
    dataset = tiny_dataset(hand_id, n=4)
    cloud = RobotCloud.build(hand, 48)
    targets = GraspTargets.build(dataset, cloud)
    assert targets.target_palm.shape == (4, 48, 3) and len(targets.surfaces) == 2
    batch = make_batch(targets, np.arange(4), cloud, 40, np.random.default_rng(0), augment=False)
    assert batch.robot_pc.shape == (4, 48, 3) and batch.object_pc.shape == (4, 40, 3)
    assert batch.distances_m.shape == (4, 48, 40)
    # the target cloud is FK at the grasp's joints moved by its palm pose
    g = dataset.grasp(1)
    palm = cloud.palm_frame(torch.tensor(np.array(g.joint_angles_rad[None]), dtype=torch.float32))[0].double().numpy()
    np.testing.assert_allclose(batch.target_pc[1].numpy(), palm @ g.rotation.T + g.translation_m, atol=1e-5)
    # D is their Euclidean distance matrix and the object points lie on the object's surface pool
    diff = batch.target_pc[:, :, None] - batch.object_pc[:, None]
    np.testing.assert_allclose(batch.distances_m.numpy(), diff.norm(dim=-1).numpy(), atol=1e-6)
    pool = object_surface(dataset.object_of(1))[0]
    nearest = np.min(np.linalg.norm(batch.object_pc[1].numpy()[:, None] - pool[None], axis=-1), axis=1)
    assert nearest.max() < 1e-6
    # the input cloud is at DRO's initial joints, so it differs from the target shape
    assert not torch.allclose(batch.robot_pc - batch.robot_pc.mean(1, keepdim=True),
                              batch.target_pc - batch.target_pc.mean(1, keepdim=True), atol=1e-3)
    # a rotation of object + grasp keeps D (augmentation is a rigid motion of the scene)
    spun = make_batch(targets, np.arange(4), cloud, 40, np.random.default_rng(0), augment=True)
    assert not torch.allclose(spun.target_pc, batch.target_pc)
    assert float(spun.distances_m.min()) >= 0.0


def test_recovery_inverts_exact_distances():
    hand = load_hand("shadow")
    dataset = tiny_dataset("shadow", n=4)
    cloud = RobotCloud.build(hand, 96)
    targets = GraspTargets.build(dataset, cloud)
    batch = make_batch(targets, np.arange(4), cloud, 96, np.random.default_rng(1), augment=False)
    points = multilaterate(batch.distances_m, batch.object_pc)
    assert float((points - batch.target_pc).norm(dim=-1).max()) < 1e-3
    r, t = kabsch(cloud.points_body_m, batch.target_pc[:1].repeat(2, 1, 1))
    assert torch.allclose(r @ r.transpose(1, 2), torch.eye(3).expand(2, 3, 3), atol=1e-5)
    rigid = rigidify(cloud, points)
    q0 = torch.as_tensor(np.repeat(canonical_joints(hand)[None], 4, 0), dtype=torch.float32)
    recovered = fit_grasps(cloud, rigid, q0)
    assert float(recovered.residual_m.max()) < 0.005
    truth = torch.as_tensor(dataset.translation_m)
    assert float((recovered.translation_m - truth).norm(dim=-1).max()) < 0.01
    q = recovered.joint_angles_rad.numpy()
    assert np.all(q >= hand.joint_lower_rad - 1e-6) and np.all(q <= hand.joint_upper_rad + 1e-6)


def test_tiny_training_lowers_the_loss_and_is_reproducible():
    import cotograsp_gym.planners.dro_style.train as train_module

    dataset = tiny_dataset("allegro", n=4)
    saved = train_module.CONFIGS["small"]
    train_module.CONFIGS["small"] = TINY
    try:
        _, meta = train(dataset, steps=40, batch=4, lr=3e-3, held_out=0, eval_every=10, augment=False, log=lambda *_: None)
        model_a, _ = train(dataset, steps=3, batch=2, held_out=0, eval_every=3, log=lambda *_: None)
        model_b, _ = train(dataset, steps=3, batch=2, held_out=0, eval_every=3, log=lambda *_: None)
    finally:
        train_module.CONFIGS["small"] = saved
    l1 = [entry["l1_m"] for entry in meta["curve"]]
    assert l1[-1] < 0.5 * l1[0], l1
    for (name, a), b in zip(model_a.state_dict().items(), model_b.state_dict().values()):
        assert torch.equal(a, b), name


def test_held_out_split_is_by_object_and_seeded():
    dataset = tiny_dataset("shadow", n=8)
    train_idx, held_idx = split_objects(dataset, 1, seed=0)
    assert len(train_idx) + len(held_idx) == 8 and len(held_idx) > 0
    assert not {dataset.object_of(i) for i in train_idx} & {dataset.object_of(i) for i in held_idx}
    again = split_objects(dataset, 1, seed=0)
    assert np.array_equal(again[1], held_idx)


def test_checkpoint_round_trip_and_refusals(tmp_path, tiny_checkpoints):
    model, meta = load_checkpoint(tiny_checkpoints["shadow"], train_command("shadow"))
    assert meta["hand"] == "shadow" and model.config == TINY
    fresh = DRONetwork(TINY)
    save_checkpoint(model, tmp_path / "copy", {"hand": "shadow"})
    loaded, _ = load_checkpoint(tmp_path / "copy", "cmd")
    for a, b in zip(model.state_dict().values(), loaded.state_dict().values()):
        assert torch.equal(a, b)
    assert any(not torch.equal(a, b) for a, b in zip(fresh.state_dict().values(), loaded.state_dict().values()))
    # a flipped byte is refused, naming the file and the command
    weights = tmp_path / "copy.pt"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(DamagedFileError, match=r"copy\.pt.*retrain with: python -m cotograsp_gym.planners.dro_style.train --hand shadow"):
        load_checkpoint(tmp_path / "copy", train_command("shadow"))
    # weights of another config are refused too
    save_checkpoint(model, tmp_path / "other", {"hand": "shadow"})
    meta_path = tmp_path / "other.json"
    record = json.loads(meta_path.read_text())
    record["config"]["emb_dim"] = 24
    meta_path.write_text(json.dumps(record))
    with pytest.raises(DamagedFileError, match="does not fit the config"):
        load_checkpoint(tmp_path / "other", "cmd")
    # a missing checkpoint names the path and the training command
    with pytest.raises(CheckpointError, match=r"missing\.pt is missing; train one with: python -m cotograsp_gym.planners.dro_style.train --hand allegro"):
        DROStylePlanner("allegro", checkpoint=tmp_path / "missing.pt")


@pytest.mark.parametrize("hand_id", ["shadow", "allegro"])
def test_planning_on_a_box(hand_id, tiny_checkpoints):
    env = CoToGraspEnv(hand=hand_id, objects="primitives/box_5cm")
    obs, _ = env.reset(seed=0)
    hand = env.hand
    planner = DROStylePlanner(hand_id, checkpoint=tiny_checkpoints[hand_id], oversample=2, ik_steps=8)
    grasps = planner.plan(obs, n=3, seed=5)
    assert len(grasps) == 3
    for grasp in grasps:
        assert np.all(np.isfinite(grasp.translation_m)) and np.all(np.isfinite(grasp.joint_angles_rad))
        assert np.all(grasp.joint_angles_rad >= hand.joint_lower_rad) and np.all(grasp.joint_angles_rad <= hand.joint_upper_rad)
    again = DROStylePlanner(hand_id, checkpoint=tiny_checkpoints[hand_id], oversample=2, ik_steps=8).plan(obs, n=3, seed=5)
    assert all(a.allclose(b, atol=0.0) for a, b in zip(grasps, again))
    assert not planner.plan(obs, n=3, seed=6)[0].allclose(grasps[0], atol=1e-6)
    requests = [PlanRequest(obs, seed=10 + i, n=n) for i, n in enumerate([2, 0, 1])]
    unit = planner.plan_unit(requests)
    assert [len(u) for u in unit] == [2, 0, 1]
    assert all(a.allclose(b, atol=0.0) for a, b in zip(unit[0], planner.plan_unit(requests)[0]))
    bad = dict(obs)
    bad["points"] = np.full_like(obs["points"], np.nan)
    with pytest.raises(ValueError, match="points"):
        planner.plan(bad, n=1, seed=0)
