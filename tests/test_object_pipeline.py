"""The object pipeline: generated default set, mesh folders, repair, cache, SDF, MuJoCo, env.

Fast tests use a temporary cache and small objects (the ``default-quick`` subset is built
once per session, ~10 s). Everything that builds the full default set is ``slow``.
Broken meshes are generated here, in the tests' own temporary folders.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from cotograsp_gym.errors import AssetNotFoundError, CoToGraspError, UnknownObjectError
from cotograsp_gym.hands import load_hand
from cotograsp_gym.objects import (
    SURFACE_POOL_POINTS,
    MeshObjectSpec,
    MeshPiece,
    add_object_body,
    available_object_sets,
    build_object_set,
    folder_meshes,
    get_object,
    load_object_set,
    open_object_set,
    resolve_objects,
)
from cotograsp_gym.objects import cache as object_cache
from cotograsp_gym.objects.generators import generate_pieces, union_mesh
from cotograsp_gym.objects.meshes import (
    InvalidMeshError,
    mass_properties,
    read_mesh_file,
    units_scale,
)
from cotograsp_gym.objects.repair import repair_mesh
from cotograsp_gym.objects.sdf import build_sdf_grid, exact_signed_distance_m
from cotograsp_gym.objects.sources import _generated_catalogue
from cotograsp_gym.paths import CACHE_ENV_VAR, cache_root
from cotograsp_gym.sim.scene import ContactMaterial, PhysicsOptions, build_grasp_scene

HANDS = ("shadow", "allegro")
DEFAULT_NAMES = list(_generated_catalogue("default")["entries"])
QUICK_NAMES = _generated_catalogue("default")["subsets"]["default-quick"]
MATERIAL = ContactMaterial((1.0, 0.005, 0.0001), 4)


@pytest.fixture(scope="session")
def quick_cache(tmp_path_factory) -> Path:
    """A cache holding the default-quick objects, built once for the session."""
    root = tmp_path_factory.mktemp("object_cache")
    records = build_object_set("default-quick", cache_dir=root)
    assert [r.error for r in records] == [""] * len(QUICK_NAMES)
    return root


@pytest.fixture(scope="session")
def quick_objects(quick_cache) -> tuple[MeshObjectSpec, ...]:
    return load_object_set("default-quick", cache_dir=quick_cache)


# ------------------------------------------------------------------ cache root


def test_cache_root_explicit_then_env_then_user_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV_VAR, str(tmp_path / "from_env"))
    assert cache_root(tmp_path / "explicit") == (tmp_path / "explicit").resolve()
    assert cache_root() == (tmp_path / "from_env").resolve()
    monkeypatch.delenv(CACHE_ENV_VAR)
    assert cache_root().name == "cotograsp-gym"
    monkeypatch.setenv(CACHE_ENV_VAR, "  ")  # empty counts as unset
    assert cache_root().name == "cotograsp-gym"


# ------------------------------------------------------------------ the generated set


def test_default_set_definition_and_subsets():
    assert {"default", "default-quick", "primitives"} <= set(available_object_sets())
    assert len(DEFAULT_NAMES) >= 40
    assert 6 <= len(QUICK_NAMES) <= 10 and set(QUICK_NAMES) <= set(DEFAULT_NAMES)
    kinds = {e["kind"] for e in _generated_catalogue("default")["entries"].values()}
    for kind in (
        "box",
        "cylinder",
        "bottle",
        "ellipsoid",
        "capsule",
        "mug",
        "bowl",
        "ring",
        "boxes",
        "wedge",
        "mallet",
    ):
        assert kind in kinds


def test_every_default_object_generates_a_watertight_household_solid():
    """All generators, without the cache: sizes 2-25 cm, one watertight part, c range."""
    convexities = []
    for name, entry in _generated_catalogue("default")["entries"].items():
        pieces = generate_pieces(name, entry["kind"], entry["params"], entry.get("seed", 0))
        vertices, faces = union_mesh(pieces)
        _, _, report = repair_mesh(vertices, faces, name, merge_digits=None)
        assert report.notes == [], (name, report.notes)
        size = np.ptp(vertices, axis=0)
        assert 0.0199 <= size.max() <= 0.2501, (name, size)
        volume = mass_properties(vertices, faces)[0]
        assert volume > 0.0
        from scipy.spatial import ConvexHull

        convexities.append(volume / ConvexHull(vertices).volume)
        # the convex pieces cover the solid: their hulls' volume is at least its volume
        hulls = sum(ConvexHull(p).volume for p in pieces)
        assert hulls >= 0.98 * volume, name
    assert min(convexities) < 0.4 and max(convexities) > 0.99
    assert sum(c < 0.4 for c in convexities) >= 8  # a real non-convex tail


def test_generators_are_deterministic_and_check_their_parameters():
    entry = _generated_catalogue("default")["entries"]["potato_01"]
    first = generate_pieces("potato_01", "potato", entry["params"], entry["seed"])
    again = generate_pieces("potato_01", "potato", entry["params"], entry["seed"])
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    other = generate_pieces("potato_01", "potato", entry["params"], entry["seed"] + 1)
    assert not np.array_equal(first[1], other[1])
    with pytest.raises(ValueError, match="unknown parameters \\['radus_m'\\]"):
        generate_pieces("x", "capsule", {"radius_m": 0.01, "half_length_m": 0.02, "radus_m": 1})
    with pytest.raises(ValueError, match="missing parameter 'half_length_m'"):
        generate_pieces("x", "capsule", {"radius_m": 0.01})
    with pytest.raises(ValueError, match="unknown generator kind 'teapot'"):
        generate_pieces("x", "teapot", {})


# ------------------------------------------------------------------ processed objects


def test_quick_objects_are_processed_and_cached(quick_cache, quick_objects):
    assert [o.id for o in quick_objects] == [f"default/{n}" for n in QUICK_NAMES]
    for obj in quick_objects:
        assert isinstance(obj, MeshObjectSpec)
        assert all(isinstance(p, MeshPiece) for p in obj.pieces)
        meta = obj.meta
        folder = object_cache.entry_dir(quick_cache, meta["key"])
        assert (folder / "meta.json").is_file() and (folder / "arrays.npz").is_file()
        # loading never runs code: plain arrays only, no pickles
        with np.load(folder / "arrays.npz", allow_pickle=False) as data:
            assert all(data[k].dtype != object for k in data.files)
        json.loads((folder / "meta.json").read_text())
        assert meta["volume_m3"] > 0.0 and 0.0 < meta["convexity"] <= 1.0 + 1e-9
        assert obj.volume_m3 == meta["volume_m3"]
        # centred at the bounding-box centre: symmetric extent about the origin
        vertices, _faces = obj.mesh
        np.testing.assert_allclose(vertices.max(axis=0), obj.half_extent_m, atol=1e-9)
        np.testing.assert_allclose(vertices.min(axis=0), -obj.half_extent_m, atol=1e-9)
        assert obj.bounding_radius_m <= np.linalg.norm(obj.half_extent_m) + 1e-12
        assert meta["sdf_error_max_m"] < 1e-3  # outside, within 1 cm of the surface
        assert meta["sdf_error_inside_max_m"] < 1.5e-3


def test_cache_hit_is_identical(quick_cache, quick_objects):
    """(Its speed is measured by benchmarks/measurements/bench_cache_speed.py, not asserted here.)"""
    from cotograsp_gym.objects import sources as objects_module

    memo = dict(objects_module._OBJECT_MEMO)
    objects_module._OBJECT_MEMO.clear()
    try:
        records = build_object_set("default-quick", cache_dir=quick_cache)
        assert all(r.cached and not r.error for r in records)
        fresh = get_object("default/mug_01", cache_dir=quick_cache)
        old = next(o for o in quick_objects if o.id == "default/mug_01")
        assert fresh is not old
        np.testing.assert_array_equal(fresh.surface_pool[0], old.surface_pool[0])
        np.testing.assert_array_equal(fresh.sdf.values_m, old.sdf.values_m)
    finally:
        objects_module._OBJECT_MEMO.update(memo)


def test_cache_key_is_stable_and_tracks_every_input():
    source = object_cache.generated_source("box", {"size_m": [0.05, 0.05, 0.05]}, 0)
    key = object_cache.cache_key(source, {"pool_points": 8192})
    assert key == object_cache.cache_key(source, {"pool_points": 8192})
    assert len(key) == 16 and int(key, 16) >= 0
    other = object_cache.generated_source("box", {"size_m": [0.05, 0.05, 0.051]}, 0)
    assert object_cache.cache_key(other, {"pool_points": 8192}) != key
    assert object_cache.cache_key(source, {"pool_points": 4096}) != key


def test_build_false_raises_asset_not_found_quoting_the_command(tmp_path):
    with pytest.raises(AssetNotFoundError, match="build-cache default"):
        get_object("default/dice_01", cache_dir=tmp_path, build=False)


def test_surface_pool_on_the_surface_with_outward_normals(quick_objects):
    for obj in quick_objects:
        points, normals = obj.surface_pool
        assert points.shape == (SURFACE_POOL_POINTS, 3) and normals.shape == points.shape
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
        vertices, faces = obj.mesh
        assert np.abs(exact_signed_distance_m(vertices, faces, points[:500])).max() < 1e-7
        step = 2e-3  # 2 mm out along the normal is ~2 mm outside (flat to 0.5 mm)
        outside = obj.signed_distance_m(points + step * normals)
        assert np.median(outside) == pytest.approx(step, abs=2e-4), obj.id
        assert np.mean(outside > 0.0) > 0.98, obj.id
        assert np.mean(obj.signed_distance_m(points - 1e-3 * normals) < 0.0) > 0.98, obj.id
        # the grid's gradient agrees with the face normals on most of the surface
        agree = np.sum(obj.surface_normals_at(points) * normals, axis=1)
        assert np.median(agree) > 0.99, obj.id


def test_sdf_grid_accuracy(quick_objects):
    """(Its query speed is measured by benchmarks/measurements/bench_cache_speed.py, not asserted here.)"""
    obj = next(o for o in quick_objects if o.id == "default/mug_01")
    vertices, faces = obj.mesh
    points, normals = obj.surface_pool
    rng = np.random.default_rng(3)
    probe = points[:3000] + rng.uniform(-0.01, 0.01, (3000, 1)) * normals[:3000]
    exact = exact_signed_distance_m(vertices, faces, probe)
    error = np.abs(obj.signed_distance_m(probe) - exact)
    outside = exact >= 0.0
    assert error[outside].max() < 1e-3 and np.percentile(error[outside], 99) < 5e-4
    assert error[~outside].max() < 1.5e-3
    # beyond the grid: an upper bound, within 1 cm at 25-40 cm away
    far = np.array([[0.3, 0.0, 0.0], [0.0, -0.4, 0.1]])
    excess = obj.signed_distance_m(far) - exact_signed_distance_m(vertices, faces, far)
    assert np.all(excess >= -1e-9) and np.all(excess < 0.01)


def test_sdf_grid_of_a_plane_is_exact():
    import trimesh

    box = trimesh.creation.box((0.04, 0.03, 0.02))
    grid = build_sdf_grid(np.asarray(box.vertices), np.asarray(box.faces))
    points = np.array([[0.0, 0.0, 0.013], [0.025, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(grid.signed_distance_m(points), [0.003, 0.005, -0.01], atol=1e-6)


# ------------------------------------------------------------------ MuJoCo


@pytest.mark.parametrize("hand", HANDS)
def test_quick_objects_compile_with_the_hand_and_stand_still(hand, quick_objects):
    hand_spec = load_hand(hand)
    for obj in quick_objects:
        _assert_compiles_and_stands_still(hand_spec, obj)


def _assert_compiles_and_stands_still(hand_spec, obj) -> None:
    scene = build_grasp_scene(hand_spec, obj, PhysicsOptions(), MATERIAL, 0.1)
    model = scene.model
    assert model.body_mass[scene.object_body] == pytest.approx(0.1, rel=1e-12)
    assert len(scene.object_geoms) == len(obj.pieces)
    assert all(
        int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_MESH) for g in scene.object_geoms
    )
    data = mujoco.MjData(model)
    # the hand far away: nothing touches the object
    data.qpos[scene.palm_qpos : scene.palm_qpos + 3] = [1.0, 1.0, 1.0]
    data.mocap_pos[0] = [1.0, 1.0, 1.0]
    mujoco.mj_forward(model, data)
    start = data.qpos[scene.object_qpos : scene.object_qpos + 7].copy()
    objects = set(scene.object_geoms.tolist())
    for _ in range(round(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        for c in range(data.ncon):
            assert not {int(data.contact[c].geom1), int(data.contact[c].geom2)} & objects
    moved = data.qpos[scene.object_qpos : scene.object_qpos + 7] - start
    assert np.abs(moved).max() < 1e-9, obj.id
    assert np.abs(data.qvel[scene.object_dof : scene.object_dof + 6]).max() < 1e-9


def test_explicit_inertia_matches_the_mesh(quick_objects):
    obj = next(o for o in quick_objects if o.id == "default/mug_01")
    spec = mujoco.MjSpec()
    add_object_body(spec, obj, "object", 0.1)
    model = spec.compile()
    body = model.body("object").id
    np.testing.assert_allclose(model.body_ipos[body], obj.com_m, atol=1e-9)
    eigen = np.sort(np.linalg.eigvalsh(0.1 * obj.inertia_per_kg_m2))
    np.testing.assert_allclose(np.sort(model.body_inertia[body]), eigen, rtol=1e-6)


# ------------------------------------------------------------------ the environment


@pytest.mark.parametrize("hand", HANDS)
def test_env_runs_on_the_quick_objects(hand, quick_cache, monkeypatch):
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

    monkeypatch.setenv(CACHE_ENV_VAR, str(quick_cache))
    env = CoToGraspEnv(hand=hand, objects="default-quick")
    assert [o.id for o in env.objects] == [f"default/{n}" for n in QUICK_NAMES]
    touched = 0
    for obj in env.objects:
        observation, _ = env.reset(seed=0, options={"object": obj.id})
        assert env.observation_space.contains(observation)
        _, reward, _, _, info = env.step_grasp(_contact_grasp(env.hand, obj))
        assert info["object"] == obj.id and np.isfinite(reward)
        touched += bool(info["achieved_zones_pre"])
        env.reset(seed=1, options={"object": obj.id})
        _, reward, _, _, info = env.step(env.action_space.sample())
        assert np.isfinite(reward)
    assert touched >= len(env.objects) - 1


def _contact_grasp(hand, obj):
    """The open palm 3 mm from the object's surface, facing it; far away if the ray along
    the palm normal through the centre misses the object (a ring's hole)."""
    from cotograsp_gym.grasp import Grasp

    direction = -hand.palm_normal  # from the object's centre towards the palm
    distances = np.linspace(0.3, 0.0, 3001)
    inside = obj.signed_distance_m(distances[:, None] * direction[None, :]) <= 0.0
    if not inside.any():
        return Grasp(np.eye(3), [0.5, 0.0, 0.0], hand.pose("open"))
    contact = (distances[np.argmax(inside)] + 0.003) * direction
    return Grasp(np.eye(3), contact - hand.palm_contact_point_m, hand.pose("open"))


# ------------------------------------------------------------------ mesh folders


def _write(mesh, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)
    return path


@pytest.fixture()
def scans(tmp_path) -> Path:
    """A folder of small meshes: good ones (some in mm, some to repair) and broken ones."""
    import trimesh

    folder = tmp_path / "scans"
    # good, metres
    _write(trimesh.creation.box((0.05, 0.04, 0.03)), folder / "box_m.stl")
    # good, millimetres (a 6 x 6 x 9 cm cylinder written in mm)
    can = trimesh.creation.cylinder(radius=30.0, height=90.0, sections=24)
    _write(can, folder / "can_mm.ply")
    # a hole: an icosphere with two adjacent triangles removed (YCB-style nested layout)
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    holed = trimesh.Trimesh(ball.vertices, np.delete(ball.faces, [0, 1], axis=0), process=False)
    _write(holed, folder / "ball_holed" / "google_16k" / "textured.obj")
    # a sliver: a box plus a loose, tiny, open triangle
    box = trimesh.creation.box((0.06, 0.02, 0.02))
    sliver = trimesh.Trimesh(
        np.vstack([box.vertices, [[0.1, 0.1, 0.1], [0.1001, 0.1, 0.1], [0.1, 0.1001, 0.1]]]),
        np.vstack([box.faces, [[8, 9, 10]]]),
        process=False,
    )
    _write(sliver, folder / "bar_sliver.obj")
    # a union of overlapping closed convex parts (as pybullet's random_urdfs)
    a = trimesh.creation.box((0.08, 0.02, 0.02))
    b = trimesh.creation.box((0.02, 0.02, 0.06))
    b.apply_translation((0.03, 0.0, 0.03))
    _write(trimesh.util.concatenate([a, b]), folder / "parts.obj")
    # broken: empty, garbage, flat, absurd size, non-manifold, open and curved boundary
    (folder / "empty.obj").write_text("")
    (folder / "garbage.ply").write_bytes(b"ply\nformat nonsense\n\x00\x01")
    flat = trimesh.Trimesh(
        [[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0.05, 0.05, 0]],
        [[0, 1, 2], [1, 3, 2], [0, 2, 1], [1, 2, 3]],
        process=False,
    )
    _write(flat, folder / "flat.stl")
    _write(trimesh.creation.box((3.0, 3.0, 3.0)), folder / "huge.stl")
    fin = trimesh.creation.box((0.04, 0.04, 0.04))
    fin = trimesh.Trimesh(
        np.vstack([fin.vertices, [[0.0, 0.0, 0.08]]]),
        np.vstack([fin.faces, [[int(fin.faces[0][0]), int(fin.faces[0][1]), 8]]]),
        process=False,
    )
    _write(fin, folder / "fin.obj")
    saddle = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    keep = ~(
        (np.abs(saddle.triangles_center[:, 0]) < 0.012)
        | (np.abs(saddle.triangles_center[:, 1]) < 0.012)
    )
    _write(trimesh.Trimesh(saddle.vertices, saddle.faces[keep], process=False), folder / "torn.obj")
    return folder


BAD = {
    "empty": "empty file",
    "garbage": "unreadable",
    "flat": "no volume",
    "huge": "absurd size",
    "fin": "non-manifold",
    "torn": "",  # some clear reason
}


def test_folder_set_loads_good_meshes_and_skips_bad_ones_with_reasons(scans, tmp_path):
    names = folder_meshes(scans)
    assert "ball_holed" in names  # nested one level: named by its sub-folder
    opened = open_object_set(scans, cache_dir=tmp_path / "cache")
    assert opened.name == "folder:scans"
    good = {o.id.rpartition("/")[2]: o for o in opened.objects}
    assert set(good) == {"box_m", "can_mm", "ball_holed", "bar_sliver", "parts"}
    skipped = {s.id.rpartition("/")[2]: s for s in opened.skipped}
    assert set(skipped) == set(BAD)
    for name, expected in BAD.items():
        assert expected in skipped[name].reason, (name, skipped[name].reason)
        assert skipped[name].file.startswith(name)
    for obj in opened.objects:
        assert obj.id.startswith("folder:scans/") and str(scans) not in obj.id
        assert obj.meta["volume_m3"] > 0
    # units: the mm can is 6 x 6 x 9 cm, and the rescale is recorded
    np.testing.assert_allclose(2 * good["can_mm"].half_extent_m, [0.06, 0.06, 0.09], rtol=1e-3)
    assert "millimetres" in good["can_mm"].meta["units_note"]
    assert any("filled" in n for n in good["ball_holed"].meta["repair_notes"])
    assert any("sliver" in n for n in good["bar_sliver"].meta["repair_notes"])
    assert good["parts"].meta["decomposition"] == "parts" and len(good["parts"].pieces) == 2
    assert any("fused" in n for n in good["parts"].meta["repair_notes"])
    # ids resolve after opening; the env's resolve_objects accepts the folder path
    assert get_object("folder:scans/box_m", cache_dir=tmp_path / "cache").id == "folder:scans/box_m"
    with pytest.raises(UnknownObjectError, match="did you mean 'folder:scans/box_m'"):
        get_object("folder:scans/box_n", cache_dir=tmp_path / "cache")
    for obj in opened.objects:
        _assert_compiles_and_stands_still(load_hand("allegro"), obj)


def test_folder_set_through_resolve_objects(scans, tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV_VAR, str(tmp_path / "cache"))
    objects = resolve_objects(str(scans))
    assert len(objects) == 5
    assert resolve_objects(scans) is objects  # cached per set and cache root


def test_non_convex_mesh_gets_a_coacd_decomposition(tmp_path):
    import trimesh

    a = trimesh.creation.box((0.1, 0.03, 0.02))
    b = trimesh.creation.box((0.02, 0.03, 0.08))
    b.apply_translation((0.04, 0.0, 0.05))
    union = trimesh.boolean.union([a, b], engine="manifold")
    path = _write(union, tmp_path / "bracket" / "bracket.obj")
    opened = open_object_set(path.parent, cache_dir=tmp_path / "cache")
    (obj,) = opened.objects
    assert obj.meta["decomposition"] == "coacd" and len(obj.pieces) >= 2
    assert obj.convexity < 0.6


def test_mesh_errors_name_the_file_and_the_problem(tmp_path):
    with pytest.raises(InvalidMeshError, match=r"nothing\.obj: file not found"):
        read_mesh_file(tmp_path / "nothing.obj")
    with pytest.raises(InvalidMeshError, match="unknown mesh format '.fbx'"):
        read_mesh_file(tmp_path / "model.fbx")
    error = InvalidMeshError("a.stl", "no volume")
    assert isinstance(error, CoToGraspError) and isinstance(error, ValueError)
    assert str(error) == "a.stl: no volume"


def test_units_rule():
    assert units_scale(0.12)[0] == 1.0
    scale, note = units_scale(120.0, source="mug.stl")
    assert scale == 0.001 and "millimetres" in note
    with pytest.raises(InvalidMeshError, match="absurd size"):
        units_scale(3.0, source="x.stl")
    with pytest.raises(InvalidMeshError, match="absurd size"):
        units_scale(1e6)
    assert units_scale(12.0, units="cm")[0] == 0.01
    assert units_scale(8.0, units="scale:0.015")[0] == 0.015
    with pytest.raises(InvalidMeshError, match="absurd size"):
        units_scale(0.12, units="mm")
    with pytest.raises(ValueError, match="units 'inch'"):
        units_scale(1.0, units="inch")


def test_pybullet_urdf_layout_is_read(tmp_path):
    import trimesh

    from cotograsp_gym.objects.sources import _urdf_mesh

    folder = tmp_path / "random_urdfs" / "007"
    parts = trimesh.util.concatenate(
        [
            trimesh.creation.box((4.0, 1.0, 1.0)),
            trimesh.creation.icosphere(radius=1.0).apply_translation((2, 0, 0)),
        ]
    )
    _write(parts, folder / "007.obj")
    (folder / "007.urdf").write_text(
        '<robot name="x"><link name="l"><collision><geometry>'
        '<mesh filename="007.obj" scale="0.015 0.015 0.015"/></geometry></collision></link></robot>'
    )
    mesh, scale = _urdf_mesh(folder / "007.urdf")
    assert mesh == folder / "007.obj" and scale == 0.015
    processed = object_cache.build_from_file(
        "k" * 16, mesh, units=f"scale:{scale}", decomposition="parts"
    )
    assert len(processed.pieces) == 2 and processed.meta["decomposition"] == "parts"


def test_pybullet_set_needs_the_package():
    try:
        import pybullet_data  # noqa: F401
    except ImportError:
        with pytest.raises(AssetNotFoundError, match="cotograsp-gym\\[pybullet\\]"):
            open_object_set("pybullet")
    else:  # pragma: no cover - only with the optional extra
        opened = open_object_set("pybullet")
        assert opened.objects


# ------------------------------------------------------------------ command line, imports


def test_cli_build_cache_list_and_show(scans, tmp_path, capsys):
    from cotograsp_gym.objects.figures import main

    cache = str(tmp_path / "cache")
    sheet = tmp_path / "sheet.png"
    assert main(["--cache-dir", cache, "build-cache", str(scans), "--sheet", str(sheet)]) == 0
    out = capsys.readouterr().out
    assert "SKIPPED: " in out and "contact sheet" in out and sheet.stat().st_size > 1000
    assert main(["--cache-dir", cache, "list", "folder:scans"]) == 0
    assert "folder:scans/can_mm" in capsys.readouterr().out
    assert main(["--cache-dir", cache, "list", "default-quick"]) == 0
    assert "(not built)" in capsys.readouterr().out
    assert (
        main(["--cache-dir", cache, "show", "folder:scans/box_m", "--out", str(tmp_path / "b.png")])
        == 0
    )
    assert "decomposition" in capsys.readouterr().out
    assert (tmp_path / "b.png").is_file()
    assert main(["list"]) == 0
    assert "default-quick" in capsys.readouterr().out


def test_objects_module_imports_no_heavy_mesh_library():
    code = (
        "import sys, cotograsp_gym, cotograsp_gym.objects.sets\n"
        "heavy = [m for m in ('torch', 'trimesh', 'igl', 'coacd', 'manifold3d') if m in sys.modules]\n"
        "print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# ------------------------------------------------------------------ slow: the full set


@pytest.mark.slow
def test_full_default_set_builds_compiles_stands_still_and_runs_the_env(tmp_path, monkeypatch):
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

    records = build_object_set("default", cache_dir=tmp_path)
    assert all(not r.error for r in records) and len(records) == len(DEFAULT_NAMES)
    objects = load_object_set("default", cache_dir=tmp_path)
    convexity = [o.convexity for o in objects]
    assert min(convexity) < 0.4 and max(convexity) > 0.99
    for hand in HANDS:
        for obj in objects:
            _assert_compiles_and_stands_still(load_hand(hand), obj)
    monkeypatch.setenv(CACHE_ENV_VAR, str(tmp_path))
    for hand in HANDS:
        env = CoToGraspEnv(hand=hand, objects="default")
        for obj in env.objects:
            env.reset(seed=0, options={"object": obj.id})
            _, reward, _, _, info = env.step_grasp(_contact_grasp(env.hand, obj))
            assert np.isfinite(reward) and info["object"] == obj.id
