"""Pre-decomposed objects (one OBJ whose ``o`` groups are convex pieces, as DexGraspNet's
``coacd/decomposed.obj`` and BODex's ``coacd.obj``): the pieces are the collision geoms as
they are, their union is the surface, the scale is part of the key, bad files are named."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from cotograsp_gym.errors import AssetNotFoundError
from cotograsp_gym.objects import add_object_body
from cotograsp_gym.objects import sources as objects_module
from cotograsp_gym.objects.meshes import InvalidMeshError
from cotograsp_gym.objects.predecomposed import object_name, predecomposed_object

FIXTURE = Path(__file__).resolve().parent / "data" / "predecomposed_l.obj"
SCALE = 0.08  # the L's longest side is 1 in the file: 8 cm
# The fixture's two boxes (file units): 1 x 0.3333 x 0.3334 and 0.3333 x 0.6667 x 0.3334.
BOXES = [((-0.5, -0.5, -0.1667), (0.5, -0.1667, 0.1667)),
         ((-0.5, -0.1667, -0.1667), (-0.1667, 0.5, 0.1667))]  # fmt: skip


def _corners(low, high, scale):
    return (
        np.array(
            [
                [x, y, z]
                for x in (low[0], high[0])
                for y in (low[1], high[1])
                for z in (low[2], high[2])
            ]
        )
        * scale
    )


def _same_points(a, b, atol):
    """Whether two (n, 3) point sets are equal up to order."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return False
    return bool(np.all(np.min(np.linalg.norm(a[:, None] - b[None], axis=2), axis=1) <= atol))


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("predecomposed_cache")


@pytest.fixture(scope="module")
def l_object(cache):
    from cotograsp_gym.objects import decomposition, repair

    with pytest.MonkeyPatch.context() as patch:
        # Loaded without repair and without a second decomposition: either would fail here.
        def refuse(*args, **kwargs):
            raise AssertionError("a pre-decomposed object was repaired or re-decomposed")

        patch.setattr(decomposition, "convex_decomposition", refuse)
        patch.setattr(repair, "repair_mesh", refuse)
        patch.setattr(repair, "_repair", refuse)
        return predecomposed_object(FIXTURE, scale=SCALE, cache_dir=cache)


def test_the_pieces_are_the_file_groups_as_they_are(l_object):
    assert l_object.id == "predecomposed/predecomposed_l@0.08"
    assert l_object.meta["decomposition"] == "pre-decomposed"
    assert l_object.meta["repair_notes"] == []
    assert l_object.meta["piece_names"] == ["piece_0", "piece_1"]
    assert len(l_object.pieces) == 2
    centre = np.array(l_object.meta["centre_offset_m"])
    for piece, (low, high) in zip(l_object.pieces, BOXES):
        assert _same_points(piece.vertices_m + centre, _corners(low, high, SCALE), 1e-12)


def test_the_pieces_are_the_collision_geoms_of_the_mujoco_body(l_object):
    spec = mujoco.MjSpec()
    add_object_body(spec, l_object, "object", 0.1)
    model = spec.compile()
    body = model.body("object").id
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
    assert len(geoms) == len(l_object.pieces)
    for geom, piece in zip(geoms, l_object.pieces):
        assert model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH
        mesh = model.geom_dataid[geom]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        local = model.mesh_vert[start : start + count].astype(float)
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, model.geom_quat[geom])
        world = local @ rotation.reshape(3, 3).T + model.geom_pos[geom]
        assert _same_points(world, piece.vertices_m, 1e-6)  # MuJoCo stores float32


def test_the_union_is_the_surface_of_the_pool_and_the_sdf(l_object):
    expected_m3 = sum(np.prod(np.subtract(high, low)) for low, high in BOXES) * SCALE**3
    # the union's pieces are grown by 20 um to fuse (as generated objects): +0.4 % here
    assert l_object.volume_m3 == pytest.approx(expected_m3, rel=0.01)
    assert l_object.meta["union_components"] == 1
    from cotograsp_gym.objects.sdf import exact_signed_distance_m

    points, normals = l_object.surface_pool
    vertices, faces = l_object.mesh
    assert np.abs(exact_signed_distance_m(vertices, faces, points)).max() < 1e-9
    # the grid's trilinear error is largest at the boxes' edges: under one node spacing
    assert np.abs(l_object.signed_distance_m(points)).max() < l_object.meta["sdf_spacing_m"]
    # the shared face y = -0.1667 is inside the union: no pool point on it between the boxes
    centre = np.array(l_object.meta["centre_offset_m"])
    world = points + centre
    seam = np.abs(world[:, 1] + 0.1667 * SCALE) < 1e-4
    between = (world[:, 0] > -0.49 * SCALE) & (world[:, 0] < -0.18 * SCALE)
    inner = seam & between & (np.abs(world[:, 2]) < 0.16 * SCALE)
    assert not inner.any()
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)


def test_a_second_open_reads_the_cache_and_the_scale_is_in_the_key(l_object, cache, monkeypatch):
    from cotograsp_gym.objects import predecomposed

    assert predecomposed_object(FIXTURE, scale=SCALE, cache_dir=cache) is l_object
    monkeypatch.setattr(objects_module, "_OBJECT_MEMO", {})
    monkeypatch.setattr(predecomposed, "build_predecomposed", None)  # a build would fail
    again = predecomposed_object(FIXTURE, scale=SCALE, cache_dir=cache, build=False)
    assert again.meta["key"] == l_object.meta["key"]
    with pytest.raises(AssetNotFoundError, match="not in the object cache"):
        predecomposed_object(FIXTURE, scale=0.1, cache_dir=cache, build=False)


def test_another_scale_is_another_object(l_object, tmp_path):
    bigger = predecomposed_object(FIXTURE, scale=0.1, cache_dir=tmp_path)
    assert bigger.meta["key"] != l_object.meta["key"]
    assert bigger.id == "predecomposed/predecomposed_l@0.1"
    ratio = bigger.meta["hull_volume_m3"] / l_object.meta["hull_volume_m3"]
    assert ratio == pytest.approx((0.1 / SCALE) ** 3, rel=0.01)


# ------------------------------------------------------------------ bad input


def _write(tmp_path, text, name="bad.obj"):
    path = tmp_path / name
    path.write_text(text)
    return path


_CUBE = (
    "\n".join(f"v {x} {y} {z}" for x in (0, 1) for y in (0, 1) for z in (0, 1))
    + "\nf 1 2 4\nf 1 4 3\nf 5 7 8\nf 5 8 6\nf 1 5 6\nf 1 6 2\nf 3 4 8\nf 3 8 7\n"
)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (_CUBE, "no 'o' groups"),
        ("o a\n" + _CUBE.replace("v 1 1 1", "v nan 1 1"), "vertex 8 has a NaN"),
        ("o a\n" + _CUBE + "f 1 2 99\n", "face index 99 out of range"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\no a\n" + _CUBE, "a face before the first 'o'"),
        (
            "o flat\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n",
            "'flat'.*not a solid|'flat' is flat",
        ),
        ("o empty\nv 0 0 0\n", "'empty' has no faces"),
    ],
)
def test_bad_files_get_clear_errors(tmp_path, text, match):
    with pytest.raises(InvalidMeshError, match=match):
        predecomposed_object(_write(tmp_path, text), scale=0.1, cache_dir=tmp_path / "c")


def test_a_non_convex_group_is_refused_by_name(tmp_path):
    # One group holding a box with a dent: two of its vertices lie well inside its hull.
    low, high = (-0.5, -0.5, -0.2), (0.5, 0.5, 0.2)
    corners = _corners(low, high, 1.0)
    dent = np.array([[0.0, 0.0, -0.1], [0.0, 0.0, 0.1]])
    points = np.concatenate([corners, dent])
    lines = ["o the_whole_l"] + [f"v {x} {y} {z}" for x, y, z in points]
    lines += [f"f {a} {b} {c}" for a, b, c in ((1, 2, 9), (3, 4, 10), (5, 6, 9), (7, 8, 10))]
    with pytest.raises(InvalidMeshError, match="'the_whole_l' is not convex: a vertex lies"):
        predecomposed_object(_write(tmp_path, "\n".join(lines)), scale=0.1, cache_dir=tmp_path)


@pytest.mark.parametrize("scale", [0.0, -0.1, float("nan"), float("inf"), True, "0.1"])
def test_a_bad_scale_is_named(tmp_path, scale):
    with pytest.raises((TypeError, ValueError), match=f"scale must be a positive.*{scale!r}"):
        predecomposed_object(FIXTURE, scale=scale, cache_dir=tmp_path)


def test_an_absurd_scale_a_missing_file_and_another_format(tmp_path):
    with pytest.raises(InvalidMeshError, match="absurd size: longest side 10 m at scale 10"):
        predecomposed_object(FIXTURE, scale=10.0, cache_dir=tmp_path)
    with pytest.raises(InvalidMeshError, match="file not found"):
        predecomposed_object(tmp_path / "nothing.obj", cache_dir=tmp_path)
    with pytest.raises(InvalidMeshError, match="must be an .obj file, not '.stl'"):
        predecomposed_object(tmp_path / "x.stl", cache_dir=tmp_path)


def test_dataset_files_are_named_by_their_object_folder():
    assert object_name(Path("/d/meshdata/core-mug-1a2b/coacd/decomposed.obj")) == "core-mug-1a2b"
    assert object_name(Path("/d/bodex/obj_017/urdf/coacd.obj")) == "obj_017"
    assert object_name(FIXTURE) == "predecomposed_l"
