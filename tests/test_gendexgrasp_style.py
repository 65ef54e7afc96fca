"""The gendexgrasp-style planner: contact-map targets, the CVAE and its training, the
checkpoint, the fitting and the planner protocol on both hands."""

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
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.planners.base import PlanRequest, UnitPlan
from cotograsp_gym.planners.gendexgrasp_style import checkpoint as checkpoint_module
from cotograsp_gym.planners.gendexgrasp_style import train as train_module
from cotograsp_gym.planners.gendexgrasp_style.checkpoint import TRAIN_COMMAND, load_checkpoint, save_checkpoint
from cotograsp_gym.planners.gendexgrasp_style.contact_map import (
    aligned_nearest,
    contact_value,
    object_contact_map,
)
from cotograsp_gym.planners.gendexgrasp_style.fitting import FitConfig
from cotograsp_gym.planners.gendexgrasp_style.hand_surface import hand_surface, posed_surface
from cotograsp_gym.planners.gendexgrasp_style.model import (
    PAPER_CONFIG,
    SMALL_CPU_CONFIG,
    ContactCVAE,
    CVAEConfig,
    kl_weight_at,
    weighted_rmse,
)
from cotograsp_gym.planners.gendexgrasp_style.planner import GenDexGraspStylePlanner, sharp_lift
from cotograsp_gym.planners.gendexgrasp_style.training_data import (
    build_contact_maps,
    random_rotations,
    training_batch,
)
from cotograsp_gym.planners.grasp_dataset.dataset import GraspDataset, object_surface, save_grasp_dataset
from cotograsp_gym.planners.pipeline.aligned import aligned_distance
from cotograsp_gym.planners.pipeline.checkpoint import CheckpointError

torch.set_num_threads(1)
TINY = CVAEConfig(n_points=64, encoder_widths=(16, 32), latent_dim=4, decoder_point_widths=(16,),
                  decoder_global_widths=(32,), decoder_widths=(32,), learning_rate=3e-3, batch_size=8,
                  epochs=40, rotate=False, jitter_m=0.0)
OBJECTS = ("primitives/box_5cm", "training/box_t01")


def touching_grasp(hand_id: str, object_id: str, lift_m: float = 0.0) -> Grasp:
    """The open hand with its palm anchor on the top of the object, palm facing down."""
    hand = load_hand(hand_id)
    points, _ = object_surface(object_id)
    top = np.array([0.0, 0.0, points[:, 2].max() + lift_m])
    a, b = hand.palm_normal, hand.finger_axis
    palm_axes = np.stack([a, b, np.cross(a, b)], axis=1)
    world_axes = np.stack([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], axis=1)
    rotation = world_axes @ palm_axes.T
    return Grasp(rotation, top - rotation @ hand.palm_contact_point_m, hand.pose("open"))


# ------------------------------------------------------------------ contact map (data contract)


def test_contact_value_is_gendexgrasps_sigmoid_of_the_root_aligned_distance():
    object_point = torch.zeros(1, 1, 3)
    normal = torch.tensor([[[0.0, 0.0, 1.0]]])
    for d in (0.001, 0.004, 0.01, 0.05):
        front = torch.tensor([[[0.0, 0.0, d]]])
        aligned = d * np.exp(2.0 * (1.0 - d / (d + 1e-5)))  # GenDexGrasp's 1e-5 in the cosine
        expected = 1.0 - 2.0 * (1.0 / (1.0 + np.exp(-10.0 * np.sqrt(aligned))) - 0.5)
        assert float(object_contact_map(object_point, normal, front)) == pytest.approx(expected, abs=1e-3)
    side = torch.tensor([[[0.01, 0.0, 0.0]]])  # beside the surface: A = e^2 d
    assert float(object_contact_map(object_point, normal, side)) == pytest.approx(
        float(contact_value(torch.tensor(0.01 * np.exp(2.0)))), abs=1e-4)
    assert float(contact_value(torch.tensor(0.0))) == pytest.approx(1.0, abs=1e-4)


def test_aligned_nearest_matches_the_dense_aligned_distance():
    generator = torch.Generator().manual_seed(0)
    points = torch.randn(40, 3, generator=generator) * 0.05
    normals = torch.nn.functional.normalize(torch.randn(40, 3, generator=generator), dim=-1)
    hand_points = torch.randn(3, 30, 3, generator=generator) * 0.05
    dense = aligned_distance(points.expand(3, -1, -1), normals.expand(3, -1, -1), hand_points).argmin(dim=2)
    assert torch.equal(aligned_nearest(points, normals, hand_points), dense)
    exact = object_contact_map(points, normals, hand_points)
    kept = object_contact_map(points, normals, hand_points, nearest=dense)
    assert torch.allclose(exact, kept)


@pytest.mark.parametrize("hand_id", ["shadow", "allegro"])
def test_dataset_grasps_become_contact_maps_on_their_objects(hand_id):
    far = touching_grasp(hand_id, OBJECTS[0], lift_m=1.0)
    near = touching_grasp(hand_id, OBJECTS[0])
    other = touching_grasp(hand_id, OBJECTS[1])
    dataset = GraspDataset.from_grasps(hand_id, [OBJECTS[0], OBJECTS[0], OBJECTS[1]], [far, near, other])
    data = build_contact_maps([dataset], pool_points=256, seed=3)
    assert data.object_ids == tuple(sorted(OBJECTS))
    assert data.points.shape == (2, 256, 3) and data.normals.shape == (2, 256, 3)
    assert data.contact.shape == (3, 256) and data.contact.dtype == np.float32
    assert np.all((data.contact >= 0.0) & (data.contact <= 1.0))
    assert [data.object_ids[i] for i in data.grasp_object] == [OBJECTS[0], OBJECTS[0], OBJECTS[1]]
    assert data.grasp_hand == (hand_id,) * 3
    points, normals = object_surface(OBJECTS[0], 256, seed=3)
    assert np.allclose(data.points[data.object_ids.index(OBJECTS[0])], points)
    # the target is the contact map of the posed hand surface, recomputed here directly
    hand = load_hand(hand_id)
    kinematics = HandKinematics(hand)
    posed = posed_surface(kinematics, hand_surface(hand), torch.tensor(near.rotation[None], dtype=torch.float32),
                          torch.tensor(near.translation_m[None], dtype=torch.float32),
                          torch.tensor(near.joint_angles_rad[None], dtype=torch.float32))
    direct = object_contact_map(torch.tensor(points, dtype=torch.float32), torch.tensor(normals, dtype=torch.float32), posed)
    assert np.allclose(data.contact[1], direct[0].numpy(), atol=1e-5)
    assert data.contact[0].max() < 0.1  # a hand 1 m away touches nothing
    assert data.contact[1].max() > 0.6  # the palm on the top face
    top = points[:, 2] > points[:, 2].max() - 1e-3
    assert data.contact[1][top].mean() > data.contact[1][~top].mean() + 0.1


def test_pooled_hands_share_the_objects_and_keep_their_hands():
    shadow = GraspDataset.from_grasps("shadow", [OBJECTS[1]], [touching_grasp("shadow", OBJECTS[1])])
    allegro = GraspDataset.from_grasps("allegro", [OBJECTS[0], OBJECTS[1]],
                                       [touching_grasp("allegro", o) for o in OBJECTS])
    data = build_contact_maps([shadow, allegro], pool_points=128, seed=0)
    assert data.grasp_hand == ("shadow", "allegro", "allegro")
    assert [data.object_ids[i] for i in data.grasp_object] == [OBJECTS[1], OBJECTS[0], OBJECTS[1]]


def test_training_batches_rotate_object_and_map_together():
    data = build_contact_maps([GraspDataset.from_grasps("shadow", [OBJECTS[0]], [touching_grasp("shadow", OBJECTS[0])])],
                              pool_points=64, seed=0)
    grasps = torch.tensor([0, 0])
    points, normals, target = training_batch(data, grasps, 64, torch.Generator().manual_seed(1), rotate=True, jitter_m=0.0)
    assert points.shape == (2, 64, 3) and normals.shape == (2, 64, 3) and target.shape == (2, 64)
    assert torch.allclose(normals.norm(dim=-1), torch.ones(2, 64), atol=1e-5)
    pool, pool_normals = torch.as_tensor(data.points[0]), torch.as_tensor(data.normals[0])
    centre = pool.mean(dim=0)
    # the whole pool, permuted and rigidly rotated about its centre: radii, the offset along
    # each normal and the targets are those of the pool (as multisets)
    for b in range(2):
        offset = points[b] - points[b].mean(0)
        assert torch.allclose(offset.norm(dim=-1).sort().values, (pool - centre).norm(dim=-1).sort().values, atol=1e-6)
        assert torch.allclose((offset * normals[b]).sum(-1).sort().values,
                              ((pool - centre) * pool_normals).sum(-1).sort().values, atol=1e-6)
        assert torch.equal(target[b].sort().values, torch.as_tensor(data.contact[0]).sort().values)
    assert not torch.allclose(points[0], points[1])  # each sample has its own rotation
    rotation = random_rotations(5, torch.Generator().manual_seed(0))
    assert torch.allclose(rotation @ rotation.transpose(1, 2), torch.eye(3).expand(5, 3, 3), atol=1e-5)
    assert torch.allclose(torch.det(rotation), torch.ones(5), atol=1e-5)


# ------------------------------------------------------------------ model and training


def tiny_data(n_grasps: int = 24, points: int = 96):
    """Contact maps a decoder can learn from the points: the side of each object that faces
    one of two directions (chosen per grasp) is in contact."""
    surfaces = [object_surface(o, points, seed=0) for o in OBJECTS]
    from cotograsp_gym.planners.gendexgrasp_style.training_data import ContactMapData

    grasp_object = np.arange(n_grasps) % 2
    contact = []
    for i, o in enumerate(grasp_object):
        p = surfaces[o][0] - surfaces[o][0].mean(axis=0)
        axis = np.eye(3)[2] if (i // 2) % 2 else -np.eye(3)[2]
        contact.append(1.0 / (1.0 + np.exp(-(p @ axis) / 0.005)))
    return ContactMapData(OBJECTS, np.stack([s[0] for s in surfaces]).astype(np.float32),
                          np.stack([s[1] for s in surfaces]).astype(np.float32), grasp_object.astype(np.int64),
                          ("shadow",) * n_grasps, np.stack(contact).astype(np.float32))


def test_a_tiny_training_run_learns_and_is_reproducible():
    data = tiny_data()
    torch.manual_seed(0)
    model, curve, best = train_module.train(ContactCVAE(TINY), data, data.subset(np.arange(4)), seed=0, epochs=TINY.epochs,
                                            log=lambda _: None)
    first, last = curve[0], curve[-1]
    assert last["train_recon_rmse"] < 0.6 * first["train_recon_rmse"]
    assert best["held_out"]["recon_weighted_rmse"] <= min(r["held_out"]["recon_weighted_rmse"] for r in curve) + 1e-9
    torch.manual_seed(0)
    again, _, _ = train_module.train(ContactCVAE(TINY), data, data.subset(np.arange(4)), seed=0, epochs=3,
                                     log=lambda _: None)
    torch.manual_seed(0)
    twice, _, _ = train_module.train(ContactCVAE(TINY), data, data.subset(np.arange(4)), seed=0, epochs=3,
                                     log=lambda _: None)
    for key, value in again.state_dict().items():
        assert torch.equal(value, twice.state_dict()[key]), key


def test_model_outputs_maps_and_the_loss_terms_follow_gendexgrasp():
    model = ContactCVAE(TINY).eval()
    points = torch.randn(2, 64, 3) * 0.05
    normals = torch.nn.functional.normalize(torch.randn(2, 64, 3), dim=-1)
    maps = model.sample(points, normals, torch.Generator().manual_seed(0))
    assert maps.shape == (2, 64) and torch.all((maps > 0) & (maps < 1))
    target = torch.rand(2, 64)
    assert torch.allclose(weighted_rmse(target, target, 3.0), torch.zeros(2), atol=1e-5)
    weight = torch.exp(3.0 * target)
    expected = torch.sqrt(((maps - target) ** 2 * weight).sum(1) / weight.sum(1))
    assert torch.allclose(weighted_rmse(target, maps, 3.0), expected, atol=1e-5)
    assert kl_weight_at(PAPER_CONFIG, 0) == kl_weight_at(PAPER_CONFIG, 1) == pytest.approx(0.05)
    assert kl_weight_at(PAPER_CONFIG, 35) == pytest.approx(0.05 * 1.5**17)
    lifted = sharp_lift(torch.tensor([[0.1, 0.45, 0.8], [0.1, 0.3, 0.42]]))
    assert torch.allclose(lifted, torch.tensor([[0.1, 0.95, 1.0], [0.1, 0.3, 1.0]]))


# ------------------------------------------------------------------ checkpoint


def test_checkpoint_round_trip_damage_and_missing(tmp_path):
    model = ContactCVAE(TINY).eval()
    path = tmp_path / "contact_cvae"
    save_checkpoint(model, path, {"seed": 0})
    loaded, metadata = load_checkpoint(path)
    assert metadata["seed"] == 0 and CVAEConfig.from_dict(metadata["config"]) == TINY
    points = torch.randn(1, 64, 3) * 0.05
    normals = torch.nn.functional.normalize(torch.randn(1, 64, 3), dim=-1)
    z = torch.randn(1, TINY.latent_dim)
    assert torch.equal(loaded.decode(points, normals, z), model.decode(points, normals, z))
    raw = bytearray(path.with_suffix(".pt").read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.with_suffix(".pt").write_bytes(bytes(raw))
    with pytest.raises(DamagedFileError, match="damaged") as error:
        load_checkpoint(path)
    assert TRAIN_COMMAND in str(error.value)
    with pytest.raises(CheckpointError) as missing:
        load_checkpoint(tmp_path / "nothing")
    assert "nothing.pt" in str(missing.value) and TRAIN_COMMAND in str(missing.value)
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["config"]["latent_dim"] = 5  # weights of another config
    save_checkpoint(model, tmp_path / "other", {})
    (tmp_path / "other.json").write_text(json.dumps({**json.loads((tmp_path / "other.json").read_text()),
                                                     "config": meta["config"]}))
    with pytest.raises(DamagedFileError, match="does not fit"):
        load_checkpoint(tmp_path / "other")


def test_planner_without_checkpoint_names_the_file_and_the_command(tmp_path, monkeypatch):
    monkeypatch.setattr(checkpoint_module, "checkpoint_path", lambda: tmp_path / "contact_cvae")
    with pytest.raises(CheckpointError, match="train one with") as error:
        GenDexGraspStylePlanner("shadow", checkpoint=tmp_path / "contact_cvae")
    assert str(tmp_path / "contact_cvae.pt") in str(error.value) and TRAIN_COMMAND in str(error.value)
    from cotograsp_gym.planners.gendexgrasp_style import planner as planner_module

    monkeypatch.setattr(planner_module, "checkpoint_path", lambda: tmp_path / "contact_cvae")
    assert not GenDexGraspStylePlanner.supports("shadow")
    save_checkpoint(ContactCVAE(TINY), tmp_path / "contact_cvae", {})
    assert GenDexGraspStylePlanner.supports("shadow") and GenDexGraspStylePlanner.supports("allegro")
    assert not GenDexGraspStylePlanner.supports("no-such-hand")


def test_training_cli_writes_a_checkpoint_with_its_metadata(tmp_path):
    grasps = {hand: GraspDataset.from_grasps(hand, list(OBJECTS) * 2, [touching_grasp(hand, o, lift) for lift in (0.0, 0.01)
                                                                     for o in OBJECTS]) for hand in ("shadow", "allegro")}
    for hand, dataset in grasps.items():
        save_grasp_dataset(dataset, tmp_path / f"{hand}.npz")
    out = tmp_path / "ckpt" / "contact_cvae"
    args = ["--seed", "0", "--dataset", str(tmp_path / "shadow.npz"), "--dataset", f"allegro={tmp_path / 'allegro.npz'}",
            "--held-out", "1", "--pool-points", "600", "--epochs", "1", "--max-steps", "1", "--out", str(out)]
    assert train_module.main(args) == 0
    model, metadata = load_checkpoint(out)
    assert metadata["command"].startswith("python -m cotograsp_gym.planners.gendexgrasp_style.train --seed 0")
    assert metadata["seed"] == 0 and sorted(metadata["hands"]) == ["allegro", "shadow"]
    assert metadata["n_train"] + metadata["n_held_out"] == 8 and len(metadata["held_out_objects"]) == 1
    for hand in ("shadow", "allegro"):
        assert len(metadata["datasets"][hand]["arrays_sha256"]) == 64
    assert metadata["curve"] and "recon_weighted_rmse" in metadata["held_out_metrics"]
    assert model.config == SMALL_CPU_CONFIG
    with pytest.raises(ValueError, match="not one of"):
        train_module.parse_datasets([f"barrett={tmp_path / 'shadow.npz'}"], ["shadow"])


# ------------------------------------------------------------------ planner


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("gendex") / "contact_cvae"
    torch.manual_seed(0)
    save_checkpoint(ContactCVAE(TINY).eval(), path, {"seed": 0})
    return path


def test_registered_unconditioned():
    assert "gendexgrasp-style" in planners.available()
    cls = planners.planner_class("gendexgrasp-style")
    assert cls is GenDexGraspStylePlanner and cls.conditioned is False


@pytest.mark.parametrize("hand_id", ["shadow", "allegro"])
def test_planner_meets_the_protocol_on_a_box(hand_id, tiny_checkpoint):
    env = CoToGraspEnv(hand=hand_id, objects="primitives/box_5cm")
    obs, _ = env.reset(seed=0)
    make = lambda: planners.make("gendexgrasp-style", hand=hand_id, checkpoint=tiny_checkpoint,  # noqa: E731
                                 particles_per_grasp=2, maps_per_unit=3, fit=FitConfig(n_iter=4, nearest_every=2))
    planner = make()
    hand = env.hand
    requests = [PlanRequest(obs, seed=s, n=n) for s, n in ((1, 1), (2, 2), (3, 0), (4, 1))]
    unit = planner.plan_unit(requests)
    assert isinstance(unit, UnitPlan) and [len(g) for g in unit.grasps] == [1, 2, 0, 1]
    assert unit.stats["particles"] == 8 and unit.timing_ms["total"] > 0
    for grasp in (g for answer in unit.grasps for g in answer):
        assert isinstance(grasp, Grasp)
        assert np.all(np.isfinite(grasp.translation_m)) and np.all(np.isfinite(grasp.rotation))
        assert np.allclose(grasp.rotation @ grasp.rotation.T, np.eye(3), atol=1e-6)
        q = grasp.joint_angles_rad
        assert q.shape == (hand.n_joints,) and np.all(q >= hand.joint_lower_rad) and np.all(q <= hand.joint_upper_rad)
    again = make().plan_unit(requests)  # a fresh instance, the same seeds: the same grasps
    for a, b in zip(unit.grasps, again.grasps):
        assert all(x.allclose(y, atol=0.0) for x, y in zip(a, b))
    other = planner.plan_unit([PlanRequest(obs, seed=9, n=1)])
    assert not other.grasps[0][0].allclose(unit.grasps[0][0], atol=1e-6)
    single = planner.plan(obs, n=2, seed=5)
    assert len(single) == 2 and all(g.allclose(h, atol=0.0) for g, h in zip(single, planner.plan(obs, n=2, seed=5)))
    action, _ = planner.predict(obs)
    assert env.action_space.contains(action)
    bad = dict(obs)
    bad["points"] = np.array(obs["points"], copy=True)
    bad["points"][3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        planner.plan(bad, n=1, seed=0)


def test_fitting_lowers_the_energy(tiny_checkpoint):
    from cotograsp_gym.planners.gendexgrasp_style.fitting import MapFitEnergy, fit_to_maps

    env = CoToGraspEnv(hand="shadow", objects="primitives/box_5cm")
    obs, _ = env.reset(seed=0)
    planner = GenDexGraspStylePlanner("shadow", checkpoint=tiny_checkpoint)
    from cotograsp_gym.planners.common.grid_sdf import GridPointCloudSDF
    from cotograsp_gym.planners.common.hand_geometry import PointCloudSDF
    from cotograsp_gym.planners.dfc.initialization import initial_poses

    points = torch.as_tensor(obs["points"][:128], dtype=torch.float32)
    normals = torch.as_tensor(obs["normals"][:128], dtype=torch.float32)
    sdf = GridPointCloudSDF(PointCloudSDF(obs["points"], obs["normals"]))
    energy = MapFitEnergy(planner.kinematics, planner.surface, points, normals, sdf, FitConfig(n_iter=40, nearest_every=5))
    start = torch.as_tensor(initial_poses(obs["points"], planner.hand, 6, np.random.default_rng(0)), dtype=torch.float32)
    goal = sharp_lift(planner.predict_maps(points, normals, 6, torch.Generator().manual_seed(0)))
    before = energy(start, goal).total
    final, terms = fit_to_maps(energy, start, goal)
    assert terms.total.mean() < 0.95 * before.mean() and int((terms.total < before).sum()) >= 5
    exact = energy(final, goal)
    assert torch.allclose(exact.total, terms.total)
