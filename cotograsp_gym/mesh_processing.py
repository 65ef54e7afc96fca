"""Mesh reading, units, validation, repair, convex decomposition and surface sampling.

Turning an arbitrary mesh file into something the simulator and the scorers can trust:

1. **Read** (``.obj``, ``.stl``, ``.ply``; trimesh, imported lazily). Unreadable or empty
   files raise :class:`InvalidMeshError` naming the file.
2. **Units** (:func:`units_scale`): meshes are taken to be in metres; a mesh whose longest
   side only makes sense in millimetres (50-500 file units) is scaled by 1/1000, with a
   warning that is logged and kept in the cache metadata (``units_warning``). 10-50 file
   units is ambiguous (1-5 cm in mm, 10-50 cm in cm) and an error asking for ``units=``;
   anything else outside the object size range (1-50 cm) is an "absurd size" error.
   ``units="mm" | "cm" | "m"`` forces a unit.
3. **Repair where safe** (:func:`repair_mesh`, the rule in its docstring): merge vertices
   closer than 1 um, drop collapsed and duplicate triangles, drop sliver parts (loose
   parts under 1 % of the area or of zero area), fill holes whose boundary is a simple
   loop that is nearly planar (any size) or warped but of <= 8 edges (a fan from the
   loop's centre), fuse overlapping closed parts (a boolean union, manifold3d) and keep
   the largest part if the dropped ones are small (< 20 % of the volume), fix the
   winding so normals point outwards. What cannot be repaired safely raises
   :class:`InvalidMeshError`: non-manifold edges, tangled holes, warped holes of more
   than 8 edges, several big disconnected parts, no volume. Errors describe the kept
   mesh, never a dropped sliver.
4. **Convex decomposition** (:func:`convex_decomposition`): MuJoCo collides a mesh geom as
   its convex hull, so a non-convex object is split into convex pieces with CoACD (seeded,
   capped at ``max_pieces``, within a :class:`CoacdBudget`: scans are decimated first);
   a nearly convex one (convexity >= 0.97) is its hull. :func:`collision_fidelity_m`
   measures how far the pieces are from the exact mesh.
5. **Surface samples** with outward normals (:func:`sample_surface`) and **mass
   properties** (:func:`mass_properties`) of the repaired mesh.

All lengths are metres once step 2 has run.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import InvalidMeshError  # raised here; defined with the other errors

logger = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".stl", ".ply")
MIN_SIZE_M = 0.01  # longest side of a graspable object: 1 cm ...
MAX_SIZE_M = 0.5  # ... to 50 cm (the default set spans 2-25 cm)
UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001}
MERGE_DIGITS = 6  # vertices equal to 1 um (after units) are merged
MAX_DROPPED_VOLUME_SHARE = 0.2  # dropping smaller parts is "safe" below this share
# A loose part under 1 % of the area is a sliver and is dropped. Issue 15's YCB / ContactDB
# slivers are 2-face parts of <= 1e-9 m^2, under 1e-6 of any graspable object's area (a 2 cm
# cube has 2.4e-3 m^2); a real second body (issue 15's multi-part case: 40 % of the area)
# is far above the line, and a part between is judged by the volume rule of the fusion.
SLIVER_AREA_SHARE = 0.01
ZERO_AREA_M2 = 1e-12  # a triangle under 1 um x 1 um (the vertex merge grid) has zero area
HOLE_FLATNESS = 0.15  # a hole is filled if its loop is within 15 % of its size of a plane
# Warped holes (far from a plane) are fan-filled up to 8 edges: issue 15's stapler scan has
# a 4-edge hole 1.5 mm out of plane over 6 mm; 8 edges is the 1-ring of a scan vertex of
# valence <= 8, the largest a missing vertex leaves.
MAX_WARPED_HOLE_EDGES = 8
# Warped-hole patches may hold at most 5 % of the repaired surface: the stapler's 4-edge
# hole (6 mm across) is ~0.01 % of a 15 cm object's; a flat hole's patch is a plane cap and
# has no such limit.
MAX_FILL_AREA_SHARE = 0.05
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
        if longest_side * UNIT_SCALES["cm"] <= MAX_SIZE_M:
            # 10-50 file units: 1-5 cm in millimetres, 10-50 cm in centimetres, 10-50 m in
            # metres (issue 22: a 10 m box was read as a 1 cm cube). Only the user knows.
            raise InvalidMeshError(
                source,
                f"ambiguous units: longest side {longest_side:.4g} (file units) is "
                f"{longest_side / 10:.4g} cm if millimetres or {longest_side:.4g} cm if "
                "centimetres (or metres: absurd); give units='mm' or units='cm' "
                "(valid: 'auto', 'm', 'cm', 'mm', 'scale:<factor>')",
            )
        note = (
            f"units: millimetres assumed (longest side {longest_side:.4g} file units is "
            f"absurd in metres), scaled by 0.001 to {longest_side / 10:.4g} cm; give units= "
            "if that is wrong"
        )
        logger.warning("%s: %s", source, note)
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
    """Fan-fill the boundary loops of a consistently wound trimesh (a new trimesh).

    A loop is filled with a fan from its centroid if it is nearly planar (within
    :data:`HOLE_FLATNESS` of its size off its best-fit plane: any number of edges) or,
    warped, if it has at most :data:`MAX_WARPED_HOLE_EDGES` edges (a scan's small hole:
    the fan is a patch of a few triangles). The filled mesh is re-checked by the caller
    (watertight) and here: the patches must hold under :data:`MAX_FILL_AREA_SHARE` of the
    area.

    Raises:
        InvalidMeshError: a warped hole of more edges, or patches too large, naming the
            hole's edges and size.
    """
    import trimesh

    loops = _boundary_loops(np.asarray(mesh.faces), source)
    if not loops:
        return mesh
    vertices = [np.asarray(mesh.vertices)]
    faces = [np.asarray(mesh.faces)]
    next_index = len(mesh.vertices)
    warped = 0
    warped_fan = []  # per fan triangle: is it part of a warped hole's patch
    for loop in loops:
        ring = np.asarray(mesh.vertices)[loop]
        centre = ring.mean(axis=0)
        size = float(np.max(np.linalg.norm(ring - centre, axis=1)))
        _, _singular, rows = np.linalg.svd(ring - centre)
        off_plane = float(np.max(np.abs((ring - centre) @ rows[2])))
        is_warped = off_plane > HOLE_FLATNESS * max(size, 1e-12) and off_plane > 1e-4
        if is_warped and len(loop) > MAX_WARPED_HOLE_EDGES:
            raise InvalidMeshError(
                source,
                f"a hole of {len(loop)} edges whose boundary is far from flat "
                f"({off_plane * 1000:.1f} mm out of plane over {size * 2000:.1f} mm); "
                f"only warped holes of up to {MAX_WARPED_HOLE_EDGES} edges are filled",
            )
        warped += is_warped
        vertices.append(centre[None])
        faces.append(
            np.array([[loop[i], loop[(i + 1) % len(loop)], next_index] for i in range(len(loop))])
        )
        warped_fan += [is_warped] * len(loop)
        next_index += 1
    filled = trimesh.Trimesh(np.concatenate(vertices), np.concatenate(faces), process=False)
    patch_m2 = float(_face_areas_m2(filled)[len(mesh.faces) :][np.array(warped_fan)].sum())
    if patch_m2 > MAX_FILL_AREA_SHARE * float(filled.area):
        raise InvalidMeshError(
            source,
            f"warped holes too large to fill safely: {warped} hole(s) would cover "
            f"{100 * patch_m2 / float(filled.area):.1f} % of the surface "
            f"(at most {100 * MAX_FILL_AREA_SHARE:g} % is filled)",
        )
    report.add(
        f"filled {len(loops)} hole(s) ({', '.join(str(len(loop)) for loop in loops)} edges"
        + (f"; {warped} warped" if warped else "")
        + ")"
    )
    return filled


def repair_mesh(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    source: str = "mesh",
    merge_digits: int | None = MERGE_DIGITS,
) -> tuple[NDArray[np.float64], NDArray[np.int64], RepairReport]:
    """A watertight, outward-wound mesh from a raw one (metres), or a clear error.

    The rule, in order (see also the module docstring):

    1. merge vertices equal to ``merge_digits`` decimals of a metre (an STL's per-face
       copies of its vertices become one vertex), drop triangles with a repeated vertex
       and duplicated triangles;
    2. split into connected parts and drop the **slivers**: parts under
       :data:`SLIVER_AREA_SHARE` of the total area, or made only of zero-area triangles
       (< :data:`ZERO_AREA_M2` each). Errors from here on describe what is kept, never a
       sliver;
    3. refuse non-manifold edges; fill holes (:func:`_fill_holes`: flat ones of any size,
       warped ones of up to :data:`MAX_WARPED_HOLE_EDGES` edges), then re-check that each
       part is watertight;
    4. fuse several closed parts (a boolean union) and keep the largest piece only if the
       rest holds under :data:`MAX_DROPPED_VOLUME_SHARE` of the volume; else an error
       ("several big disconnected parts");
    5. require a volume (:data:`MIN_VOLUME_M3`, and 1e-4 of the bounding box).

    Args:
        vertices: (V, 3) in metres.
        faces: (F, 3) triangles.
        source: the file or object name, for messages.
        merge_digits: merge vertices equal to this many decimals of a metre (None: no
            merging, for meshes whose connectivity is already right, as manifold3d's
            output, which may keep two vertices at one position where surfaces touch).

    Returns:
        vertices (V', 3), faces (F', 3), and a report of what was repaired.

    Raises:
        InvalidMeshError: degenerate, non-manifold beyond repair, several big parts, no
            volume, a hole that cannot be filled safely.
    """
    # trimesh divides by the volume of flat parts on the way; those are reported below.
    with np.errstate(invalid="ignore", divide="ignore"):
        return _repair(vertices, faces, source, merge_digits)


def _clean(mesh, merge_digits: int | None, report: RepairReport):
    """Merge vertices, drop collapsed and duplicate triangles (never raises; may empty)."""
    n_vertices, n_faces = len(mesh.vertices), len(mesh.faces)
    if merge_digits is not None:
        mesh.merge_vertices(merge_tex=True, merge_norm=True, digits_vertex=merge_digits)
    if len(mesh.vertices) < n_vertices:
        report.add(f"merged {n_vertices - len(mesh.vertices)} duplicate vertices")
    # Only collapsed triangles (a repeated vertex) go here: removing thin but real
    # triangles of a body would open its surface (zero-area loose parts go as slivers).
    f = np.asarray(mesh.faces)
    mesh.update_faces((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    if len(mesh.faces):
        mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < n_faces:
        report.add(f"dropped {n_faces - len(mesh.faces)} collapsed or duplicate triangles")
    return mesh


def _face_areas_m2(mesh) -> NDArray[np.float64]:
    """(F,) triangle areas."""
    tri = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _drop_slivers(parts: list, n_faces: int, report: RepairReport, source: str) -> list:
    """The parts that are not slivers (the rule of :func:`repair_mesh`, step 2).

    Raises:
        InvalidMeshError: every triangle has zero area (nothing is left).
    """
    areas = [_face_areas_m2(p) for p in parts]
    total = float(sum(a.sum() for a in areas))
    if not parts or total <= ZERO_AREA_M2 * max(1, n_faces):
        raise InvalidMeshError(source, f"degenerate: all {n_faces} triangles have zero area")
    kept, dropped, dropped_faces, dropped_area = [], 0, 0, 0.0
    for part, area in zip(parts, areas):
        if area.sum() < SLIVER_AREA_SHARE * total or np.all(area < ZERO_AREA_M2):
            dropped, dropped_faces, dropped_area = (
                dropped + 1,
                dropped_faces + len(area),
                dropped_area + float(area.sum()),
            )
        else:
            kept.append(part)
    if dropped:
        report.add(
            f"dropped {dropped} sliver part(s) ({dropped_faces} triangles, "
            f"{100.0 * dropped_area / total:.3g} % of the area; rule: a loose part under "
            f"{100 * SLIVER_AREA_SHARE:g} % of the area or of zero area)"
        )
    return kept


def _non_manifold_edges(faces: NDArray[np.int64]) -> int:
    """How many edges more than two triangles share."""
    if len(faces) == 0:
        return 0
    _, counts = _edge_use(faces)
    return int(np.sum(counts > 2))


def _repair(vertices, faces, source, merge_digits):
    import trimesh

    report = RepairReport()
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    raw = trimesh.Trimesh(np.asarray(vertices, float), faces, process=False)
    mesh = _clean(raw.copy(), merge_digits, report)
    parts = _drop_slivers(_split(mesh) if len(mesh.faces) else [], len(faces), report, source)
    bad_edges = sum(_non_manifold_edges(np.asarray(p.faces)) for p in parts)
    if bad_edges:
        # Separate parts whose vertices coincide (a union of parts touching at edges, as
        # exported decompositions) become non-manifold when merged across: clean each
        # part of the file's own connectivity on its own instead, then fuse them below.
        report = RepairReport()
        raw_parts = [_clean(part, merge_digits, report) for part in _split(raw)]
        raw_parts = [p for q in raw_parts if len(q.faces) for p in _split(q)]
        if len(raw_parts) < 2:
            raise _non_manifold_error(source, bad_edges)
        try:
            parts = _drop_slivers(raw_parts, len(faces), report, source)
        except InvalidMeshError:
            parts = []
        still = sum(_non_manifold_edges(np.asarray(p.faces)) for p in parts)
        if still or not parts or not all(p.is_watertight for p in parts):
            # Not a union of closed parts (an STL's unshared triangles are one open part
            # each): the merged mesh's non-manifold edges are the problem to name.
            raise _non_manifold_error(source, still or bad_edges)
        report.add(f"cleaned {len(raw_parts)} index-separate parts apart")

    closed = []
    for part in parts:
        trimesh.repair.fix_winding(part)
        if not part.is_watertight:
            part = _fill_holes(part, report, source)
        part.fix_normals()
        if not part.is_watertight:
            raise InvalidMeshError(source, "not watertight after filling holes; not repaired")
        closed.append(part)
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


def _non_manifold_error(source: str, edges: int) -> InvalidMeshError:
    return InvalidMeshError(
        source, f"non-manifold: {edges} edges shared by more than two triangles; not repaired"
    )


def _face_components(faces: NDArray[np.int64], n_vertices: int) -> NDArray[np.int64]:
    """(F,) connected-component label of each triangle (triangles sharing vertices)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.repeat(np.arange(len(faces)), 3)
    incidence = coo_matrix(
        (np.ones(rows.size), (rows, faces.ravel())), shape=(len(faces), n_vertices)
    )
    _count, label = connected_components(incidence.T @ incidence, directed=False)
    return label[faces[:, 0]]


def _split(mesh) -> list:
    """Connected parts (sharing vertices) of a trimesh, as unprocessed trimeshes.

    (trimesh's own ``split`` may close small holes on the way, hiding what was repaired.)
    """
    import trimesh

    faces = np.asarray(mesh.faces)
    n = len(mesh.vertices)
    face_label = _face_components(faces, n)
    parts = []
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


@dataclass(frozen=True)
class CoacdBudget:
    """How much work CoACD may do on one mesh (:func:`convex_decomposition`).

    CoACD on a 16k-face scan with its defaults takes 90-150 s (issue 15: 1-123 s per
    object; 114-152 s measured here on synthetic 16k-face scans, shared 2-core machine).
    Most of it is its cutting of a dense mesh (its own remeshing of the input at
    ``preprocess_resolution`` when ``preprocess_mode`` is on) and the merging of many
    parts. The budget decimates the (watertight) input to ``max_faces`` with quadric edge
    collapses (libigl ``qslim``), skips CoACD's remeshing (the input is already a
    manifold), and caps the search. :func:`collision_fidelity_m` measures what this costs
    in collision accuracy; the cache records it per object (``collision_*_m``).

    Attributes:
        max_faces: meshes with more faces are decimated to this many first.
        resolution: CoACD's sampling resolution of the concavity metric.
        mcts_iterations / mcts_nodes / mcts_max_depth: CoACD's tree search.
        preprocess_mode: CoACD's remeshing of the input ("off": none).
    """

    # Chosen by a sweep on synthetic 16k-face scans (mug, Duplo brick, bowl; objects/README.md
    # "Scan-sized meshes"): this budget took 3.9-9 s of CoACD per object instead of
    # 114-152 s with CoACD's defaults, with the pieces' surface within 0.5-1.7 mm of the
    # exact mesh on average; 2000 faces / 1000 resolution / 60 iterations took 2x longer
    # for the same fidelity, 16 pieces instead of 24 no faster and worse.
    max_faces: int = 1000
    resolution: int = 500  # CoACD default 2000
    mcts_iterations: int = 30  # CoACD default 150
    mcts_nodes: int = 10  # CoACD default 20
    mcts_max_depth: int = 2  # CoACD default 3
    preprocess_mode: str = "off"  # CoACD default "auto" (remeshes the input)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def decimate_mesh(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], max_faces: int
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A watertight mesh reduced to at most ``max_faces`` faces (libigl qslim).

    Returns the input unchanged if it is small enough or if the decimated mesh is not
    watertight (qslim keeps a closed manifold closed, but this is checked).

    Args:
        vertices: (V, 3); faces: (F, 3) of a watertight mesh.

    Returns:
        vertices (V', 3), faces (F', 3).
    """
    if len(faces) <= max_faces:
        return vertices, faces
    import igl

    from_v = np.ascontiguousarray(vertices, dtype=np.float64)
    from_f = np.ascontiguousarray(faces, dtype=np.int32)
    out_v, out_f, _, _ = igl.qslim(from_v, from_f, int(max_faces))
    out_v, out_f = np.asarray(out_v, float), np.asarray(out_f, np.int64)
    _, counts = _edge_use(out_f) if len(out_f) else (None, np.array([1]))
    if len(out_f) < 4 or np.any(counts != 2):
        logger.info(
            "decimation to %d faces did not stay closed; CoACD gets the full mesh", max_faces
        )
        return vertices, faces
    return out_v, out_f


def convex_decomposition(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    method: str = "coacd",
    max_pieces: int = DEFAULT_MAX_PIECES,
    threshold: float = 0.05,
    seed: int = 0,
    budget: CoacdBudget | None = None,
) -> list[NDArray[np.float64]]:
    """Convex pieces (each an (n, 3) array of hull vertices) covering a watertight mesh.

    Args:
        vertices: (V, 3); faces: (F, 3) of a watertight mesh (metres).
        method: "coacd" (CoACD, collision-aware, seeded) or "hull" (one convex hull).
        max_pieces: cap on the number of pieces (CoACD merges beyond it).
        threshold: CoACD concavity threshold (0.05: CoACD's default).
        seed: CoACD's random seed.
        budget: CoACD's work limits (default :class:`CoacdBudget`).
    """
    if method not in ("coacd", "hull"):
        raise ValueError(f"decomposition method {method!r} not in ['coacd', 'hull']")
    volume = mass_properties(vertices, faces)[0]
    if method == "hull" or volume / hull_volume_m3(vertices) >= CONVEX_ENOUGH:
        return [_hull_vertices(vertices)]
    import coacd

    budget = budget or CoacdBudget()
    small_v, small_f = decimate_mesh(vertices, faces, budget.max_faces)
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(small_v, float), np.asarray(small_f, np.int64)),
        threshold=threshold,
        max_convex_hull=max_pieces,
        max_ch_vertex=64,
        seed=seed,
        preprocess_mode=budget.preprocess_mode,
        resolution=budget.resolution,
        mcts_iterations=budget.mcts_iterations,
        mcts_nodes=budget.mcts_nodes,
        mcts_max_depth=budget.mcts_max_depth,
    )
    pieces = []
    for part_vertices, _ in parts:
        part_vertices = np.asarray(part_vertices, float)
        if len(part_vertices) >= 4 and hull_volume_m3(part_vertices) > 1e-9:
            pieces.append(_hull_vertices(part_vertices))
    if not pieces:
        return [_hull_vertices(vertices)]
    return pieces


def collision_fidelity_m(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    pieces: Sequence[NDArray[np.float64]],
    n: int = 4000,
    seed: int = 0,
) -> dict[str, float]:
    """How far the collision pieces' surface is from the exact mesh, both ways.

    - **bulge**: points sampled uniformly by area on the pieces' outer surface (hull
      surface points inside no other piece), their exact signed distance to the mesh
      (libigl), positive part: how far the collision geometry sticks out of the object.
    - **gap**: the mesh's surface samples, their exact distance to the union of the
      pieces where they lie outside every piece: how far the object's surface is
      uncovered (a finger could sink in by that much).

    Args:
        vertices: (V, 3); faces: (F, 3) of the watertight mesh (same frame as the pieces).
        pieces: convex pieces, each (n_i, 3) hull vertices.
        n: samples on each surface.
        seed: sampling seed.

    Returns:
        ``collision_bulge_max_m``, ``collision_bulge_mean_m``, ``collision_gap_max_m``,
        ``collision_gap_mean_m`` (means over all samples, zeros included).
    """
    import igl
    from scipy.spatial import ConvexHull

    from cotograsp_gym.sdf_grid import exact_signed_distance_m

    rng = np.random.default_rng(seed)
    hulls = [ConvexHull(np.asarray(p, float)) for p in pieces]
    areas = np.array([h.area for h in hulls])
    counts = np.maximum(1, np.round(n * areas / areas.sum())).astype(int)
    samples, owner = [], []
    for i, (hull, count) in enumerate(zip(hulls, counts)):
        points, _ = sample_surface(
            hull.points, hull.simplices, int(count), int(rng.integers(2**31))
        )
        samples.append(points)
        owner.append(np.full(len(points), i))
    points, owner = np.concatenate(samples), np.concatenate(owner)
    outer = np.ones(len(points), dtype=bool)
    for i, hull in enumerate(hulls):
        inside = np.max(points @ hull.equations[:, :3].T + hull.equations[:, 3], axis=1) < -1e-7
        outer &= (owner == i) | ~inside
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    bulge = np.maximum(exact_signed_distance_m(v, f, points[outer]), 0.0)
    surface, _ = sample_surface(v, f, n, int(rng.integers(2**31)))
    gap = np.full(len(surface), np.inf)
    for hull in hulls:
        plane = np.max(surface @ hull.equations[:, :3].T + hull.equations[:, 3], axis=1)
        outside = plane > 0.0
        distance = np.zeros(len(surface))
        if outside.any():
            squared = igl.point_mesh_squared_distance(
                np.ascontiguousarray(surface[outside]),
                np.ascontiguousarray(hull.points, dtype=np.float64),
                np.ascontiguousarray(hull.simplices, dtype=np.int64),
            )[0]
            distance[outside] = np.sqrt(squared)
        gap = np.minimum(gap, distance)
    return {
        "collision_bulge_max_m": float(bulge.max(initial=0.0)),
        "collision_bulge_mean_m": float(bulge.mean()) if len(bulge) else 0.0,
        "collision_gap_max_m": float(gap.max(initial=0.0)),
        "collision_gap_mean_m": float(gap.mean()),
    }


def closed_convex_parts(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    min_convexity: float = 0.9,
    max_parts: int = DEFAULT_MAX_PIECES,
) -> list[NDArray[np.float64]] | None:
    """Hull vertices of each part if a raw mesh is a union of closed, convex parts.

    Meshes exported from a convex decomposition (pybullet's ``random_urdfs``: one closed
    V-HACD part after another) are already decomposed: their parts are the collision
    pieces. Returns None unless there are 2 to ``max_parts`` parts, each closed with
    convexity >= ``min_convexity`` (an STL's unshared per-face vertices make every
    triangle a part: None at once).
    """
    import trimesh

    faces = np.asarray(faces, np.int64)
    if not 2 <= len(np.unique(_face_components(faces, len(vertices)))) <= max_parts:
        return None
    mesh = trimesh.Trimesh(np.asarray(vertices, float), faces, process=False)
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
