"""Real scanned meshes load (docs/sources.md#scans). Small synthetic fixtures of each failure type seen
on YCB / ContactDB scans (sliver parts, small warped holes, STL per-face vertices, a real
second body), the CoACD budget's decimation, the collision-fidelity measure, and
parallel builds. No downloaded files: every mesh is made here with trimesh / numpy.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cotograsp_gym.objects import build_object_set, open_object_set
from cotograsp_gym.objects import cache as object_cache
from cotograsp_gym.objects.decomposition import collision_fidelity_m, decimate_mesh
from cotograsp_gym.objects.meshes import InvalidMeshError, mass_properties, read_mesh_file
from cotograsp_gym.objects.repair import MAX_WARPED_HOLE_EDGES, repair_mesh

SPHERE_R_M = 0.03
_BENCH_FILE = Path(__file__).resolve().parent.parent / "benchmarks" / "measurements" / "bench_objects.py"
_spec = importlib.util.spec_from_file_location("cotograsp_bench_objects", _BENCH_FILE)
_BENCH = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_BENCH)


def _sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=3, radius=SPHERE_R_M)


def _volume(vertices, faces) -> float:
    return mass_properties(vertices, faces)[0]


# ------------------------------------------------------------------ slivers


@pytest.mark.parametrize("area_m2", [0.0, 1e-9])
def test_watertight_mesh_with_a_two_face_sliver_part_loads(area_m2):
    """YCB mustard bottle / mug: a watertight body plus a loose 2-face sliver of zero or
    ~1e-9 m^2 (collinear or nearly collinear vertices, under 1.5 mm across)."""
    ball = _sphere()
    base = len(ball.vertices)
    # Two triangles over four points on a 1.2 mm segment, lifted by h off the line.
    h = 2.0 * area_m2 / 0.0012 / 2.0  # two triangles of base 1.2 mm and height h
    sliver_v = np.array(
        [[0.1, 0.1, 0.1], [0.1012, 0.1, 0.1], [0.1006, 0.1 + h, 0.1], [0.1003, 0.1 - h, 0.1]]
    )
    sliver_f = np.array([[0, 1, 2], [1, 0, 3]]) + base
    vertices = np.vstack([ball.vertices, sliver_v])
    faces = np.vstack([ball.faces, sliver_f])
    out_v, out_f, report = repair_mesh(vertices, faces, source="mustard.stl")
    assert any("sliver" in note for note in report.notes), report.notes
    assert len(out_f) == len(ball.faces)
    assert _volume(out_v, out_f) == pytest.approx(ball.volume, rel=1e-9)
    # the object's extent is the body's, not stretched to the far sliver
    assert np.ptp(out_v, axis=0).max() == pytest.approx(2 * SPHERE_R_M, rel=0.01)


def test_sliver_that_collapses_on_merging_is_not_reported_as_the_mesh():
    """The loader once said "degenerate: all 1 triangles have zero area" about a sliver
    with non-manifold edges (the mesh fell back to cleaning parts one by one): the body
    must load, and the sliver's own defects must not reject it."""
    ball = _sphere()
    base = len(ball.vertices)
    # Three near-zero-area triangles on one edge of a loose sliver: non-manifold there only.
    sliver_v = np.array(
        [
            [0.1, 0.1, 0.1],
            [0.1005, 0.1, 0.1],
            [0.1002, 0.1, 0.10001],
            [0.1002, 0.10001, 0.1],
            [0.1002, 0.09999, 0.1],
        ]
    )
    sliver_f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]) + base
    out_v, out_f, report = repair_mesh(
        np.vstack([ball.vertices, sliver_v]), np.vstack([ball.faces, sliver_f]), "mug.stl"
    )
    assert _volume(out_v, out_f) == pytest.approx(ball.volume, rel=1e-9)
    assert any("sliver" in note for note in report.notes)


def test_a_mesh_of_only_zero_area_triangles_is_degenerate():
    vertices = np.array([[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0]], float)
    with pytest.raises(InvalidMeshError, match="degenerate: all 2 triangles have zero area"):
        repair_mesh(vertices, np.array([[0, 1, 2], [1, 2, 3]]), "flat.stl")


def test_largest_part_with_only_60_percent_of_the_area_is_kept_with_the_other_body():
    """Two real bodies (areas 60 % / 40 %) are not a body plus a sliver: both are kept, as
    a multi-part object (the largest alone would drop 35 % of the volume)."""
    big = trimesh.creation.box((0.05, 0.05, 0.05))
    side = 0.05 * np.sqrt(40.0 / 60.0)  # area ratio 60 : 40
    small = trimesh.creation.box((side, side, side)).apply_translation((0.1, 0.0, 0.0))
    both = trimesh.util.concatenate([big, small])
    assert big.area / both.area == pytest.approx(0.6)
    out_v, out_f, report = repair_mesh(
        np.asarray(both.vertices), np.asarray(both.faces), "two_bodies.stl"
    )
    assert not any("sliver" in n for n in report.notes)
    assert report.facts["multi_part"] is True
    assert _volume(out_v, out_f) == pytest.approx(big.volume + small.volume, rel=1e-9)


# ------------------------------------------------------------------ warped holes


def _strip_hole(mesh: trimesh.Trimesh, edges: int) -> tuple[np.ndarray, np.ndarray]:
    """Faces without a strip leaving a hole of ``edges`` edges, and its boundary vertices
    (the benchmark's scan generator cuts its holes the same way)."""
    return _BENCH.cut_strip_hole(mesh, edges, start=0)


@pytest.mark.parametrize("edges", [4, 6, 8])
def test_small_warped_hole_is_filled_and_rechecked(edges):
    ball = _sphere()
    faces, ring = _strip_hole(ball, edges)
    vertices = np.asarray(ball.vertices).copy()
    # warp the loop: every other boundary vertex 2.5 mm out, the rest 1 mm in (radially)
    for i, v in enumerate(ring):
        vertices[v] *= 1.0 + (0.0025 if i % 2 else -0.001) / SPHERE_R_M
    out_v, out_f, report = repair_mesh(vertices, faces, source="stapler.stl")
    note = next(n for n in report.notes if "filled" in n)
    assert f"{edges} edges" in note and "warped" in note, report.notes
    filled = trimesh.Trimesh(out_v, out_f, process=False)
    assert filled.is_watertight and filled.is_winding_consistent
    assert _volume(out_v, out_f) == pytest.approx(ball.volume, rel=0.02)


def test_warped_hole_of_more_edges_keeps_a_clear_error():
    ball = _sphere()
    edges = MAX_WARPED_HOLE_EDGES + 2
    faces, ring = _strip_hole(ball, edges)
    vertices = np.asarray(ball.vertices).copy()
    for i, v in enumerate(ring):
        vertices[v] *= 1.0 + (0.004 if i % 2 else -0.002) / SPHERE_R_M
    with pytest.raises(InvalidMeshError, match=f"a hole of {edges} edges") as error:
        repair_mesh(vertices, faces, source="scan_42.stl")
    message = str(error.value)
    assert message.startswith("scan_42.stl: ") and "mm out of plane over" in message
    assert f"up to {MAX_WARPED_HOLE_EDGES} edges" in message


# ------------------------------------------------------------------ STL layout


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_stl_with_duplicated_vertices_per_face_loads(tmp_path, encoding):
    ball = _sphere()
    path = tmp_path / "scan.stl"
    path.write_bytes(
        trimesh.exchange.stl.export_stl(ball)
        if encoding == "binary"
        else trimesh.exchange.stl.export_stl_ascii(ball).encode()
    )
    vertices, faces = read_mesh_file(path)
    assert len(vertices) == 3 * len(faces)  # STL: every face has its own three vertices
    out_v, out_f, report = repair_mesh(vertices, faces, source="scan.stl")
    assert len(out_v) == len(ball.vertices) and len(out_f) == len(ball.faces)
    assert any("merged" in n for n in report.notes)
    assert _volume(out_v, out_f) == pytest.approx(ball.volume, rel=1e-5)


def test_non_manifold_stl_names_the_problem_not_its_triangles(tmp_path):
    """An STL has no shared vertices: cleaning its 'parts' apart (for exported
    decompositions) would see one sliver per triangle; the error must name the edges."""
    box = trimesh.creation.box((0.04, 0.04, 0.04))
    fin = trimesh.Trimesh(
        np.vstack([box.vertices, [[0.0, 0.0, 0.08]]]),
        np.vstack([box.faces, [[int(box.faces[0][0]), int(box.faces[0][1]), 8]]]),
        process=False,
    )
    path = tmp_path / "fin.stl"
    fin.export(path)
    vertices, faces = read_mesh_file(path)
    with pytest.raises(InvalidMeshError, match="fin.stl: non-manifold: 1 edges shared"):
        repair_mesh(vertices, faces, source="fin.stl")


# ------------------------------------------------------------------ CoACD budget


def test_decimation_keeps_a_closed_mesh_close_to_the_original():
    ball = trimesh.creation.icosphere(subdivisions=4, radius=SPHERE_R_M)  # 5120 faces
    vertices, faces = decimate_mesh(np.asarray(ball.vertices), np.asarray(ball.faces), 1000)
    small = trimesh.Trimesh(vertices, faces, process=False)
    assert len(faces) <= 1000 and small.is_watertight
    assert small.volume == pytest.approx(ball.volume, rel=0.03)
    same_v, same_f = decimate_mesh(vertices, faces, 5000)  # already small: unchanged
    assert same_v is vertices and same_f is faces


def test_collision_fidelity_is_zero_for_the_exact_hull_and_sees_a_shrunk_piece():
    box = trimesh.creation.box((0.04, 0.03, 0.02))
    vertices, faces = np.asarray(box.vertices), np.asarray(box.faces)
    exact = collision_fidelity_m(vertices, faces, [vertices], n=2000)
    assert exact["collision_bulge_max_m"] < 1e-9 and exact["collision_gap_max_m"] < 1e-9
    shrunk = vertices * np.array([1.0, 1.0, (0.02 - 0.002) / 0.02])  # 1 mm off top and bottom
    fidelity = collision_fidelity_m(vertices, faces, [shrunk], n=2000)
    assert fidelity["collision_gap_max_m"] == pytest.approx(0.001, abs=1e-6)
    assert fidelity["collision_bulge_max_m"] < 1e-9
    grown = vertices * 1.1
    assert collision_fidelity_m(vertices, faces, [grown])["collision_bulge_max_m"] > 1e-3


def test_coacd_objects_record_their_budget_and_fidelity(tmp_path):
    a = trimesh.creation.box((0.1, 0.03, 0.02))
    b = trimesh.creation.box((0.02, 0.03, 0.08)).apply_translation((0.04, 0.0, 0.05))
    union = trimesh.boolean.union([a, b], engine="manifold")
    path = tmp_path / "bracket.stl"
    union.export(path)
    processed = object_cache.build_from_file("k" * 16, path)
    meta = processed.meta
    assert meta["decomposition"] == "coacd" and meta["coacd_budget"]["max_faces"] > 0
    for key in ("collision_bulge_max_m", "collision_gap_max_m", "collision_gap_mean_m"):
        assert 0.0 <= meta[key] < 0.01, (key, meta[key])  # an L bracket: within 1 cm


# ------------------------------------------------------------------ parallel builds


def _small_folder(folder: Path) -> Path:
    folder.mkdir()
    trimesh.creation.box((0.03, 0.02, 0.02)).export(folder / "box.stl")
    trimesh.creation.icosphere(subdivisions=2, radius=0.015).export(folder / "ball.obj")
    (folder / "broken.obj").write_text("")
    return folder


def test_parallel_build_matches_serial_and_draws_a_bar(tmp_path, capsys):
    """The harness's entry point, open_object_set(workers=N), builds the missing entries in
    N processes (build_object_set) with a tqdm bar, then opens them: the same entries as
    a serial build, byte for byte."""
    folder = _small_folder(tmp_path / "few")
    serial = build_object_set(folder, cache_dir=tmp_path / "serial")
    opened = open_object_set(folder, cache_dir=tmp_path / "parallel", workers=2, progress=True)
    assert "building folder:few" in capsys.readouterr().err  # the tqdm bar
    assert sorted(o.id.rpartition("/")[2] for o in opened.objects) == ["ball", "box"]
    assert [s.id.rpartition("/")[2] for s in opened.skipped] == ["broken"]
    assert [r.error != "" for r in serial] == [False, False, True]  # ball, box, broken
    keys = sorted(p.name for p in (tmp_path / "serial" / "objects").iterdir())
    assert keys == sorted(p.name for p in (tmp_path / "parallel" / "objects").iterdir())
    for key in keys:
        a = object_cache.CacheEntry(tmp_path / "serial" / "objects" / key)
        b = object_cache.CacheEntry(tmp_path / "parallel" / "objects" / key)
        np.testing.assert_array_equal(a.sdf().values_m, b.sdf().values_m)
        np.testing.assert_array_equal(a.pieces()[0], b.pieces()[0])
    # built already: a second parallel build starts no process and says "cached"
    again = build_object_set(folder, cache_dir=tmp_path / "parallel", workers=2)
    assert [r.cached for r in again if not r.error] == [True, True]


def test_workers_must_be_a_positive_integer(tmp_path):
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match=f"workers must be a positive integer, not {bad!r}"):
            build_object_set("default-quick", cache_dir=tmp_path, workers=bad)
