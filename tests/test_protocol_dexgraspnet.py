"""The ``dexgraspnet`` protocol: DexGraspNet's Isaac validation as closely as MuJoCo allows
(docs/sources.md#dexgraspnet-validation): its numbers, the six gravity directions, the 1 mm
push, the pass rule at its edges, real runs on a box, the command lines and an imported file.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.objects import get_object
from cotograsp_gym.sim import verdict
from cotograsp_gym.sim.protocols import PROTOCOLS, UnknownProtocolError, get_protocol
from cotograsp_gym.sim.shake import DIRECTIONS, ShakeTest
from cotograsp_gym.sim.squeeze import SqueezeRule

PROTOCOL = PROTOCOLS["dexgraspnet"]
BOX = "primitives/box_3cm"
BOX_HALF_M = 0.015
# Allegro holding the 3 cm box: the grasp of tests/data/engine_golden.json case 51 with its
# index finger backed out of the box to under 0.5 mm penetration (the eased() step of
# benchmarks/measurements/bench_dexgraspnet_timestep.py); three bodies within 1 mm get pushed.
ALLEGRO_BOX_GRASP = Grasp(
    [[0.006310697584400211, 0.28468169696122914, -0.9586013282440583],
     [-0.9999035579409145, -0.010063211451774202, -0.009571133285938727],
     [-0.012371334329754657, 0.9585692792858277, 0.28459073578799005]],
    [-0.028541427612276165, 0.10811172834684711, -0.040146576122292825],
    [-0.03839658197503203, 1.1256285184218209, 0.7206470247338947, 0.3966807002997459,
     -0.03102376441173815, 0.04066368602104241, 0.08209005068703804, -0.011325042418958615,
     -0.032398260549766966, -0.014168560331209494, -0.049756567998502206, -0.013643588489465406,
     1.0739982070733876, 0.09588585192053224, 0.11617587985308031, 0.9853254016110217],
)


@pytest.fixture(scope="module")
def shadow_box() -> ShakeTest:
    return ShakeTest(load_hand("shadow"), get_object(BOX), "dexgraspnet")


def palm_facing_box(hand, depth_m: float) -> Grasp:
    """Shadow's open hand with the palmar face of its palm box ``depth_m`` into the box's +x
    face (negative: a gap), the palm normal along -x of the object, fingers along +z; the box
    sits 2.5 cm towards the fingers and 1 cm away from the thumb from the palm's anchor
    point, clear of the thumb."""
    rotation = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # palm y -> object x
    on_palm = hand.palm_contact_point_m + [-0.01, 0.0, 0.025]  # on the palmar face, palm frame
    translation = np.array([BOX_HALF_M - depth_m, 0.0, 0.0]) - rotation @ on_palm
    return Grasp(rotation, translation, hand.pose("open"))


def state_of(test: ShakeTest, grasp: Grasp) -> tuple[np.ndarray, np.ndarray]:
    """The full-physics state of ``grasp`` at its planned joints, and its palm target."""
    data = mujoco.MjData(test.model)
    test.set_grasp_state(data, grasp, grasp.joint_angles_rad)
    state = np.empty(test.nstate)
    mujoco.mj_getState(test.model, data, state, ShakeTest.STATE_SPEC)
    return state, np.concatenate(test._mocap_pose)


# ------------------------------------------------------------------------------- the numbers


def test_preset_carries_dexgraspnet_numbers():
    protocol = get_protocol("dexgraspnet")
    assert protocol is PROTOCOL and list(PROTOCOLS).index("dexgraspnet") == list(PROTOCOLS).index("bench") + 1
    physics = protocol.physics
    assert (physics.hand_kp, physics.hand_kv) == (1000.0, 0.0)
    assert physics.timestep_s == pytest.approx(1 / 720)
    assert protocol.steps(protocol.hold_s) == 100 * 12  # 100 steps of 1/60 s, 12 of ours each
    assert protocol.material.friction[0] == 3.0 and protocol.object_density_kg_m3 == 500.0
    assert protocol.force_acceleration_m_s2 == 9.8
    assert protocol.max_initial_penetration_m == 0.001
    assert protocol.max_displacement_m is None and protocol.max_rotation_rad is None
    assert protocol.max_contact_force_n is None
    assert protocol.require_contact_kept and protocol.contact_kept_distance_m == 0.02
    assert protocol.steps(protocol.close_s) == protocol.steps(protocol.squeeze_s) == 0
    assert protocol.squeeze.rule == "dexgraspnet" and protocol.squeeze.pregrasp_open_rad == 0.0
    assert (protocol.squeeze.push_contact_distance_m, protocol.squeeze.push_distance_m) == (0.001, 0.001)
    assert not protocol.sequential_directions


def test_six_scene_rotations_are_gravity_along_the_six_axes():
    """Turning the scene by R is gravity R^T g in the object frame (the derivation in
    docs/sources.md#dexgraspnet-validation): their six rotations give the six axis directions."""
    rotations = [Rotation.identity(), Rotation.from_euler("z", math.pi), Rotation.from_euler("z", math.pi / 2),
                 Rotation.from_euler("z", -math.pi / 2), Rotation.from_euler("x", math.pi / 2),
                 Rotation.from_euler("x", -math.pi / 2)]
    gravity = np.array([0.0, -9.8, 0.0])
    in_object = np.array([r.as_matrix().T @ gravity for r in rotations])
    expected = [[0, -1, 0], [0, 1, 0], [-1, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, -1]]
    np.testing.assert_allclose(in_object, 9.8 * np.array(expected), atol=1e-12)
    assert sorted(map(tuple, np.round(in_object / 9.8))) == sorted(map(tuple, DIRECTIONS))


def test_force_is_the_weight_along_each_axis_and_a_dropped_box_loses_contact(shadow_box):
    """The hand far away: the box (density 500 x volume) falls freely along each direction
    under m x 9.8 N; no displacement limit fails it, the lost contact does."""
    test, obj = shadow_box, get_object(BOX)
    mass = test.model.body_subtreemass[test.scene.object_body]
    assert mass == pytest.approx(500.0 * obj.volume_m3, rel=1e-9) == pytest.approx(500.0 * 0.03**3, rel=1e-9)
    assert test.object_mass_kg == pytest.approx(mass, rel=1e-12)
    assert PROTOCOL.force_for(mass) == pytest.approx(9.8 * mass, rel=1e-12)
    result = test.run(Grasp(np.eye(3), [0.2, 0.2, 0.2], test.hand.pose("open")))
    assert not result.success and result.failure_reason == "contact_lost"
    # free flight under a = force / mass = 9.8 m/s^2 (semi-implicit Euler: a dt^2 n (n + 1) / 2)
    n, dt = PROTOCOL.steps(PROTOCOL.hold_s), PROTOCOL.physics.timestep_s
    fall_m = 9.8 * dt**2 * n * (n + 1) / 2
    assert fall_m == pytest.approx(0.5 * 9.8 * (100 / 60) ** 2, rel=1e-3)  # 13.6 m
    position = result.final_states[:, test.reader.object.position]
    np.testing.assert_allclose(position, fall_m * DIRECTIONS, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(result.displacement_m, fall_m, rtol=1e-9)


# ----------------------------------------------------------------------- the rule at its edges


@pytest.mark.parametrize(("depth_m", "too_deep"), [(0.0009, False), (0.0011, True)])
def test_penetration_pre_filter_at_1_mm(shadow_box, depth_m, too_deep):
    assert verdict.too_deep(PROTOCOL, depth_m) is too_deep
    result = shadow_box.run(palm_facing_box(shadow_box.hand, depth_m))
    assert result.penetration_m == pytest.approx(depth_m, abs=2e-6)  # the palm box, face to face
    assert (result.failure_reason == "penetration") is too_deep
    assert (result.final_states is None) is too_deep  # a pre-filter failure is not simulated


@pytest.mark.parametrize(("gap_m", "touching"), [(0.019, True), (0.021, False)])
def test_contact_means_a_hand_geom_within_2_cm(shadow_box, gap_m, touching):
    """PhysX's contact distance in their scene: the two shapes' contact offsets, 1 cm each."""
    state, mocap = state_of(shadow_box, palm_facing_box(shadow_box.hand, -gap_m))
    assert shadow_box.reader.hand_touches_object(state, mocap, PROTOCOL.contact_kept_distance_m) is touching


def test_contact_lost_in_one_of_six_fails_and_nothing_else_is_judged():
    far, lost = np.full(6, 10.0), np.ones(6, dtype=bool)
    # 10 m and 10 rad in every direction: no limit of this protocol reads them
    assert verdict.failure_reason(PROTOCOL, far, far, float("nan"), lost) is None
    lost[4] = False
    assert verdict.failure_reason(PROTOCOL, np.zeros(6), np.zeros(6), float("nan"), lost) == "contact_lost"
    with pytest.raises(ValueError, match="requires the contacts kept"):
        verdict.failure_reason(PROTOCOL, np.zeros(6), np.zeros(6), float("nan"))
    # the other protocols never read contacts and keep their displacement limit
    assert verdict.failure_reason(PROTOCOLS["paper"], np.zeros(6), np.zeros(6), 0.0) is None
    assert verdict.failure_reason(PROTOCOLS["paper"], far, np.zeros(6), 0.0) == "displacement"


# --------------------------------------------------------------------------------- the push


def fingertip_above_box(test: ShakeTest, gap_m: float) -> tuple[Grasp, int]:
    """Shadow's open hand with the index distal phalanx ``gap_m`` above the box's top face
    (the box under the pad, clear of the middle phalanx), and that body's id."""
    hand, model = test.hand, test.model
    q = hand.pose("open")
    distal = model.body(hand.model_name("robot0:ffdistal")).id
    data = mujoco.MjData(model)
    test.set_grasp_state(data, Grasp(np.eye(3), np.zeros(3), q), q)
    mujoco.mj_kinematics(model, data)
    (capsule,) = [g for g in test.scene.hand_geoms if model.geom_bodyid[g] == distal]
    pad = data.xpos[distal]
    centre = pad + [0.0, -(BOX_HALF_M + model.geom_size[capsule][0] + gap_m), 0.006 + BOX_HALF_M]
    return Grasp(np.eye(3), -centre, q), distal  # the hand moved so that the box sits at the origin


@pytest.mark.parametrize(("gap_m", "pushed"), [(0.0005, True), (0.002, False)])
def test_push_moves_a_link_within_1_mm_by_1_mm_along_the_normal(shadow_box, gap_m, pushed):
    test = shadow_box
    grasp, distal = fingertip_above_box(test, gap_m)
    data = test.data
    test.set_grasp_state(data, grasp, grasp.joint_angles_rad)
    mujoco.mj_forward(test.model, data)
    contacts = test.planned_contacts(data)
    near = contacts.distances_m < 0.001
    assert near.sum() == pushed  # the distal phalanx alone, or nothing, is within 1 mm
    tip = int(np.argmin(contacts.distances_m))
    assert contacts.distances_m[tip] == pytest.approx(gap_m, abs=1e-9)
    np.testing.assert_allclose(contacts.normals[tip], [0.0, -1.0, 0.0], atol=1e-9)
    pregrasp, planned, squeeze = test.joint_targets(grasp)
    np.testing.assert_array_equal(pregrasp, planned)
    np.testing.assert_array_equal(squeeze, planned)  # the pushed joints are start and hold
    # the closest point of the phalanx, carried by its body to the pushed joints
    point = contacts.points_m[tip]
    local = data.xmat[distal].reshape(3, 3).T @ (point - data.xpos[distal])
    test.set_grasp_state(data, grasp, squeeze)
    mujoco.mj_kinematics(test.model, data)
    moved = data.xpos[distal] + data.xmat[distal].reshape(3, 3) @ local - point
    if not pushed:
        np.testing.assert_array_equal(squeeze, grasp.joint_angles_rad)
        return
    assert moved @ contacts.normals[tip] == pytest.approx(0.001, rel=0.05)
    # their gradient step (dq = J^T n) would move this point n^T J J^T n: about 1 cm
    row = contacts.normals[tip] @ contacts.point_jacobians[tip]
    assert 0.008 < row @ row < 0.015


def test_box_grasp_holds_with_the_push_and_loses_the_box_without():
    hand = load_hand("allegro")
    test = ShakeTest(hand, get_object(BOX), "dexgraspnet")
    result = test.run(ALLEGRO_BOX_GRASP)
    assert result.success and result.failure_reason is None, result.failure_reason
    assert result.penetration_m < 0.001 and result.squeeze_source == "dexgraspnet"
    # the shake starts at the pushed joints (no approach, no settle)
    _, _, pushed = test.joint_targets(ALLEGRO_BOX_GRASP)
    assert np.abs(pushed - ALLEGRO_BOX_GRASP.joint_angles_rad).max() > 0.005
    np.testing.assert_allclose(result.settled_state[1 + test.scene.hand_qpos], pushed, atol=1e-12)
    # the same grasp held at its planned joints drops the box in some direction
    unpushed = ShakeTest(hand, get_object(BOX), "dexgraspnet", squeeze=SqueezeRule("none", pregrasp_open_rad=0.0))
    dropped = unpushed.run(ALLEGRO_BOX_GRASP)
    assert not dropped.success and dropped.failure_reason == "contact_lost"
    assert np.nanmax(dropped.displacement_m) > 1.0  # metres: it fell


# -------------------------------------------------------------------------- command lines


def test_command_lines_offer_the_protocol_and_name_the_valid_ones(tmp_path, capsys):
    from cotograsp_gym.benchmarks import run as run_cli
    from cotograsp_gym.benchmarks import score as score_cli

    grasps = tmp_path / "g.npz"
    grasps.write_bytes(b"")
    assert score_cli.parse_args([str(grasps), "--protocol", "dexgraspnet"]).protocol == "dexgraspnet"
    with pytest.raises(SystemExit):
        score_cli.parse_args([str(grasps), "--protocol", "dexgraspnett"])
    err = capsys.readouterr().err
    assert "--protocol 'dexgraspnett' is not one of" in err and "dexgraspnet" in err.split("one of")[1]
    common = ["--planners", "random", "--hands", "shadow", "--objects", BOX, "--out", str(tmp_path / "run")]
    assert run_cli.parse_args([*common, "--protocol", "dexgraspnet"]).protocol == "dexgraspnet"
    with pytest.raises(SystemExit):
        run_cli.parse_args([*common, "--protocol", "dexgraspnett"])
    err = capsys.readouterr().err
    assert "unknown protocol 'dexgraspnett'" in err and "did you mean 'dexgraspnet'" in err
    with pytest.raises(UnknownProtocolError, match="unknown protocol 'isaac'; valid choices: ") as error:
        get_protocol("isaac")
    assert {"paper", "reference", "bench", "dexgraspnet"} <= set(error.value.choices)


# ------------------------------------------------------------------------ an imported file

# Shadow wrapping the can: tests/data/engine_golden.json case 2 with its fingers backed out of
# the can to under 0.5 mm penetration, as ALLEGRO_BOX_GRASP.
SHADOW_CAN_GRASP = Grasp(
    [[0.07828793263982965, 0.9959557800474557, 0.0440804241477498],
     [-0.018996140678408796, -0.04271781693691642, 0.9989065695826963],
     [0.9967497911925076, -0.07903968817124803, 0.01557502653237794]],
    [0.04630220604812823, -0.08052767689486685, -0.007235236988299332],
    [0.33632244252378063, 0.8608431104819773, 0.5792128464842774, 0.8516610040189455,
     -0.10858008485596098, 0.6765071351347088, 0.845160940696296, 1.035236736541379,
     0.3398650601715244, 0.8649704465250532, 0.8404049480623563, 0.46619473310025783,
     0.03484137548050446, 0.03073280307207818, 0.5763045268887851, 0.6023371779413093,
     0.962694430105212, 1.0096902534351901, 0.025724787905206936, 0.03617769725116518,
     0.42602219834395255, -1.442651839992511],
)


def can_decomposed_obj(radius_m: float = 0.033, half_length_m: float = 0.06, sides: int = 64) -> str:
    """primitives/can as DexGraspNet's coacd/decomposed.obj: one convex piece (an 'o' group),
    a 64-sided prism in metres."""
    angles = 2 * np.pi * np.arange(sides) / sides
    rings = [(radius_m * np.cos(a), radius_m * np.sin(a), z) for z in (-half_length_m, half_length_m) for a in angles]
    vertices = [*rings, (0.0, 0.0, -half_length_m), (0.0, 0.0, half_length_m)]
    faces = []
    for i in range(sides):
        j = (i + 1) % sides
        faces += [(i, j, sides + j), (i, sides + j, sides + i), (2 * sides, j, i), (2 * sides + 1, sides + i, sides + j)]
    return ("o piece0\n" + "".join(f"v {x:.9f} {y:.9f} {z:.9f}\n" for x, y, z in vertices)
            + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces))


def dexgraspnet_entry(grasp: Grasp) -> dict:
    """One grasp of a DexGraspNet file (``{"qpos": {...}, "scale": 1}``) expressing ``grasp``."""
    from cotograsp_gym.grasp_files.conventions import load_import_map, matrix_to_euler_sxyz, pose_matrix

    mapping = load_import_map("shadow", "dexgraspnet")
    root = pose_matrix(grasp.rotation, grasp.translation_m) @ np.linalg.inv(mapping.root_to_palm)
    qpos = dict(zip(mapping.section["translation_keys"], root[:3, 3].tolist()))
    qpos.update(zip(mapping.section["rotation_keys"], matrix_to_euler_sxyz(root[:3, :3]).tolist()))
    qpos.update(zip(mapping.file_joint_names, mapping.to_file(grasp.joint_angles_rad).tolist()))
    return {"qpos": qpos, "scale": 1.0}


def test_an_imported_dexgraspnet_file_is_checked_grasp_by_grasp(tmp_path):
    """A DexGraspNet file (data/dataset/<code>.npy beside data/meshdata/<code>/coacd/) read by
    the importer and scored under the protocol: the held wrap passes, the open hand far from
    the object fails with the reason."""
    import cotograsp_gym
    from cotograsp_gym.grasp_files.dexgraspnet import read_dexgraspnet

    mesh = tmp_path / "data" / "meshdata" / "can" / "coacd" / "decomposed.obj"
    mesh.parent.mkdir(parents=True)
    mesh.write_text(can_decomposed_obj())
    far = Grasp(np.eye(3), [0.2, 0.2, 0.2], load_hand("shadow").pose("open"))
    entries = np.empty(2, dtype=object)
    entries[0], entries[1] = dexgraspnet_entry(SHADOW_CAN_GRASP), dexgraspnet_entry(far)
    (tmp_path / "data" / "dataset").mkdir(parents=True)
    np.save(tmp_path / "data" / "dataset" / "can.npy", entries, allow_pickle=True)
    table = read_dexgraspnet(tmp_path / "data" / "dataset" / "can.npy", allow_pickle=True)
    frame = cotograsp_gym.score(table, protocol="dexgraspnet", cache_dir=str(tmp_path / "cache"))
    assert list(frame["status"]) == ["ok", "ok"] and set(frame["protocol"]) == {"dexgraspnet"}
    assert list(frame["is_success"]) == [True, False]
    assert frame["failure_reason"].isna().tolist() == [True, False]
    assert frame.iloc[1]["failure_reason"] == "contact_lost"
    assert frame.iloc[0]["penetration_m"] < 0.001 and frame.iloc[0]["squeeze_source"] == "dexgraspnet"
