"""Object pipeline timings: build a set from scratch, load it from the cache, query SDFs.

    python benchmarks/measurements/bench_objects.py [--set default] [--workers 1] [--cache-dir DIR]
    python benchmarks/measurements/bench_objects.py --scans 40 [--faces 16000] [--workers 2]

Without ``--cache-dir`` the build goes into a fresh temporary cache (so "from scratch" is
true) that is deleted afterwards. Prints the per-object build time, the totals from
scratch and from the cache (in a fresh process, as a benchmark worker would load them),
the convexity range, the SDF accuracy and the collision fidelity recorded at build time,
and the speed of a 50k-point signed-distance query.

``--scans N`` builds a synthetic folder of N scan-like meshes instead (no real scan may be
downloaded): household shapes (mug, bowl, bottle, Duplo brick, drill, banana, can, box)
made with manifold3d, subdivided and reduced to ``--faces`` triangles (libigl qslim),
with 0.2 mm of normal noise, written as binary STL (per-face vertices, as YCB's
``google_16k/nontextured.stl``); every third one carries a 2-face zero-area sliver part
and every fourth a 4-8 edge warped hole, the failure types of real scans (docs/sources.md#scans).

    python benchmarks/measurements/bench_objects.py --real-scans [--old-code DIR] [--workers 2]

``--real-scans`` times the real YCB scans of ``tests/data/meshes/ycb`` (four with fins, the
control) plus an unrepairable fixture (a box with a one-triangle fin), each variant in
fresh processes on a fresh cache: the cold build (``build_object_set`` with ``--workers``)
and then two warm opens of the folder (``open_object_set``). With ``--old-code DIR`` (a
checkout of an older commit, e.g. ``git archive BASE | tar -x -C DIR``) that code is timed
first, in the same run, by putting DIR first on ``PYTHONPATH`` (cold build and one warm
open). Prints ``uptime`` before and after.
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cotograsp_gym.objects import build_object_set, load_object_set

_LOAD_SNIPPET = """
import json, sys, time
started = time.perf_counter()
from cotograsp_gym.objects import load_object_set
objects = load_object_set(sys.argv[1], cache_dir=sys.argv[2])
loaded = time.perf_counter() - started
for obj in objects:
    obj.surface_pool, obj.sdf  # what an episode touches
print(json.dumps({"load_s": loaded, "all_s": time.perf_counter() - started, "n": len(objects)}))
"""


_REAL_SNIPPET = """
import json, sys, time
import cotograsp_gym
from cotograsp_gym.objects import build_object_set, open_object_set
folder, cache, workers, mode = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
started = time.perf_counter()
if mode == "build":
    records = build_object_set(folder, cache_dir=cache, workers=workers)
    result = {"built": sum(not r.error for r in records), "skipped": sum(bool(r.error) for r in records),
              "errors": {r.id: r.error for r in records if r.error}}
else:
    opened = open_object_set(folder, cache_dir=cache)
    result = {"built": len(opened.objects), "skipped": len(opened.skipped),
              "errors": {s.id: s.reason for s in opened.skipped}}
result.update(seconds=time.perf_counter() - started, code=cotograsp_gym.__file__)
print(json.dumps(result))
"""


def write_real_scan_folder(folder: Path) -> Path:
    """The repository's real YCB test scans plus an unrepairable fixture, in ``folder``."""
    import trimesh

    source = Path(__file__).resolve().parents[2] / "tests" / "data" / "meshes" / "ycb"
    folder.mkdir(parents=True, exist_ok=True)
    for path in sorted(source.glob("*.stl")):
        (folder / path.name).write_bytes(path.read_bytes())
    box = trimesh.creation.box((0.04, 0.04, 0.04))
    a, b = (int(i) for i in box.faces[0][:2])
    trimesh.Trimesh(  # a one-triangle fin on a 4 cm edge: no pair to remove, rejected
        np.vstack([box.vertices, [[0.0, 0.0, 0.08]]]),
        np.vstack([box.faces, [[a, b, 8]]]),
        process=False,
    ).export(folder / "unrepairable_fin.stl")
    return folder


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()


def bench_real_scans(work: Path, workers: int, old_code: str | None) -> None:
    """Cold build and warm opens of the real-scan folder, old code (if given) then new."""
    import os

    folder = write_real_scan_folder(work / "real_scans")
    n_files = len(list(folder.glob("*.stl")))
    print(f"{n_files} files in {folder}; load before: {_uptime()}")
    variants = ([("old", old_code)] if old_code else []) + [("new", None)]
    for label, code in variants:
        env = dict(os.environ)
        if code:
            env["PYTHONPATH"] = os.pathsep.join(filter(None, [code, env.get("PYTHONPATH")]))
        cache = work / f"cache_{label}"
        # The old code judges its rejected files again on every open: one warm open shows it.
        for mode in ("build", "open") if code else ("build", "open", "open"):
            out = subprocess.run(  # cwd: not this checkout, which would shadow PYTHONPATH
                [sys.executable, "-c", _REAL_SNIPPET, str(folder), str(cache), str(workers), mode],
                capture_output=True, text=True, check=True, env=env, cwd=work,
            )  # fmt: skip
            result = json.loads(out.stdout.strip().splitlines()[-1])
            what = f"cold build, {workers} workers" if mode == "build" else "warm open"
            print(
                f"{label} ({Path(result['code']).parent.parent}): {what}: "
                f"{result['seconds']:.2f} s ({result['seconds'] / n_files:.2f} s per file), "
                f"{result['built']} loaded, {result['skipped']} rejected"
            )
            if mode == "build":
                for object_id, reason in sorted(result["errors"].items()):
                    print(f"    rejected {object_id}: {reason}")
    print(f"load after: {_uptime()}")


SCAN_KINDS = ("mug", "bowl", "bottle", "duplo", "drill", "banana", "can", "box")
SCAN_NOISE_M = 2e-4  # 0.2 mm: the order of a structured-light scanner's depth noise


def _scan_shape(kind: str, rng: np.random.Generator):
    """A manifold3d solid of a household kind, about 5-22 cm, randomly sized."""
    import manifold3d as mf

    s = float(rng.uniform(0.8, 1.2))
    if kind == "mug":
        outer = mf.Manifold.cylinder(0.09 * s, 0.04 * s, 0.04 * s, 64)
        inner = mf.Manifold.cylinder(0.09 * s, 0.034 * s, 0.034 * s, 64).translate((0, 0, 0.006))
        handle = (
            mf.CrossSection.circle(0.007 * s, 24)
            .translate((0.022 * s, 0))
            .revolve(48)
            .rotate((90, 0, 0))
            .translate((0.045 * s, 0, 0.045 * s))
        )
        return (outer - inner) + handle
    if kind == "bowl":
        outer = mf.Manifold.sphere(0.07 * s, 96).trim_by_plane((0, 0, -1), 0.0)
        return outer - mf.Manifold.sphere(0.064 * s, 96)
    if kind == "bottle":
        r, h = 0.035 * s, 0.2 * s
        profile = [[0, 0], [r, 0], [r, 0.6 * h], [0.35 * r, 0.85 * h], [0.35 * r, h], [0, h]]
        return mf.CrossSection([profile]).revolve(64)
    if kind == "duplo":
        body = mf.Manifold.cube((0.064 * s, 0.032 * s, 0.024 * s), True)
        studs = [
            mf.Manifold.cylinder(0.008, 0.0048 * s, 0.0048 * s, 32).translate(
                (x * 0.016 * s, y * 0.016 * s, 0.012 * s)
            )
            for x in (-1.5, -0.5, 0.5, 1.5)
            for y in (-0.5, 0.5)
        ]
        hollow = mf.Manifold.cube((0.06 * s, 0.028 * s, 0.02 * s), True).translate(
            (0, 0, -0.004 * s)
        )
        return mf.Manifold.batch_boolean([body, *studs], mf.OpType.Add) - hollow
    if kind == "drill":
        a = mf.Manifold.cube((0.16 * s, 0.05 * s, 0.06 * s), True)
        b = mf.Manifold.cube((0.04 * s, 0.045 * s, 0.12 * s), True).translate(
            (-0.03 * s, 0, -0.08 * s)
        )
        c = mf.Manifold.cylinder(0.05 * s, 0.01 * s, 0.01 * s, 32).rotate((0, 90, 0))
        return a + b + c.translate((0.08 * s, 0, 0))
    if kind == "banana":
        pieces = []
        for i in range(7):  # a bent chain of capsule-like spheres, hulled pairwise
            angle = np.radians(-45 + 15 * i)
            centre = (0.09 * s * np.sin(angle), 0.0, 0.09 * s * (1 - np.cos(angle)))
            pieces.append(
                mf.Manifold.sphere(0.018 * s * (1 - abs(i - 3) / 8), 32).translate(centre)
            )
        return mf.Manifold.batch_boolean(
            [mf.Manifold.batch_hull([a, b]) for a, b in itertools.pairwise(pieces)], mf.OpType.Add
        )
    if kind == "can":
        return mf.Manifold.cylinder(0.1 * s, 0.033 * s, 0.033 * s, 64)
    return mf.Manifold.cube((0.09 * s, 0.06 * s, 0.04 * s), True)  # box


def scan_like_mesh(
    kind: str, seed: int, faces: int = 16_000, sliver: bool = False, hole_edges: int = 0
):
    """A trimesh of a scan-like object: ``faces`` triangles (+2 if ``sliver``), noisy.

    Args:
        kind: one of :data:`SCAN_KINDS`.
        seed: sizes and noise.
        faces: triangle count after reduction (YCB google_16k: 16k).
        sliver: add a loose 2-face zero-area part 1.2 mm long, 5 cm away.
        hole_edges: if 4-8, remove a strip of triangles leaving a warped hole of that
            many edges (its boundary pushed 1.5 mm in and out).
    """
    import igl
    import trimesh

    rng = np.random.default_rng(seed)
    solid = _scan_shape(kind, rng).to_mesh()
    mesh = trimesh.Trimesh(
        np.asarray(solid.vert_properties)[:, :3].astype(float),
        np.asarray(solid.tri_verts),
        process=False,
    )
    while len(mesh.faces) < 2 * faces:
        vertices, triangles = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
        mesh = trimesh.Trimesh(vertices, triangles, process=False)
    vertices, triangles, _, _ = igl.qslim(
        np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32), faces
    )
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    vertices = (
        mesh.vertices + rng.normal(0, SCAN_NOISE_M, (len(mesh.vertices), 1)) * mesh.vertex_normals
    )
    triangles = np.asarray(mesh.faces)
    if hole_edges:
        mesh = trimesh.Trimesh(vertices, triangles, process=False)
        triangles, ring = cut_strip_hole(mesh, hole_edges, int(rng.integers(len(triangles))))
        normals = mesh.vertex_normals
        vertices = np.array(vertices)
        for i, v in enumerate(ring):  # warp the loop: 1.5 mm in and out, alternately
            vertices[v] += (0.0015 if i % 2 else -0.0015) * normals[v]
    if sliver:
        far = vertices.max(axis=0) + 0.05
        extra = far + np.array([[0, 0, 0], [0.0012, 0, 0], [0.0006, 0, 0], [0.0003, 0, 0]])
        base = len(vertices)
        vertices = np.vstack([vertices, extra])
        triangles = np.vstack([triangles, np.array([[0, 1, 2], [1, 0, 3]]) + base])
    return trimesh.Trimesh(vertices, triangles, process=False)


def cut_strip_hole(mesh, edges: int, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A hole of ``edges`` boundary edges: ``mesh``'s faces (F - edges + 2, 3) without a
    strip of ``edges - 2`` adjacent triangles from face ``start`` (each adds one vertex
    the strip does not touch yet, so the hole is a disk with every vertex on its
    boundary), and the hole's (edges,) boundary vertices, sorted."""
    faces = np.asarray(mesh.faces)
    neighbours: dict[int, list[int]] = {}
    for a, b in mesh.face_adjacency:
        neighbours.setdefault(int(a), []).append(int(b))
        neighbours.setdefault(int(b), []).append(int(a))
    strip, used = [start], set(faces[start].tolist())
    while len(strip) < edges - 2:
        for nxt in neighbours[strip[-1]]:
            new = set(faces[nxt].tolist()) - used
            if nxt not in strip and len(new) == 1:
                strip.append(nxt)
                used |= new
                break
        else:
            raise ValueError(f"no strip of {edges - 2} triangles from face {start}")
    return np.delete(faces, strip, axis=0), np.array(sorted(used))


def write_scan_folder(folder: Path, n: int, faces: int) -> Path:
    """``n`` scan-like binary STL files (see the module docstring) in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        kind = SCAN_KINDS[i % len(SCAN_KINDS)]
        hole = 4 + (i // 4) % 5 if i % 4 == 3 else 0
        mesh = scan_like_mesh(kind, seed=i, faces=faces, sliver=i % 3 == 2, hole_edges=hole)
        mesh.export(folder / f"{i:02d}_{kind}.stl")
    return folder


def _print_objects(records, objects) -> None:
    """One line per object: build time, pieces, convexity, SDF grid and error, collision
    fidelity, repairs (or why it was skipped)."""
    print(
        f"{'object':32s} {'build s':>8s} {'pieces':>6s} {'c':>5s} {'sdf h mm':>8s} "
        f"{'err max mm':>10s} {'err p99 mm':>10s} {'bulge mean/max mm':>17s} "
        f"{'gap mean/max mm':>15s}  repairs"
    )
    for record in records:
        if record.error:
            print(f"{record.id:32s} SKIPPED: {record.error}")
            continue
        meta = objects[record.id].meta
        state = " (cached)" if record.cached else ""
        print(
            f"{record.id:32s} {record.seconds:8.2f} {meta['n_pieces']:6d} "
            f"{meta['convexity']:5.2f} {1e3 * meta['sdf_spacing_m']:8.2f} "
            f"{1e3 * meta['sdf_error_max_m']:10.3f} {1e3 * meta['sdf_error_p99_m']:10.3f} "
            f"{1e3 * meta['collision_bulge_mean_m']:8.2f}/{1e3 * meta['collision_bulge_max_m']:<8.2f} "
            f"{1e3 * meta['collision_gap_mean_m']:7.2f}/{1e3 * meta['collision_gap_max_m']:<7.2f}"
            f"{state}  {'; '.join(meta['repair_notes'])}"
        )


def _print_build(records, objects, scratch_s: float, workers: int) -> None:
    """Collision fidelity and stage times of the objects built (not cached), the skipped
    count, and the from-scratch total."""
    built = [r for r in records if not r.cached and not r.error]
    if built:
        bulge = [objects[r.id].meta["collision_bulge_mean_m"] for r in built]
        gap = [objects[r.id].meta["collision_gap_max_m"] for r in built]
        print(
            f"collision fidelity: mean bulge median {1e3 * np.median(bulge):.2f} mm; "
            f"max gap median {1e3 * np.median(gap):.2f} mm, worst {1e3 * max(gap):.2f} mm"
        )
        for stage in ("read_repair", "decomposition", "sdf_grid", "collision_fidelity"):
            spent = [objects[r.id].meta["stage_time_s"].get(stage, 0.0) for r in built]
            print(f"  stage {stage:18s} median {np.median(spent):6.2f} s, max {max(spent):6.2f} s")
    print(f"skipped: {sum(bool(r.error) for r in records)} of {len(records)}")
    print(
        f"\nfrom scratch: {scratch_s:.1f} s for {len(records)} objects "
        f"({len(built)} built, workers={workers}; "
        f"median {np.median([r.seconds for r in built] or [0]):.2f} s, "
        f"max {max([r.seconds for r in built] or [0]):.2f} s per object)"
    )


def _print_cache_load(object_set: str, cache: str) -> None:
    """The set opened from the cache in a fresh process (:data:`_LOAD_SNIPPET`)."""
    out = subprocess.run([sys.executable, "-c", _LOAD_SNIPPET, object_set, cache],
                         capture_output=True, text=True, check=True)
    cached = json.loads(out.stdout.strip().splitlines()[-1])
    print(
        f"from cache (fresh process): {cached['load_s']:.2f} s to load {cached['n']} objects, "
        f"{cached['all_s']:.2f} s with every pool and SDF grid"
    )


def _print_object_geometry(objects) -> None:
    """The set's convexity range and its worst SDF error."""
    convexity = [o.convexity for o in objects.values()]
    errors = [o.meta["sdf_error_max_m"] for o in objects.values()]
    print(f"convexity: {min(convexity):.3f} .. {max(convexity):.3f} "
          f"({sum(c < 0.4 for c in convexity)} objects below 0.4)")
    print(
        f"SDF error within 1 cm outside the surface: max {1e3 * max(errors):.3f} mm "
        f"(worst object), median of per-object maxima {1e3 * np.median(errors):.3f} mm"
    )


def _print_sdf_speed(objects) -> None:
    """Seconds per SDF query of 50k points in each object's box (mean of 5, after a warm-up)."""
    rng = np.random.default_rng(0)
    timings = []
    for obj in objects.values():
        points = rng.uniform(-1.2, 1.2, (50_000, 3)) * obj.half_extent_m
        obj.signed_distance_m(points)
        started = time.perf_counter()
        for _ in range(5):
            obj.signed_distance_m(points)
        timings.append((time.perf_counter() - started) / 5)
    print(f"SDF query, 50k points: median {1e3 * np.median(timings):.2f} ms, max {1e3 * max(timings):.2f} ms")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", default="default")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--cache-dir", default=None, help="reuse this cache (default: fresh)")
    parser.add_argument("--scans", type=int, default=0, help="build N synthetic scans instead")
    parser.add_argument("--faces", type=int, default=16_000, help="--scans: faces per mesh")
    parser.add_argument(
        "--real-scans", action="store_true", help="time the real YCB test scans (see above)"
    )
    parser.add_argument("--old-code", default=None, help="--real-scans: an older checkout to time too")
    args = parser.parse_args()

    if args.real_scans:
        with tempfile.TemporaryDirectory(prefix="cotograsp-real-scans-") as work:
            bench_real_scans(Path(work), args.workers, args.old_code)
        return 0
    temporary = None
    cache = args.cache_dir
    if cache is None:
        temporary = tempfile.TemporaryDirectory(prefix="cotograsp-objects-")
        cache = temporary.name
    if args.scans:
        started = time.perf_counter()
        folder = write_scan_folder(Path(cache) / "scans", args.scans, args.faces)
        args.set = str(folder)
        print(
            f"wrote {args.scans} synthetic scans of {args.faces} faces to {folder} "
            f"in {time.perf_counter() - started:.1f} s"
        )
    try:
        started = time.perf_counter()
        records = build_object_set(args.set, cache_dir=cache, workers=args.workers)
        scratch_s = time.perf_counter() - started
        objects = {o.id: o for o in load_object_set(args.set, cache_dir=cache)}
        unbuilt = sorted(i for i, o in objects.items() if getattr(o, "meta", None) is None)
        if unbuilt:  # analytic shapes (primitives): no mesh pipeline to measure
            print(f"--set {args.set}: {len(unbuilt)} objects ({unbuilt[0]}, ...) are not built from meshes, "
                  "so there is nothing to measure; give a mesh set (default, pybullet) or a folder of meshes",
                  file=sys.stderr)
            return 2
        _print_objects(records, objects)
        _print_build(records, objects, scratch_s, args.workers)
        _print_cache_load(args.set, cache)
        _print_object_geometry(objects)
        _print_sdf_speed(objects)
    finally:
        if temporary is not None:
            temporary.cleanup()
    print(f"cache: {Path(cache)}" + (" (deleted)" if temporary is not None else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
