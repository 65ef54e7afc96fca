"""Objects: the primitives set, surface pools, extents, lookup and resolution."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tomllib

from cotograsp_gym.errors import UnknownObjectError
from cotograsp_gym.objects import (
    SURFACE_POOL_POINTS,
    CollisionPiece,
    ObjectSpec,
    available_object_sets,
    get_object,
    load_object_set,
    resolve_objects,
)
from cotograsp_gym.paths import object_sets_dir

PRIMITIVES = load_object_set("primitives")
PRIMITIVE_IDS = [o.id for o in PRIMITIVES]


def _toml_entries() -> dict[str, dict]:
    """The raw ``objects/primitives.toml`` entries, read independently of objects.py."""
    with open(object_sets_dir() / "primitives.toml", "rb") as f:
        data = tomllib.load(f)
    return {f"primitives/{e['name']}": e for e in data["object"]}


def _expected_half_extent(primitive: str, size: list[float]) -> np.ndarray:
    if primitive == "box":
        return np.array(size[:3])
    if primitive == "sphere":
        return np.full(3, size[0])
    if primitive == "cylinder":
        return np.array([size[0], size[0], size[1]])
    if primitive == "capsule":
        return np.array([size[0], size[0], size[1] + size[0]])
    raise AssertionError(f"unexpected primitive {primitive}")


def _expected_volume(primitive: str, size: list[float]) -> float:
    if primitive == "box":
        return 8.0 * size[0] * size[1] * size[2]
    if primitive == "sphere":
        return 4.0 / 3.0 * math.pi * size[0] ** 3
    if primitive == "cylinder":
        return math.pi * size[0] ** 2 * 2.0 * size[1]
    return math.pi * size[0] ** 2 * (2.0 * size[1] + 4.0 / 3.0 * size[0])


# ------------------------------------------------------------------ the primitives set


def test_primitives_set_parses_every_entry():
    entries = _toml_entries()
    assert "primitives" in available_object_sets()
    assert sorted(PRIMITIVE_IDS) == sorted(entries)
    assert len(set(PRIMITIVE_IDS)) == len(PRIMITIVE_IDS)
    for obj in PRIMITIVES:
        assert isinstance(obj, ObjectSpec)
        assert obj.id.startswith("primitives/")
        assert len(obj.pieces) == 1
        piece = obj.pieces[0]
        assert piece.geom_type == entries[obj.id]["primitive"]
        assert piece.size_m == tuple(entries[obj.id]["size_m"])
        assert obj.description == entries[obj.id]["description"]
    # the set is cached: the same objects every time
    assert load_object_set("primitives") is PRIMITIVES


@pytest.mark.parametrize("object_id", PRIMITIVE_IDS)
def test_half_extent_volume_and_radius_match_the_sizes(object_id):
    entry = _toml_entries()[object_id]
    obj = get_object(object_id)
    expected = _expected_half_extent(entry["primitive"], entry["size_m"])
    np.testing.assert_allclose(obj.half_extent_m, expected, rtol=0, atol=1e-15)
    assert obj.bounding_radius_m == pytest.approx(float(np.linalg.norm(expected)), abs=1e-15)
    assert obj.volume_m3 == pytest.approx(_expected_volume(entry["primitive"], entry["size_m"]))
    # household size (objects are <= 25 cm; the observation bound is 1 m)
    assert np.all(expected > 0.0) and np.all(expected <= 0.125)
    # centred: the origin is inside, at the depth of the smallest half-size
    assert obj.signed_distance_m(np.zeros(3))[0] == pytest.approx(-expected.min(), abs=1e-15)


# ------------------------------------------------------------------ surface pool


@pytest.mark.parametrize("object_id", PRIMITIVE_IDS)
def test_surface_pool_lies_on_the_surface_with_outward_unit_normals(object_id):
    obj = get_object(object_id)
    points, normals = obj.surface_pool
    assert points.shape == (SURFACE_POOL_POINTS, 3) and normals.shape == points.shape
    assert points.dtype == np.float64 and normals.dtype == np.float64
    assert np.all(np.isfinite(points)) and np.all(np.isfinite(normals))
    assert np.abs(obj.signed_distance_m(points)).max() < 1e-9
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    # outward: 1 mm along the normal is 1 mm outside, 1 mm against it is not outside
    step = 1e-3
    np.testing.assert_allclose(obj.signed_distance_m(points + step * normals), step, atol=1e-9)
    assert obj.signed_distance_m(points - step * normals).max() <= 1e-12
    # inside the bounding box
    assert np.all(np.abs(points) <= obj.half_extent_m + 1e-12)
    # the SDF gradient agrees with the sampled normals (except within ~1e-5 m of box edges)
    estimated = obj.surface_normals_at(points)
    error = np.linalg.norm(estimated - normals, axis=1)
    assert np.quantile(error, 0.99) < 1e-5
    # the pool covers the object: every side of the bounding box is reached
    np.testing.assert_allclose(points.max(axis=0), obj.half_extent_m, rtol=0.05)
    np.testing.assert_allclose(points.min(axis=0), -obj.half_extent_m, rtol=0.05)


def test_surface_pool_is_deterministic_and_seeded_by_id():
    obj = get_object("primitives/jar")
    points, normals = obj.surface_pool
    fresh = ObjectSpec(obj.id, obj.description, obj.pieces)  # no cached pool
    fresh_points, fresh_normals = fresh.surface_pool
    np.testing.assert_array_equal(fresh_points, points)
    np.testing.assert_array_equal(fresh_normals, normals)
    renamed = ObjectSpec("primitives/jar_copy", obj.description, obj.pieces)
    assert not np.array_equal(renamed.surface_pool[0], points)


def test_multi_piece_pool_keeps_only_the_outer_surface():
    # a box with a sphere sticking out of its +x face and a box rotated 45 deg about z
    quat_45z = (math.cos(math.pi / 8), 0.0, 0.0, math.sin(math.pi / 8))
    obj = ObjectSpec(
        "test/union",
        "union of three pieces",
        (
            CollisionPiece("box", (0.03, 0.02, 0.01)),
            CollisionPiece("sphere", (0.015,), pos_m=(0.03, 0.0, 0.0)),
            CollisionPiece("box", (0.01, 0.01, 0.02), pos_m=(0.0, 0.0, 0.02), quat=quat_45z),
        ),
    )
    points, normals = obj.surface_pool
    assert len(points) == SURFACE_POOL_POINTS
    assert np.abs(obj.signed_distance_m(points)).max() < 1e-9
    # outward from the union, not only from the piece a point was drawn on
    assert obj.signed_distance_m(points + 1e-4 * normals).min() > 0.0
    # extent: sphere reaches x = 0.045; the rotated box reaches z = 0.04 and
    # x, y = 0.01 * sqrt(2) (< the main box's y half-size 0.02)
    np.testing.assert_allclose(obj.half_extent_m, [0.045, 0.02, 0.04], atol=1e-12)
    np.testing.assert_allclose(
        obj.pieces[2].half_extent_m(), [0.01 * math.sqrt(2), 0.01 * math.sqrt(2), 0.02], atol=1e-12
    )


# ------------------------------------------------------------------ lookup


def test_bare_name_resolves_to_primitives():
    assert get_object("can") is get_object("primitives/can")
    assert get_object("can").id == "primitives/can"


def test_unknown_object_id_lists_valid_ids_and_suggests_a_close_one():
    with pytest.raises(UnknownObjectError) as caught:
        get_object("primitives/cann")
    message = str(caught.value)
    assert "'primitives/cann'" in message
    for object_id in PRIMITIVE_IDS:
        assert object_id in message
    assert "did you mean 'primitives/can'?" in message
    assert isinstance(caught.value, KeyError)  # ``except KeyError`` keeps working
    assert caught.value.value == "primitives/cann"
    assert set(caught.value.choices) == set(PRIMITIVE_IDS)


def test_unknown_set_name_in_an_id_lists_every_id():
    with pytest.raises(UnknownObjectError, match="did you mean 'primitives/can'"):
        get_object("primitivs/can")
    with pytest.raises(UnknownObjectError, match="primitives"):
        load_object_set("no_such_set")


def test_unknown_bare_name_is_an_error_listing_the_ids():
    with pytest.raises(UnknownObjectError) as caught:
        get_object("teapot")
    assert "primitives/can" in str(caught.value)


def test_unknown_bare_name_suggests_the_close_id():
    with pytest.raises(UnknownObjectError, match="did you mean 'primitives/can'"):
        get_object("cann")


# ------------------------------------------------------------------ resolve_objects


def test_resolve_objects_accepts_a_set_an_id_a_bare_name_and_a_list():
    assert resolve_objects("primitives") == PRIMITIVES
    assert resolve_objects("primitives/can") == (get_object("primitives/can"),)
    assert resolve_objects("can") == (get_object("primitives/can"),)
    obj = get_object("jar")
    assert resolve_objects(obj) == (obj,)
    listed = resolve_objects(["can", "primitives/box_5cm", obj])
    assert [o.id for o in listed] == ["primitives/can", "primitives/box_5cm", "primitives/jar"]
    assert resolve_objects(("primitives", "can")) == (*PRIMITIVES, get_object("can"))


def test_resolve_objects_rejects_empty_and_unknown():
    with pytest.raises(ValueError, match="empty"):
        resolve_objects([])
    with pytest.raises(UnknownObjectError, match="did you mean 'primitives/can'"):
        resolve_objects(["primitives/can", "primitives/cann"])
