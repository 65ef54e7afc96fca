from __future__ import annotations

import itertools
import json
import pickle

import numpy as np
import pytest
from gymnasium import spaces

from cotograsp_gym.grasp import (
    Grasp,
    GraspBatch,
    GraspCodec,
    rotation_from_6d,
    rotation_to_6d,
)
from cotograsp_gym.hands import load_hand


def _random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) proper rotations from QR of Gaussian matrices."""
    q, r = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 2] *= -1.0
    return q


@pytest.fixture(scope="module")
def shadow():
    return load_hand("shadow")


@pytest.fixture(scope="module")
def codec(shadow):
    return GraspCodec(shadow, extent_m=0.05)


def _random_grasps(rng, codec, n):
    """Grasps strictly inside the codec's range (so encoding clips nothing)."""
    lo, hi = codec.joint_limits_rad.T
    return GraspBatch(
        _random_rotations(rng, n),
        rng.uniform(-0.99, 0.99, size=(n, 3)) * codec.translation_range_m,
        rng.uniform(lo, hi, size=(n, codec.n_joints)),
    )


# ------------------------------------------------------------------ rotations


def test_6d_is_first_two_columns_and_round_trips():
    rng = np.random.default_rng(0)
    rotations = _random_rotations(rng, 100)
    sixd = rotation_to_6d(rotations)
    assert sixd.shape == (100, 6)
    np.testing.assert_array_equal(sixd[:, :3], rotations[:, :, 0])
    np.testing.assert_array_equal(sixd[:, 3:], rotations[:, :, 1])
    np.testing.assert_allclose(rotation_from_6d(sixd), rotations, atol=1e-12)
    np.testing.assert_allclose(rotation_from_6d(sixd[0]), rotations[0], atol=1e-12)
    np.testing.assert_array_equal(rotation_to_6d(np.eye(3)), [1, 0, 0, 0, 1, 0])


def test_gram_schmidt_of_arbitrary_vectors_is_proper_and_keeps_c1():
    rng = np.random.default_rng(1)
    v = rng.uniform(-1, 1, size=(1000, 6))
    r = rotation_from_6d(v)
    identity = np.broadcast_to(np.eye(3), r.shape)
    np.testing.assert_allclose(np.swapaxes(r, 1, 2) @ r, identity, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    x = v[:, :3] / np.linalg.norm(v[:, :3], axis=1, keepdims=True)
    np.testing.assert_allclose(r[:, :, 0], x, atol=1e-12)
    assert np.all(np.sum(r[:, :, 1] * v[:, 3:], axis=1) > 0)  # y on c2's side of x


@pytest.mark.parametrize(
    "sixd",
    [np.zeros(6), [0, 0, 0, 0, 1, 0], [1, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1], [1, 1, 1, -1, -1, -1],
     [0.5, 0, 0, 1, 0, 0]],
)
def test_degenerate_6d_raises(sixd):
    with pytest.raises(ValueError, match="degenerate"):
        rotation_from_6d(sixd)


def test_degenerate_6d_batch_names_indices():
    v = np.tile([1.0, 0, 0, 0, 1, 0], (4, 1))
    v[2] = [1, 0, 0, 2, 0, 0]
    with pytest.raises(ValueError, match=r"batch indices \[2\]"):
        rotation_from_6d(v)
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        rotation_from_6d(np.zeros(5))


# ------------------------------------------------------------------ Grasp / GraspBatch


def test_grasp_validation():
    q = np.zeros(22)
    grasp = Grasp(np.eye(3), [0.0, 0.0, 0.1], q)
    assert grasp.n_joints == 22 and grasp.translation_m.dtype == np.float64
    assert not grasp.rotation.flags.writeable
    with pytest.raises(ValueError, match=r"rotation must have shape \(3, 3\)"):
        Grasp(np.eye(4), np.zeros(3), q)
    with pytest.raises(ValueError, match=r"translation_m must have shape \(3,\)"):
        Grasp(np.eye(3), np.zeros(2), q)
    with pytest.raises(ValueError, match=r"joint_angles_rad must have shape \(J,\)"):
        Grasp(np.eye(3), np.zeros(3), np.zeros((2, 11)))
    with pytest.raises(ValueError, match="translation_m must be finite"):
        Grasp(np.eye(3), [0.0, np.nan, 0.0], q)
    with pytest.raises(ValueError, match=r"joint_angles_rad must be finite.*\[3\]"):
        Grasp(np.eye(3), np.zeros(3), np.where(np.arange(22) == 3, np.inf, 0.0))
    with pytest.raises(ValueError, match="proper rotation"):
        Grasp(np.diag([1.0, 1.0, -1.0]), np.zeros(3), q)  # reflection, det -1
    with pytest.raises(ValueError, match="proper rotation"):
        Grasp(np.eye(3) * 1.01, np.zeros(3), q)
    Grasp(np.eye(3) + 1e-8, np.zeros(3), q)  # within 1e-6


def test_grasp_batch_indexing_and_round_trip():
    rng = np.random.default_rng(2)
    batch = GraspBatch(_random_rotations(rng, 5), rng.normal(size=(5, 3)), rng.normal(size=(5, 16)))
    assert len(batch) == 5 and batch.n_joints == 16
    grasps = batch.to_grasps()
    assert len(grasps) == 5 and all(isinstance(g, Grasp) for g in grasps)
    np.testing.assert_array_equal(batch[-1].translation_m, batch.translations_m[4])
    again = GraspBatch.from_grasps(grasps)
    for name in ("rotations", "translations_m", "joint_angles_rad"):
        np.testing.assert_array_equal(getattr(again, name), getattr(batch, name))
    assert len(batch[1:3]) == 2
    with pytest.raises(IndexError):
        batch[5]
    assert pickle.loads(pickle.dumps(batch[0])).allclose(batch[0], atol=0.0)


def test_grasp_batch_validation():
    rng = np.random.default_rng(3)
    rotations = _random_rotations(rng, 4)
    rotations[1] *= -1.0  # det -1
    with pytest.raises(ValueError, match=r"bad at batch indices \[1\]"):
        GraspBatch(rotations, np.zeros((4, 3)), np.zeros((4, 22)))
    with pytest.raises(ValueError, match=r"translations_m must have shape \(4, 3\)"):
        GraspBatch(_random_rotations(rng, 4), np.zeros((3, 3)), np.zeros((4, 22)))
    with pytest.raises(ValueError, match=r"joint_angles_rad must have shape \(4, J\)"):
        GraspBatch(_random_rotations(rng, 4), np.zeros((4, 3)), np.zeros((5, 22)))
    with pytest.raises(ValueError, match="at least one"):
        GraspBatch.from_grasps([])
    with pytest.raises(ValueError, match="different joint counts"):
        GraspBatch.from_grasps([Grasp(np.eye(3), np.zeros(3), np.zeros(22)),
                                Grasp(np.eye(3), np.zeros(3), np.zeros(16))])


# ------------------------------------------------------------------ codec


def test_action_space(codec, shadow):
    space = codec.action_space
    assert isinstance(space, spaces.Box) and space.dtype == np.float32
    assert space.shape == (3 + 6 + shadow.n_joints,) == (31,)
    np.testing.assert_array_equal(space.low, -1.0)
    np.testing.assert_array_equal(space.high, 1.0)


def test_default_translation_reaches_extent_plus_hand(shadow):
    for extent_m in (0.02, 0.05, 0.15):
        codec = GraspCodec(shadow, extent_m=extent_m)
        assert codec.translation_range_m == pytest.approx(extent_m + 0.12)
        grasp = codec.decode(np.concatenate([[1.0, -1.0, 0.0], [1, 0, 0, 0, 1, 0], np.zeros(22)]))
        np.testing.assert_allclose(grasp.translation_m, [extent_m + 0.12, -(extent_m + 0.12), 0.0])
    fixed = GraspCodec(shadow, extent_m=0.05, translation_scale=3.0)
    assert fixed.translation_range_m == pytest.approx(0.15)


def test_decode_encode_round_trip(codec):
    rng = np.random.default_rng(4)
    for grasp in _random_grasps(rng, codec, 200):
        action = codec.encode(grasp)
        assert action.dtype == np.float32 and action.shape == codec.action_space.shape
        assert codec.action_space.contains(action)
        decoded = codec.decode(action)
        # float32 actions: ~1e-7 relative
        np.testing.assert_allclose(decoded.translation_m, grasp.translation_m, atol=1e-7)
        np.testing.assert_allclose(decoded.rotation, grasp.rotation, atol=1e-6)
        np.testing.assert_allclose(decoded.joint_angles_rad, grasp.joint_angles_rad, atol=1e-6)


def test_encode_decode_round_trip_on_actions(codec):
    """Actions whose 6-D part is already orthonormal come back unchanged."""
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, size=(100, codec.action_dim))
    actions[:, 3:9] = rotation_to_6d(_random_rotations(rng, 100))
    actions = actions.astype(np.float32)
    again = codec.encode_batch(codec.decode_batch(actions))
    np.testing.assert_allclose(again, actions, atol=1e-6)


def test_encode_clips(codec):
    far = Grasp(np.eye(3), [10.0, -10.0, 0.0], codec.joint_limits_rad[:, 1] + 0.5)
    action = codec.encode(far)
    np.testing.assert_array_equal(action[:2], [1.0, -1.0])
    np.testing.assert_array_equal(action[9:], 1.0)
    with pytest.raises(ValueError, match="22 joints"):
        codec.encode(Grasp(np.eye(3), np.zeros(3), np.zeros(16)))


def _check_in_limits(codec, grasp):
    lo, hi = codec.joint_limits_rad.T
    assert np.all(grasp.joint_angles_rad >= lo) and np.all(grasp.joint_angles_rad <= hi)
    r = grasp.rotation
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)
    assert np.all(np.abs(grasp.translation_m) <= codec.translation_range_m + 1e-12)


def test_every_box_action_decodes_in_range(codec):
    space = codec.action_space
    space.seed(6)
    for _ in range(500):
        _check_in_limits(codec, codec.decode(space.sample()))
    # joint ends map exactly to the limits
    lo, hi = codec.joint_limits_rad.T
    base = np.concatenate([np.zeros(3), [1, 0, 0, 0, 1, 0]])
    for joint_action, expected in ((-1.0, lo), (1.0, hi), (0.0, (lo + hi) / 2)):
        grasp = codec.decode(np.concatenate([base, np.full(22, joint_action)]))
        np.testing.assert_allclose(grasp.joint_angles_rad, expected)


def test_box_corners(codec):
    """Every corner of the Box decodes, except those whose 6-D columns are parallel.

    The 2^31 corners are covered by their independent parts: all 2^6 sign patterns of the
    6-D rotation (16 of the 64 have c2 = +-c1 and must raise) with translation and joint
    corners drawn at random.
    """
    rng = np.random.default_rng(7)
    n_degenerate = 0
    for signs in itertools.product((-1.0, 1.0), repeat=6):
        sixd = np.array(signs)
        action = np.concatenate([rng.choice([-1.0, 1.0], 3), sixd, rng.choice([-1.0, 1.0], 22)])
        if np.all(sixd[3:] == sixd[:3]) or np.all(sixd[3:] == -sixd[:3]):
            n_degenerate += 1
            with pytest.raises(ValueError, match="degenerate"):
                codec.decode(action)
        else:
            _check_in_limits(codec, codec.decode(action))
    assert n_degenerate == 16  # 8 corners c1 x (c2 = c1 or c2 = -c1)


def test_decode_rejects_bad_actions(codec):
    with pytest.raises(ValueError, match=r"shape \(31,\)"):
        codec.decode(np.zeros(30))
    with pytest.raises(ValueError, match=r"shape \(31,\)"):
        codec.decode(np.zeros((1, 31)))
    action = np.concatenate([np.zeros(3), [1, 0, 0, 0, 1, 0], np.zeros(22)])
    bad = action.copy()
    bad[12] = np.nan
    with pytest.raises(ValueError, match=r"NaN or inf at indices \[12\].*\(31,\)"):
        codec.decode(bad)
    bad = action.copy()
    bad[[0, 20]] = [1.5, -np.inf]
    with pytest.raises(ValueError, match=r"\[20\]"):
        codec.decode(bad)
    bad = action.copy()
    bad[[0, 20]] = [1.01, -1.2]
    with pytest.raises(ValueError, match=r"outside at indices \[0, 20\]"):
        codec.decode(bad)
    ok = action.copy()
    ok[0] = 1.0 + 1e-7  # float noise is clipped
    assert codec.decode(ok).translation_m[0] == pytest.approx(codec.translation_range_m)
    with pytest.raises(ValueError, match=r"\(B, 31\)"):
        codec.decode_batch(np.zeros(31))
    with pytest.raises(ValueError, match=r"outside at indices \[\(1, 0\)\]"):
        codec.decode_batch(np.stack([action, np.where(np.arange(31) == 0, 2.0, action)]))


def test_batched_equals_looped(codec):
    rng = np.random.default_rng(8)
    actions = rng.uniform(-1, 1, size=(64, codec.action_dim)).astype(np.float32)
    batch = codec.decode_batch(actions)
    assert isinstance(batch, GraspBatch) and len(batch) == 64
    for i, action in enumerate(actions):
        single = codec.decode(action)
        np.testing.assert_array_equal(batch[i].rotation, single.rotation)
        np.testing.assert_array_equal(batch[i].translation_m, single.translation_m)
        np.testing.assert_array_equal(batch[i].joint_angles_rad, single.joint_angles_rad)
    encoded = codec.encode_batch(batch)
    looped = np.stack([codec.encode(g) for g in batch])
    np.testing.assert_array_equal(encoded, looped)
    assert len(codec.decode_batch(np.zeros((0, codec.action_dim)))) == 0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"extent_m": 0.0}, "extent_m"), ({"extent_m": float("nan")}, "extent_m"),
     ({"extent_m": 0.05, "translation_scale": -1.0}, "translation_scale"),
     ({"extent_m": 0.05, "hand_reach_m": 0.0}, "hand_reach_m")],
)
def test_codec_validation(shadow, kwargs, field):
    with pytest.raises(ValueError, match=field):
        GraspCodec(shadow, **kwargs)


def test_codec_is_hand_agnostic():
    allegro = load_hand("allegro")  # a broken hand folder fails here, it is not skipped
    limits = allegro.joint_limits_rad
    codec = GraspCodec(allegro, extent_m=0.04)
    assert codec.action_space.shape == (3 + 6 + 16,)
    codec.action_space.seed(9)
    for _ in range(100):
        grasp = codec.decode(codec.action_space.sample())
        assert np.all(grasp.joint_angles_rad >= limits[:, 0])
        assert np.all(grasp.joint_angles_rad <= limits[:, 1])


def test_planner_targets_round_trip_through_records_and_batches():
    rotation, t, q = np.eye(3), np.array([0.0, 0.0, 0.1]), np.zeros(4)
    plain = Grasp(rotation, t, q)
    assert not plain.has_planner_targets and "squeeze_joints_rad" not in plain.to_record()
    supplied = plain.with_targets(None, np.full(4, 0.1))
    assert supplied.has_planner_targets and supplied.pregrasp_joints_rad is None
    back = Grasp.from_record(json.loads(json.dumps(supplied.to_record())))
    assert back.allclose(supplied) and not back.allclose(plain)
    batch = GraspBatch.from_grasps([supplied, supplied])
    assert batch.squeeze_joints_rad.shape == (2, 4) and batch.pregrasp_joints_rad is None
    assert batch[1].allclose(supplied) and batch[0:1][0].allclose(supplied)
    with pytest.raises(ValueError, match="squeeze_joints_rad"):
        GraspBatch.from_grasps([supplied, plain])
    with pytest.raises(ValueError, match="squeeze_joints_rad"):
        plain.with_targets(None, np.zeros(3))
    with pytest.raises(ValueError, match="joint_angles_rad"):
        Grasp.from_record({"rotation": rotation.tolist(), "translation_m": t.tolist()})
