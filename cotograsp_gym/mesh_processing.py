"""Mesh reading, units, validation, repair, convex decomposition and surface sampling.

Turning an arbitrary mesh file into something the simulator and the scorers can trust:

1. **Read** (``.obj``, ``.stl``, ``.ply``; trimesh, imported lazily). Unreadable or empty
   files raise :class:`InvalidMeshError` naming the file.
2. **Units** (:func:`units_scale`): meshes are taken to be in metres; a mesh whose longest
   side only makes sense in millimetres (10-500 mm) is scaled by 1/1000 and the rescale is
   logged. Anything else outside the object size range (1-50 cm) is an "absurd size"
   error; ``units="mm" | "cm" | "m"`` forces a unit.
3. **Repair where safe** (:func:`repair_mesh`): merge vertices closer than 1 um, drop
   degenerate and duplicate triangles, fill holes whose boundary is a simple, nearly
   planar loop (a fan from the loop's centre), fuse overlapping closed parts (a boolean
   union, manifold3d) and keep the largest part if the dropped ones are small (slivers,
   < 20 % of the volume), fix the winding so normals point outwards. What cannot be
   repaired safely raises :class:`InvalidMeshError`: non-manifold edges, holes with
   tangled or strongly curved boundaries, several big disconnected parts, no volume.
4. **Convex decomposition** (:func:`convex_decomposition`): MuJoCo collides a mesh geom as
   its convex hull, so a non-convex object is split into convex pieces with CoACD (seeded,
   capped at ``max_pieces``); a nearly convex one (convexity >= 0.97) is its hull.
5. **Surface samples** with outward normals (:func:`sample_surface`) and **mass
   properties** (:func:`mass_properties`) of the repaired mesh.

All lengths are metres once step 2 has run.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import InvalidMeshError  # noqa: F401  (raised here; defined with the other errors)

logger = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".stl", ".ply")
MIN_SIZE_M = 0.01  # longest side of a graspable object: 1 cm ...
MAX_SIZE_M = 0.5  # ... to 50 cm (the default set spans 2-25 cm)
UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001}
MERGE_DIGITS = 6  # vertices equal to 1 um (after units) are merged
MAX_DROPPED_VOLUME_SHARE = 0.2  # dropping smaller parts is "safe" below this share
HOLE_FLATNESS = 0.15  # a hole is filled if its loop is within 15 % of its size of a plane
MIN_VOLUME_M3 = 1e-8  # 0.01 cm^3
CONVEX_ENOUGH = 0.97  # convexity above which the hull is the only collision piece
FUSE_GROWTH_M = 2e-4  # convex parts are grown by 0.2 mm before they are fused
DEFAULT_MAX_PIECES = 24


@dataclass
class RepairReport:
    """What :func:`repair_mesh` changed (human-readable notes, stored in the cache meta)."""

    notes: list[str] = field(default_factory=list)

    def add(self, note: str) -> None:
        self.notes.append(note)


# ---------------------------------------------------------------------------- reading


def read_mesh_file(
    path: str | os.PathLike[str], source: str | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices (V, 3) and triangles (F, 3) of a mesh file, in file units, unprocessed.

    Args:
        path: the file.
        source: how messages name it (default: the path as given).

    Raises:
        InvalidMeshError: missing, empty or unreadable file, unknown format, no triangles.
    """
    import trimesh

    path = Path(path)
    name = source or str(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InvalidMeshError(name, f"unknown mesh format {path.suffix!r}; valid: {MESH_SUFFIXES}")
    if not path.is_file():
        raise InvalidMeshError(name, "file not found")
    if path.stat().st_size == 0:
        raise InvalidMeshError(name, "empty file (0 bytes)")
    try:
        mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
    except Exception as error:  # trimesh raises many kinds; all mean "unreadable"
        raise InvalidMeshError(name, f"unreadable {path.suffix} file ({error})") from error
    faces = getattr(mesh, "faces", None)
    if faces is None or len(faces) == 0:
        raise InvalidMeshError(name, "empty mesh: no triangles")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if not np.all(np.isfinite(vertices)):
        raise InvalidMeshError(name, "vertex coordinates that are NaN or infinite")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InvalidMeshError(name, "triangles that index missing vertices")
    return vertices, faces


def units_scale(
    longest_side: float, units: str = "auto", source: str = "mesh"
) -> tuple[float, str]:
    """Scale from file units to metres, and a note saying what was decided.

    Args:
        longest_side: longest side of the mesh's bounding box, in file units.
        units: "auto" (metres, or millimetres when only that makes sense), "m", "cm", "mm",
            or "scale:<factor>" (an explicit factor, as a URDF's mesh scale).
        source: the file, for messages.

    Raises:
        InvalidMeshError: the size is absurd in the given (or every plausible) unit.
        ValueError: unknown ``units``.
    """
    if units != "auto":
        if units.startswith("scale:"):
            scale = float(units.partition(":")[2])
        elif units in UNIT_SCALES:
            scale = UNIT_SCALES[units]
        else:
            raise ValueError(
                f"units {units!r} not in ['auto', {', '.join(map(repr, UNIT_SCALES))}, 'scale:<f>']"
            )
        size = longest_side * scale
        if not MIN_SIZE_M <= size <= MAX_SIZE_M:
            raise InvalidMeshError(
                source,
                f"absurd size: longest side {size:.4g} m in the given units {units!r} "
                f"(objects must be {MIN_SIZE_M * 100:.0f}-{MAX_SIZE_M * 100:.0f} cm)",
            )
        return scale, f"units {units} given (scale {scale:g})"
    if MIN_SIZE_M <= longest_side <= MAX_SIZE_M:
        return 1.0, "units: metres"
    if MIN_SIZE_M <= longest_side / 1000.0 <= MAX_SIZE_M:
        note = f"units: millimetres detected (longest side {longest_side:.4g}), scaled by 0.001"
        logger.info("%s: %s", source, note)
        return 0.001, note
    raise InvalidMeshError(
        source,
        f"absurd size: longest side {longest_side:.4g} (file units) is neither "
        f"{MIN_SIZE_M}-{MAX_SIZE_M} m nor {MIN_SIZE_M * 1000:.0f}-{MAX_SIZE_M * 1000:.0f} mm; "
        "give units='m', 'cm' or 'mm' if the file is right",
    )


# ---------------------------------------------------------------------------- repair


def _edge_use(faces: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Unique undirected edges (E, 2) and how many triangles use each."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return unique, counts


def _boundary_loops(faces: NDArray[np.int64], source: str) -> list[list[int]]:
    """Simple boundary loops (vertex lists) of a consistently wound open mesh.

    Two holes meeting at one vertex (a pinch) are split there into two simple loops.
    """
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = directed[counts[inverse.ravel()] == 1]
    successors: dict[int, list[int]] = {}
    incoming: dict[int, int] = {}
    for a, b in boundary:
        # The hole runs against the faces' winding: b -> a.
        successors.setdefault(int(b), []).append(int(a))
        incoming[int(a)] = incoming.get(int(a), 0) + 1
    if any(incoming.get(v, 0) != len(out) for v, out in successors.items()) or set(incoming) - set(
        successors
    ):
        raise InvalidMeshError(source, "an open boundary that is not made of closed loops")
    loops: list[list[int]] = []
    for start in list(successors):
        while successors[start]:
            # Walk unused boundary edges until back at the start (an Euler circuit of this
            # boundary piece), cutting off a simple loop whenever a vertex repeats.
            path: list[int] = [start]
            position = {start: 0}
            vertex = start
            while successors[vertex]:
                vertex = successors[vertex].pop()
                if vertex in position:
                    cut = position[vertex]
                    loop = path[cut:]
                    for v in loop[1:]:
                        del position[v]
                    del path[cut + 1 :]
                    if len(loop) >= 3:
                        loops.append(loop)
                    elif len(loop) > 0 and len(loop) < 3:
                        raise InvalidMeshError(source, "a degenerate hole of two edges")
                else:
                    position[vertex] = len(path)
                    path.append(vertex)
            if len(path) > 1:
                raise InvalidMeshError(source, "an open boundary that is not a closed loop")
    return loops


def _fill_holes(mesh, report: RepairReport, source: str):
    """Fan-fill every simple, nearly planar boundary loop of a trimesh (in place copy)."""
    import trimesh

    loops = _boundary_loops(np.asarray(mesh.faces), source)
    if not loops:
        return mesh
    vertices = [np.asarray(mesh.vertices)]
    faces = [np.asarray(mesh.faces)]
    next_index = len(mesh.vertices)
    for loop in loops:
        ring = np.asarray(mesh.vertices)[loop]
        centre = ring.mean(axis=0)
        size = float(np.max(np.linalg.norm(ring - centre, axis=1)))
        _, _singular, rows = np.linalg.svd(ring - centre)
        off_plane = float(np.max(np.abs((ring - centre) @ rows[2])))
        if off_plane > HOLE_FLATNESS * max(size, 1e-12) and off_plane > 1e-4:
            raise InvalidMeshError(
                source,
                f"a hole of {len(loop)} edges whose boundary is far from flat "
                f"({off_plane * 1000:.1f} mm out of plane over {size * 2000:.1f} mm); not repaired",
            )
        vertices.append(centre[None])
        fan = np.array([[loop[i], loop[(i + 1) % len(loop)], next_index] for i in range(len(loop))])
        faces.append(fan)
        next_index += 1
    report.add(f"filled {len(loops)} hole(s) ({', '.join(str(len(l)) for l in loops)} edges)")
    return trimesh.Trimesh(np.concatenate(vertices), np.concatenate(faces), process=False)


def repair_mesh(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    source: str = "mesh",
    merge_digits: int | None = MERGE_DIGITS,
) -> tuple[NDArray[np.float64], NDArray[np.int64], RepairReport]:
    """A watertight, outward-wound mesh from a raw one (metres), or a clear error.

    Args:
        vertices: (V, 3) in metres.
        faces: (F, 3) triangles.
        source: the file or object name, for messages.
        merge_digits: merge vertices equal to this many decimals of a metre (None: no
            merging, for meshes whose connectivity is already right, as manifold3d's
            output, which may keep two vertices at one position where surfaces touch).

    Returns:
        vertices, faces, and a report of what was repaired.

    Raises:
        InvalidMeshError: degenerate, non-manifold beyond repair, several big parts, no
            volume (see the module docstring).
    """
    # trimesh divides by the volume of flat parts on the way; those are reported below.
    with np.errstate(invalid="ignore", divide="ignore"):
        return _repair(vertices, faces, source, merge_digits)


def _clean(mesh, source: str, merge_digits: int | None, report: RepairReport):
    """Merge vertices, drop collapsed and duplicate triangles, refuse non-manifold edges."""
    n_vertices, n_faces = len(mesh.vertices), len(mesh.faces)
    if merge_digits is not None:
        mesh.merge_vertices(merge_tex=True, merge_norm=True, digits_vertex=merge_digits)
    if len(mesh.vertices) < n_vertices:
        report.add(f"merged {n_vertices - len(mesh.vertices)} duplicate vertices")
    # Only collapsed triangles (a repeated vertex) go: removing thin but real slivers
    # would open the surface.
    f = np.asarray(mesh.faces)
    mesh.update_faces((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise InvalidMeshError(source, f"degenerate: all {n_faces} triangles have zero area")
    if len(mesh.faces) < n_faces:
        report.add(f"dropped {n_faces - len(mesh.faces)} degenerate or duplicate triangles")
    _, counts = _edge_use(np.asarray(mesh.faces))
    if np.any(counts > 2):
        raise InvalidMeshError(
            source,
            f"non-manifold: {int(np.sum(counts > 2))} edges shared by more than two triangles; "
            "not repaired",
        )
    return mesh


def _repair(vertices, faces, source, merge_digits):
    import trimesh

    report = RepairReport()
    raw = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)
    try:
        mesh = _clean(raw.copy(), source, merge_digits, report)
    except InvalidMeshError as error:
        if "non-manifold" not in error.problem:
            raise
        # Separate parts whose vertices coincide (a union of parts touching at edges, as
        # exported decompositions) become non-manifold when merged across: clean each
        # part on its own instead, then fuse them below.
        report = RepairReport()
        parts = [_clean(part, source, merge_digits, report) for part in _split(raw)]
        if len(parts) < 2:
            raise
        report.add(f"cleaned {len(parts)} index-separate parts apart")
        mesh = trimesh.util.concatenate(parts)

    parts = _split(mesh)
    area = sum(p.area for p in parts)
    slivers = [p for p in parts if p.area < 0.01 * area]
    if slivers and len(slivers) < len(parts):
        parts = [p for p in parts if p.area >= 0.01 * area]
        share = 100.0 * sum(p.area for p in slivers) / area
        report.add(
            f"dropped {len(slivers)} small loose part(s) (slivers, {share:.2f} % of the area)"
        )
    closed = []
    for part in parts:
        trimesh.repair.fix_winding(part)
        if not part.is_watertight:
            part = _fill_holes(part, report, source)
        part.fix_normals()
        if not part.is_watertight:
            raise InvalidMeshError(source, "not watertight after filling holes; not repaired")
        closed.append(part)
    if not closed:
        raise InvalidMeshError(source, "no closed part: the mesh is an open surface")
    if len(closed) > 1:
        mesh = _fuse_parts(closed, report, source)
    else:
        mesh = closed[0]
    volume = float(mesh.volume)
    if volume < 0:
        mesh.invert()
        volume = -volume
    extent = np.ptp(mesh.vertices, axis=0)
    if volume < MIN_VOLUME_M3 or volume < 1e-4 * float(np.prod(extent)):
        raise InvalidMeshError(
            source, f"no volume: {volume * 1e6:.4g} cm^3 enclosed (a flat or collapsed mesh)"
        )
    if not (mesh.is_watertight and mesh.is_winding_consistent):
        raise InvalidMeshError(source, "not watertight after repair")
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64), report


def _split(mesh) -> list:
    """Connected parts (sharing vertices) of a trimesh, as unprocessed trimeshes.

    (trimesh's own ``split`` may close small holes on the way, hiding what was repaired.)
    """
    import trimesh
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(mesh.faces)
    n = len(mesh.vertices)
    rows = np.repeat(np.arange(len(faces)), 3)
    incidence = coo_matrix((np.ones(rows.size), (rows, faces.ravel())), shape=(len(faces), n))
    count, label = connected_components(incidence.T @ incidence, directed=False)
    del count
    parts = []
    face_label = label[faces[:, 0]]
    for component in np.unique(face_label):
        part_faces = faces[face_label == component]
        keep = np.unique(part_faces)
        remap = np.full(n, -1, dtype=np.int64)
        remap[keep] = np.arange(len(keep))
        parts.append(
            trimesh.Trimesh(np.asarray(mesh.vertices)[keep], remap[part_faces], process=False)
        )
    return parts


def _fuse_parts(parts: list, report: RepairReport, source: str):
    """Union of closed parts; the largest piece of the union, if the rest is small."""
    import manifold3d
    import trimesh

    solids = []
    d = FUSE_GROWTH_M
    cube = np.array([[x, y, z] for x in (-d, d) for y in (-d, d) for z in (-d, d)])
    for part in parts:
        vertices = np.asarray(part.vertices, float)
        if abs(part.volume) >= CONVEX_ENOUGH * hull_volume_m3(vertices):
            # Convex parts (of an exported decomposition) often only touch; grown by
            # FUSE_GROWTH_M they overlap and fuse.
            solid = manifold3d.Manifold.hull_points((vertices[:, None] + cube[None]).reshape(-1, 3))
        else:
            solid = manifold3d.Manifold(
                manifold3d.Mesh(
                    vert_properties=np.asarray(vertices, np.float32),
                    tri_verts=np.asarray(part.faces, np.uint32),
                )
            )
        if solid.status() != manifold3d.Error.NoError:
            raise InvalidMeshError(
                source, f"a closed part that is not a valid solid ({solid.status()})"
            )
        solids.append(solid)
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
    pieces = sorted(union.decompose(), key=lambda m: -m.volume())
    total = sum(p.volume() for p in pieces)
    largest = pieces[0]
    share = 1.0 - largest.volume() / total if total > 0 else 1.0
    if share > MAX_DROPPED_VOLUME_SHARE:
        raise InvalidMeshError(
            source,
            f"{len(pieces)} disconnected parts; the largest holds only "
            f"{100 * (1 - share):.0f} % of the volume, so keeping it alone is not safe",
        )
    report.add(f"fused {len(parts)} closed parts into {len(pieces)}")
    if len(pieces) > 1:
        report.add(f"kept the largest part, dropped {len(pieces) - 1} ({100 * share:.2f} % volume)")
    mesh = largest.to_mesh()
    return trimesh.Trimesh(
        np.asarray(mesh.vert_properties, float)[:, :3], np.asarray(mesh.tri_verts, np.int64)
    )


# ---------------------------------------------------------------------------- derived data


def mass_properties(
    vertices: NDArray[np.float64], faces: NDArray[np.int64]
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """Volume (m^3), centre of mass (3,) and inertia about it for 1 kg (3, 3), uniform density.

    Exact for a closed mesh (signed tetrahedra from the origin).
    """
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    det = np.einsum("ij,ij->i", v0, np.cross(v1, v2))  # 6 x signed tetra volume
    volume = det.sum() / 6.0
    centre = (det[:, None] * (v0 + v1 + v2)).sum(axis=0) / (24.0 * volume)
    # Second moments  int x_i x_j dV  of each tetra (origin, v0, v1, v2).
    s = v0 + v1 + v2
    second = (
        np.einsum("n,ni,nj->ij", det, v0, v0)
        + np.einsum("n,ni,nj->ij", det, v1, v1)
        + np.einsum("n,ni,nj->ij", det, v2, v2)
        + np.einsum("n,ni,nj->ij", det, s, s)
    ) / 120.0
    second = second / volume - np.outer(centre, centre)  # per unit mass, about the centre
    inertia = np.trace(second) * np.eye(3) - second
    return float(volume), centre, inertia


def hull_volume_m3(vertices: NDArray[np.float64]) -> float:
    """Volume of the convex hull of points."""
    from scipy.spatial import ConvexHull

    return float(ConvexHull(vertices).volume)


def sample_surface(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], n: int, seed: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(n, 3) points uniform by area on a mesh and their (n, 3) unit face normals.

    Normals point outwards for an outward-wound mesh. Deterministic for a seed.
    """
    rng = np.random.default_rng(seed)
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    cross = np.cross(v1 - v0, v2 - v0)
    area = np.linalg.norm(cross, axis=1)
    face = rng.choice(len(faces), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    root = np.sqrt(r1)
    points = (
        (1.0 - root)[:, None] * v0[face]
        + (root * (1.0 - r2))[:, None] * v1[face]
        + (root * r2)[:, None] * v2[face]
    )
    normals = cross[face] / area[face, None]
    return points, normals


def convex_decomposition(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    method: str = "coacd",
    max_pieces: int = DEFAULT_MAX_PIECES,
    threshold: float = 0.05,
    seed: int = 0,
) -> list[NDArray[np.float64]]:
    """Convex pieces (each an (n, 3) array of hull vertices) covering a watertight mesh.

    Args:
        method: "coacd" (CoACD, collision-aware, seeded) or "hull" (one convex hull).
        max_pieces: cap on the number of pieces (CoACD merges beyond it).
        threshold: CoACD concavity threshold (0.05: CoACD's default).
        seed: CoACD's random seed.
    """
    volume = mass_properties(vertices, faces)[0]
    if method == "hull" or volume / hull_volume_m3(vertices) >= CONVEX_ENOUGH:
        return [_hull_vertices(vertices)]
    if method != "coacd":
        raise ValueError(f"decomposition method {method!r} not in ['coacd', 'hull']")
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(vertices, float), np.asarray(faces, np.int64)),
        threshold=threshold,
        max_convex_hull=max_pieces,
        max_ch_vertex=64,
        seed=seed,
    )
    pieces = []
    for part_vertices, _ in parts:
        part_vertices = np.asarray(part_vertices, float)
        if len(part_vertices) >= 4 and hull_volume_m3(part_vertices) > 1e-9:
            pieces.append(_hull_vertices(part_vertices))
    if not pieces:
        return [_hull_vertices(vertices)]
    return pieces


def closed_convex_parts(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], min_convexity: float = 0.9
) -> list[NDArray[np.float64]] | None:
    """Hull vertices of each part if a raw mesh is a union of closed, convex parts.

    Meshes exported from a convex decomposition (pybullet's ``random_urdfs``: one closed
    V-HACD part after another) are already decomposed: their parts are the collision
    pieces. Returns None unless there are >= 2 parts, each closed with convexity >=
    ``min_convexity``.
    """
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)
    parts = _split(mesh)  # by the file's own connectivity: parts may touch at vertices
    if len(parts) < 2:
        return None
    pieces = []
    for part in parts:
        part.merge_vertices(digits_vertex=MERGE_DIGITS)
        if not part.is_watertight or len(part.vertices) < 4:
            return None
        hull = hull_volume_m3(np.asarray(part.vertices))
        if hull <= 1e-12 or abs(part.volume) / hull < min_convexity:
            return None
        pieces.append(_hull_vertices(np.asarray(part.vertices)))
    return pieces


def _hull_vertices(points: NDArray[np.float64]) -> NDArray[np.float64]:
    from scipy.spatial import ConvexHull

    return np.asarray(points, float)[ConvexHull(points).vertices]
