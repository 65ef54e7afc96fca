"""Real YCB scans (tests/data/meshes/ycb, CC BY 4.0): fins and collapsed triangles are
repaired within the stated bounds, the control is unchanged, multi-part objects load body
by body, a rejection is remembered, and each file is judged once per process.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cotograsp_gym.objects import build_object_set, load_object_set, open_object_set
from cotograsp_gym.objects import cache as object_cache
from cotograsp_gym.objects import repair as repair_module
from cotograsp_gym.objects import sources as objects_module
from cotograsp_gym.objects.meshes import InvalidMeshError, read_mesh_file
from cotograsp_gym.objects.rejections import (
    ACCEPTANCE_VERSION,
    recalled_rejection,
    rejection_path,
)
from cotograsp_gym.objects.repair import (
    MAX_FIN_AREA_M2,
    MAX_FIN_SIZE_M,
    MAX_FIN_VOLUME_CHANGE,
    repair_mesh,
)

YCB = Path(__file__).resolve().parent / "data" / "meshes" / "ycb"
DEFECTIVE = {  # file: (fin triangle pairs, collapsed triangles), as the folder's README counts
    "031_spoon.stl": (1, 2),
    "051_large_clamp.stl": (2, 4),
    "053_mini_soccer_ball.stl": (1, 2),
    "065-j_cups.stl": (2, 4),
}
CONTROL = "052_extra_large_clamp.stl"
# Recorded with the code before the fin repair (commit 6ac4da1) and these tools: the
# control's repaired mesh, and its cache key and every cached array (sha256 of bytes, dtype
# and shape, first 16 hex digits).
CONTROL_REPAIR_DIGEST = "c1b1203742979726"
CONTROL_TOOLS = {"numpy": "2.4.6", "scipy": "1.17.1", "trimesh": "5.2.5",
                 "manifold3d": "4.0.0", "libigl": "2.6.3", "coacd": "1.0.14"}  # fmt: skip
CONTROL_KEY = "4b3f7204aac5e12c"
CONTROL_ARRAYS = {
    "mesh_faces": "ade4ea78e85d0a3f",
    "mesh_vertices_m": "0ceb0e1fb9e32524",
    "piece_sizes": "b5f8bd393e3141e8",
    "piece_vertices_m": "fb58d3fd202d2ee4",
    "pool_normals": "0167d339182097c1",
    "pool_points_m": "10cf05838079d22f",
    "sdf_origin_m": "8c5311d2df2c3f08",
    "sdf_spacing_m": "6a77527283da019a",
    "sdf_values_m": "88939e11c83f8905",
}


def _digest(*arrays) -> str:
    digest = hashlib.sha256()
    for array in arrays:
        array = np.ascontiguousarray(array)
        digest.update(array.tobytes() + str(array.dtype).encode() + str(array.shape).encode())
    return digest.hexdigest()[:16]


def _signed_volume_m3(vertices, faces) -> float:
    tri = np.asarray(vertices)[np.asarray(faces)]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def _fin_box(path: Path) -> Path:
    """A 4 cm box with a fin on one edge made of one big triangle (unrepairable: the edge
    is used by three triangles and no pair can be removed)."""
    box = trimesh.creation.box((0.04, 0.04, 0.04))
    a, b = (int(i) for i in box.faces[0][:2])
    mesh = trimesh.Trimesh(
        np.vstack([box.vertices, [[0.0, 0.0, 0.08]]]),
        np.vstack([box.faces, [[a, b, 8]]]),
        process=False,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)
    return path


def _finned_sphere(path: Path, fin_area_m2: float) -> Path:
    """A 3 cm sphere (edges ~2 mm) with a back-to-back fin pair of ``fin_area_m2`` per
    triangle on one edge, pointing out of the surface, as on the real scans."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.03)
    a, b = (int(i) for i in sphere.faces[0][:2])
    start, edge = sphere.vertices[a], sphere.vertices[b] - sphere.vertices[a]
    outward = start / np.linalg.norm(start)
    height = 2.0 * fin_area_m2 / np.linalg.norm(edge)
    tip = start + 0.5 * edge + height * outward
    mesh = trimesh.Trimesh(
        np.vstack([sphere.vertices, [tip]]),
        np.vstack([sphere.faces, [[a, b, len(sphere.vertices)], [b, a, len(sphere.vertices)]]]),
        process=False,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)
    return path


# ------------------------------------------------------------------ the fin repair


@pytest.mark.parametrize("name", sorted(DEFECTIVE))
def test_each_defective_scan_is_repaired_and_keeps_its_volume(name):
    fins, collapsed = DEFECTIVE[name]
    raw_v, raw_f = read_mesh_file(YCB / name)
    vertices, faces, report = repair_mesh(raw_v, raw_f, name)
    facts = report.facts["fin_repair"]
    assert facts["duplicate_triangles"] == 2 * fins and facts["collapsed_triangles"] == collapsed
    assert facts["zero_area_triangles"] == 0
    assert facts["removed_area_m2"] <= MAX_FIN_AREA_M2
    assert facts["largest_removed_triangle_m"] <= MAX_FIN_SIZE_M
    assert any(note.startswith("removed fins:") for note in report.notes)
    assert len(faces) == len(raw_f) - 2 * fins - collapsed
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    # every edge of the repaired body is used by exactly two triangles
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    assert set(np.unique(edges, axis=0, return_counts=True)[1]) == {2}
    original_m3 = _signed_volume_m3(raw_v, raw_f)  # the file as it is, fins and all
    assert abs(mesh.volume - original_m3) <= MAX_FIN_VOLUME_CHANGE * original_m3


def test_the_control_scan_repairs_exactly_as_before():
    raw_v, raw_f = read_mesh_file(YCB / CONTROL)
    vertices, faces, report = repair_mesh(raw_v, raw_f, CONTROL)
    assert _digest(vertices, faces) == CONTROL_REPAIR_DIGEST
    assert report.notes == ["merged 40968 duplicate vertices"] and report.facts == {}


def test_repair_does_one_component_analysis_not_one_per_face(monkeypatch):
    """Near-linear: a 16k-face scan's repair calls the component analysis and the cleaning
    a fixed number of times (it was once per triangle, ~16k, before)."""
    calls = {"components": 0, "clean": 0}
    components, clean = repair_module._face_components, repair_module._clean

    def count_components(*args, **kwargs):
        calls["components"] += 1
        return components(*args, **kwargs)

    def count_clean(*args, **kwargs):
        calls["clean"] += 1
        return clean(*args, **kwargs)

    monkeypatch.setattr(repair_module, "_face_components", count_components)
    monkeypatch.setattr(repair_module, "_clean", count_clean)
    raw_v, raw_f = read_mesh_file(YCB / "065-j_cups.stl")
    repair_mesh(raw_v, raw_f, "065-j_cups.stl")
    assert calls["components"] <= 3 and calls["clean"] <= 1, calls


def test_a_big_or_single_fin_is_still_rejected_with_its_reason(tmp_path):
    single = _fin_box(tmp_path / "single.stl")  # one big triangle on an edge: no pair
    with pytest.raises(InvalidMeshError, match="non-manifold: 1 edges shared.*still not closed"):
        repair_mesh(*read_mesh_file(single), source="single.stl")
    big = _finned_sphere(tmp_path / "big.stl", fin_area_m2=2e-6)  # a pair of 2 mm^2 each
    with pytest.raises(InvalidMeshError, match=r"hold 4e-06 m\^2 \(at most 1e-08"):
        repair_mesh(*read_mesh_file(big), source="big.stl")
    tiny = _finned_sphere(tmp_path / "tiny.stl", fin_area_m2=1e-10)  # as on the real scans
    sphere_faces = len(trimesh.creation.icosphere(subdivisions=4).faces)
    _vertices, faces, report = repair_mesh(*read_mesh_file(tiny), source="tiny.stl")
    assert report.facts["fin_repair"]["duplicate_triangles"] == 2
    assert len(faces) == sphere_faces


# ------------------------------------------------------------------ multi-part objects


def _two_boxes(path: Path) -> Path:
    """Two separated boxes (volume shares 56 % / 44 %): no part dominates."""
    big = trimesh.creation.box((0.04, 0.04, 0.04))
    small = trimesh.creation.box((0.04, 0.04, 0.0314)).apply_translation((0.07, 0.0, 0.0))
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.util.concatenate([big, small]).export(path)
    return path


def test_two_separate_boxes_load_as_one_multi_part_object(tmp_path):
    folder = tmp_path / "parts"
    _two_boxes(folder / "pair.stl")
    (obj,) = open_object_set(folder, cache_dir=tmp_path / "cache").objects
    assert obj.meta["multi_part"] is True
    volumes_m3 = np.array([0.04**3, 0.04 * 0.04 * 0.0314])
    shares = [b["volume_share"] for b in obj.meta["bodies"]]
    assert shares == pytest.approx(volumes_m3 / volumes_m3.sum(), rel=1e-6)
    assert obj.volume_m3 == pytest.approx(volumes_m3.sum(), rel=1e-6)  # STL: float32
    assert any(n.startswith("multi-part object: 2") for n in obj.meta["repair_notes"])
    # decomposed body by body: one piece per box, each within its own box
    assert len(obj.pieces) == 2
    centre = np.array(obj.meta["centre_offset_m"])
    x_ranges = np.array(
        sorted((p.vertices_m[:, 0].min(), p.vertices_m[:, 0].max()) for p in obj.pieces)
    )
    np.testing.assert_allclose(x_ranges + centre[0], [[-0.02, 0.02], [0.05, 0.09]], atol=1e-6)


# ------------------------------------------------------------------ rejections remembered


def test_a_rejection_is_remembered_and_reported_at_once(tmp_path, monkeypatch):
    monkeypatch.setattr(objects_module, "_OBJECT_MEMO", {})
    folder = tmp_path / "scans"
    _fin_box(folder / "fin.stl")
    cache = tmp_path / "cache"
    first = open_object_set(folder, cache_dir=cache)
    (skipped,) = first.skipped
    assert "non-manifold" in skipped.reason
    key = objects_module._mesh_key(folder / "fin.stl", "auto", "auto", 24, None)
    record = json.loads(rejection_path(cache, key).read_text())
    assert record["reason"] == skipped.reason
    assert record["pipeline_version"] == object_cache.PIPELINE_VERSION
    assert recalled_rejection(cache, key) == skipped.reason

    def no_build(*args, **kwargs):
        raise AssertionError("a remembered rejection was judged again")

    monkeypatch.setattr(object_cache, "build_from_file", no_build)
    monkeypatch.setattr(objects_module, "_OBJECT_MEMO", {})  # a new process, same cache
    again = open_object_set(folder, cache_dir=cache)
    assert [s.reason for s in again.skipped] == [skipped.reason]
    records = build_object_set(folder, cache_dir=cache, workers=2)  # no worker is started
    assert [r.error for r in records] == [skipped.reason]


def test_a_damaged_or_foreign_rejection_record_is_ignored(tmp_path):
    path = rejection_path(tmp_path, "0123456789abcdef")
    path.parent.mkdir(parents=True)
    for text in ("{", "[]", json.dumps({"format": 1, "key": "other", "pipeline_version": 2,
                                         "reason": "x"})):  # fmt: skip
        path.write_text(text)
        assert recalled_rejection(tmp_path, "0123456789abcdef") is None
    current = {"format": 1, "key": "0123456789abcdef", "reason": "x",
               "pipeline_version": object_cache.PIPELINE_VERSION,
               "acceptance_version": ACCEPTANCE_VERSION}  # fmt: skip
    path.write_text(json.dumps(current))
    assert recalled_rejection(tmp_path, "0123456789abcdef") == "x"
    for field, old in (("pipeline_version", object_cache.PIPELINE_VERSION - 1),
                       ("acceptance_version", ACCEPTANCE_VERSION - 1)):  # fmt: skip
        path.write_text(json.dumps({**current, field: old}))
        assert recalled_rejection(tmp_path, "0123456789abcdef") is None


# ------------------------------------------------------------------ once per process


def test_a_run_judges_and_reports_each_file_once_per_process(tmp_path, monkeypatch, caplog):
    """The harness opens its folder twice in the main process (``open_object_set`` then
    ``load_object_set``) and once more in every worker: the rejected file is judged once
    and its skip logged once; a worker only registers the folder."""
    from cotograsp_gym.benchmarks.harness import units

    monkeypatch.setattr(objects_module, "_OBJECT_MEMO", {})
    monkeypatch.setattr(objects_module, "_WARNED", set())
    folder = tmp_path / "scans"
    _fin_box(folder / "fin.stl")
    trimesh.creation.box((0.04, 0.03, 0.02)).export(folder / "box.stl")
    cache = tmp_path / "cache"
    builds = []
    build_from_file = object_cache.build_from_file

    def counted(key, path, *args, **kwargs):
        builds.append(path.name)
        return build_from_file(key, path, *args, **kwargs)

    monkeypatch.setattr(object_cache, "build_from_file", counted)
    with caplog.at_level(logging.WARNING):
        opened = open_object_set(folder, cache_dir=cache)
        load_object_set(folder, cache_dir=cache)
    assert sorted(builds) == ["box.stl", "fin.stl"]
    assert [s.id for s in opened.skipped] == ["folder:scans/fin"]
    assert sum("folder:scans/fin" in r.getMessage() for r in caplog.records) == 1

    def no_open(*args, **kwargs):
        raise AssertionError("a worker opened an object at set-up")

    monkeypatch.setattr(objects_module, "_mesh_object", no_open)
    monkeypatch.setattr(objects_module, "_FOLDERS", {})
    units.worker_setup("paper", str(folder))
    assert "folder:scans" in objects_module._FOLDERS


# ------------------------------------------------------------------ full builds (slow)


def _array_digests(entry) -> dict[str, str]:
    with np.load(entry.folder / "arrays.npz", allow_pickle=False) as data:
        return {name: _digest(data[name]) for name in sorted(data.files)}


@pytest.mark.slow
def test_the_control_scan_cache_key_and_arrays_are_unchanged(tmp_path):
    if object_cache.tool_versions() != CONTROL_TOOLS:
        pytest.skip(f"recorded with {CONTROL_TOOLS}; installed {object_cache.tool_versions()}")
    folder = tmp_path / "ycb"
    folder.mkdir()
    (folder / CONTROL).write_bytes((YCB / CONTROL).read_bytes())
    (obj,) = open_object_set(folder, cache_dir=tmp_path / "cache").objects
    assert obj.meta["key"] == CONTROL_KEY
    assert _array_digests(obj.entry) == CONTROL_ARRAYS
    assert "fin_repair" not in obj.meta and "multi_part" not in obj.meta


@pytest.mark.slow
def test_a_defective_scan_loads_through_the_cache_with_its_repair_in_the_meta(tmp_path):
    folder = tmp_path / "ycb"
    folder.mkdir()
    (folder / "031_spoon.stl").write_bytes((YCB / "031_spoon.stl").read_bytes())
    opened = open_object_set(folder, cache_dir=tmp_path / "cache")
    (obj,) = opened.objects
    assert not opened.skipped
    assert obj.meta["fin_repair"]["duplicate_triangles"] == 2
    assert obj.volume_m3 == pytest.approx(24.321e-6, rel=1e-4)
