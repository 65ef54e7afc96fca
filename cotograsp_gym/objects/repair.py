"""Mesh repair where it is safe (:func:`repair_mesh`), and the errors where it is not.

Step 3 of the mesh pipeline (:mod:`cotograsp_gym.objects.meshes`): merge vertices, drop
collapsed, duplicate and sliver faces, remove scans' tiny fins, fill simple holes, fuse
overlapping closed parts, keep several closed bodies of which none dominates as one
multi-part object, fix the winding; other non-manifold edges, tangled or warped holes,
invalid bodies and no volume raise :class:`~cotograsp_gym.errors.InvalidMeshError`.
Lengths in metres. The rules, bounds and measurements are in ``docs/mesh_repair.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import InvalidMeshError  # raised here; defined with the other errors
from cotograsp_gym.objects.meshes import CONVEX_ENOUGH, hull_volume_m3

MERGE_DIGITS = 6  # vertices equal to 1 um (after units) are merged
MAX_DROPPED_VOLUME_SHARE = 0.2  # dropping smaller parts is "safe" below this share
# A loose part under 1 % of the area is a sliver and is dropped. The YCB / ContactDB
# slivers are 2-face parts of <= 1e-9 m^2, under 1e-6 of any graspable object's area (a 2 cm
# cube has 2.4e-3 m^2); a real second body (the multi-part scan of docs/sources.md#scans: 40 % of the area)
# is far above the line, and a part between is judged by the volume rule of the fusion.
SLIVER_AREA_SHARE = 0.01
ZERO_AREA_M2 = 1e-12  # a triangle under 1 um x 1 um (the vertex merge grid) has zero area
HOLE_FLATNESS = 0.15  # a hole is filled if its loop is within 15 % of its size of a plane
# Warped holes (far from a plane) are fan-filled up to 8 edges: the stapler scan (docs/sources.md#scans) has
# a 4-edge hole 1.5 mm out of plane over 6 mm; 8 edges is the 1-ring of a scan vertex of
# valence <= 8, the largest a missing vertex leaves.
MAX_WARPED_HOLE_EDGES = 8
# Warped-hole patches may hold at most 5 % of the repaired surface: the stapler's 4-edge
# hole (6 mm across) is ~0.01 % of a 15 cm object's; a flat hole's patch is a plane cap and
# has no such limit.
MAX_FILL_AREA_SHARE = 0.05
MIN_VOLUME_M3 = 1e-8  # 0.01 cm^3
FUSE_GROWTH_M = 2e-4  # convex parts are grown by 0.2 mm before they are fused
# Fins (docs/mesh_repair.md "Fins"): back-to-back duplicate triangles on a body edge. On the
# four defective YCB google_16k test scans (tests/data/meshes/ycb) a fin triangle has
# 1.7e-13 to 3.9e-10 m^2 and spans at most 0.21 mm, a file's fins hold at most 1.2e-9 m^2;
# the bounds are ~8x / ~20x those, and still a 0.1 mm square in area (under 2e-5 of a 1 cm
# cube's surface, far below the 1-2 mm SDF grid spacing).
MAX_FIN_AREA_M2 = 1e-8  # all triangles a fin repair removes, together
MAX_FIN_SIZE_M = 5e-3  # longest side of the bounding box of any one removed triangle
# A back-to-back pair encloses no volume and a zero-area triangle none, so the enclosed
# volume may change only by rounding: measured <= 1e-15 relative on the test scans.
MAX_FIN_VOLUME_CHANGE = 1e-6  # relative


@dataclass
class RepairReport:
    """What :func:`repair_mesh` changed (human-readable notes, stored in the cache meta)."""

    notes: list[str] = field(default_factory=list)
    # Structured facts for the cache meta, set only by the fin repair ("fin_repair") and
    # the multi-part rule ("multi_part", "bodies"); empty for every other mesh.
    facts: dict = field(default_factory=dict)

    def add(self, note: str) -> None:
        self.notes.append(note)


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
    3. non-manifold edges: clean touching closed parts apart (an exported decomposition),
       else remove fins (:func:`_remove_fins`: back-to-back duplicate and zero-area
       triangles, if that closes the body within :data:`MAX_FIN_AREA_M2`,
       :data:`MAX_FIN_SIZE_M`, :data:`MAX_FIN_VOLUME_CHANGE`), else refuse them; fill
       holes (:func:`_fill_holes`: flat ones of any size,
       warped ones of up to :data:`MAX_WARPED_HOLE_EDGES` edges), then re-check that each
       part is watertight;
    4. fuse several closed parts (a boolean union) and keep the largest piece only if the
       rest holds under :data:`MAX_DROPPED_VOLUME_SHARE` of the volume; else keep every
       body, each checked closed, as one multi-part object (:func:`_multi_part`; the
       report's ``facts`` say ``multi_part`` and each body's volume share);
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
        InvalidMeshError: degenerate, non-manifold beyond repair, an invalid body of a
            multi-part object, no volume, a hole that cannot be filled safely.
    """
    # trimesh divides by the volume of flat parts on the way; those are reported below.
    with np.errstate(invalid="ignore", divide="ignore"):
        return _repair(vertices, faces, source, merge_digits)


def _merge_vertices(mesh, merge_digits: int | None, report: RepairReport) -> None:
    """Merge ``mesh``'s vertices equal to ``merge_digits`` decimals, in place (None: not at
    all); the report says how many went."""
    n_vertices = len(mesh.vertices)
    if merge_digits is not None:
        mesh.merge_vertices(merge_tex=True, merge_norm=True, digits_vertex=merge_digits)
    if len(mesh.vertices) < n_vertices:
        report.add(f"merged {n_vertices - len(mesh.vertices)} duplicate vertices")


def _clean(mesh, merge_digits: int | None, report: RepairReport):
    """Merge vertices, drop collapsed and duplicate triangles (never raises; may empty)."""
    n_faces = len(mesh.faces)
    _merge_vertices(mesh, merge_digits, report)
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
        try:
            parts, report = _separate_parts(raw, merge_digits, source, bad_edges)
        except InvalidMeshError as error:
            # Not a union of closed parts: a scan's fins may be what is wrong (one
            # component analysis of the merged mesh, :func:`_remove_fins`).
            mesh, report = _remove_fins(raw, merge_digits, source, error)
            parts = _drop_slivers(_split(mesh), len(faces), report, source)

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


def _separate_parts(raw, merge_digits, source: str, bad_edges: int) -> tuple[list, RepairReport]:
    """The closed parts of a file whose parts touch (index-separate), cleaned one by one.

    Separate parts whose vertices coincide (a union of parts touching at edges, as
    exported decompositions) become non-manifold when merged across: each part of the
    file's own connectivity is cleaned on its own instead, and fused by the caller.

    Raises:
        InvalidMeshError: the non-manifold error, if the file is not such a union.
    """
    report = RepairReport()
    labels = _face_components(np.asarray(raw.faces), len(raw.vertices))
    if np.bincount(labels).max() < 4:
        # Every part of the file's own connectivity has under 4 triangles (an STL's
        # unshared per-face vertices: one part per triangle), and no such part is closed:
        # the parts cannot be a union of closed bodies. (Cleaning 16k one-triangle parts
        # one by one took ~40 s a scan before this test; the answer is the same.)
        raise _non_manifold_error(source, bad_edges)
    raw_parts = [_clean(part, merge_digits, report) for part in _split(raw, labels)]
    raw_parts = [p for q in raw_parts if len(q.faces) for p in _split(q)]
    if len(raw_parts) < 2:
        raise _non_manifold_error(source, bad_edges)
    try:
        parts = _drop_slivers(raw_parts, len(raw.faces), report, source)
    except InvalidMeshError:
        parts = []
    still = sum(_non_manifold_edges(np.asarray(p.faces)) for p in parts)
    if still or not parts or not all(p.is_watertight for p in parts):
        # Not a union of closed parts (an STL's unshared triangles are one open part
        # each): the merged mesh's non-manifold edges are the problem to name.
        raise _non_manifold_error(source, still or bad_edges)
    report.add(f"cleaned {len(raw_parts)} index-separate parts apart")
    return parts, report


def _signed_volume_m3(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> float:
    """Enclosed signed volume (signed tetrahedra from the origin; any faces, closed or not)."""
    if len(faces) == 0:
        return 0.0
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() / 6.0)


def _remove_fins(raw, merge_digits, source: str, error: InvalidMeshError):
    """The merged mesh without its fins, if that closes it: (trimesh, report), or an error.

    A **fin** is two back-to-back triangles on the same three vertices hanging off a body
    edge (that edge is then used by four triangles); scans carry them with **collapsed**
    triangles (a repeated vertex) beside them. Removed, in one pass over the merged mesh
    (one ``np.unique`` of the sorted triangles, no per-face loop):

    1. collapsed triangles, and every copy of a triangle listed more than once (both
       sides of a fin, not one kept as :func:`_clean` keeps it);
    2. only if that does not close the mesh: also the zero-area triangles
       (< :data:`ZERO_AREA_M2`; a fin flat enough is one, not listed twice).

    Accepted only if every edge is then used by exactly two triangles, the removed
    triangles hold at most :data:`MAX_FIN_AREA_M2` together and each spans at most
    :data:`MAX_FIN_SIZE_M`, and the enclosed volume changes by at most
    :data:`MAX_FIN_VOLUME_CHANGE` (relative). The report's ``facts["fin_repair"]`` says
    what was removed.

    Args:
        raw: the unprocessed trimesh (metres).
        error: the non-manifold error to raise, with the reason appended, if not accepted.

    Raises:
        InvalidMeshError: ``error``'s problem and why removing fins does not repair it.
    """
    import trimesh

    report = RepairReport()
    mesh = raw.copy()
    _merge_vertices(mesh, merge_digits, report)
    vertices, faces = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)
    area_m2 = _face_areas_m2(mesh)
    collapsed, duplicate, zero = _fin_candidates(faces, area_m2)

    def refuse(why: str) -> InvalidMeshError:
        return InvalidMeshError(source, f"{error.problem}; removing fins does not repair it: {why}")

    removed = _closing_removal(faces, collapsed, duplicate, zero)
    if removed is None:
        raise refuse(
            f"without its {int(collapsed.sum())} collapsed, {int(duplicate.sum())} duplicated "
            f"and {int(zero.sum())} zero-area triangles it is still not closed"
        )
    kept = faces[~removed]
    fins = removed & ~collapsed
    measures = _fin_measures(vertices, faces, kept, fins, area_m2)
    problem = _fin_bound_exceeded(measures, int(fins.sum()))
    if problem:
        raise refuse(problem)
    repaired = trimesh.Trimesh(vertices, kept, process=False)
    repaired.remove_unreferenced_vertices()
    report.facts["fin_repair"] = {
        "duplicate_triangles": int((removed & duplicate).sum()),
        "zero_area_triangles": int((removed & zero).sum()),
        "collapsed_triangles": int(collapsed.sum()),
        **measures,
    }
    report.add(_fin_repair_note(report.facts["fin_repair"], error.problem.split(";")[0]))
    return repaired, report


def _fin_candidates(
    faces: NDArray[np.int64], area_m2: NDArray[np.float64]
) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]]:
    """(F,) masks of the triangles a fin repair may remove: collapsed (a repeated vertex),
    duplicate (every copy of a triangle listed twice or more, not collapsed) and zero-area
    (< :data:`ZERO_AREA_M2`, neither of those), from (F, 3) faces and their (F,) areas."""
    collapsed = (
        (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    )
    _, inverse, counts = np.unique(
        np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True
    )
    duplicate = (counts[inverse.ravel()] > 1) & ~collapsed
    zero = (area_m2 < ZERO_AREA_M2) & ~collapsed & ~duplicate
    return collapsed, duplicate, zero


def _closing_removal(
    faces: NDArray[np.int64],
    collapsed: NDArray[np.bool_],
    duplicate: NDArray[np.bool_],
    zero: NDArray[np.bool_],
) -> NDArray[np.bool_] | None:
    """The (F,) mask of triangles to remove: the collapsed and duplicate ones if that leaves
    every edge used by exactly two triangles, else those and the zero-area ones if that does;
    None if neither closes the mesh."""
    for removed in (collapsed | duplicate, collapsed | duplicate | zero):
        kept = faces[~removed]
        if len(kept) and np.all(_edge_use(kept)[1] == 2):
            return removed
    return None


def _fin_measures(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    kept: NDArray[np.int64],
    fins: NDArray[np.bool_],
    area_m2: NDArray[np.float64],
) -> dict[str, float]:
    """What removing the fins changes, from (V, 3) vertices, (F, 3) faces, the (K, 3) faces
    kept, the (F,) fin mask and (F,) areas: the fins' area together, the longest side of the
    largest one's bounding box, the enclosed volume before and after, its relative change."""
    before_m3 = _signed_volume_m3(vertices, faces)
    after_m3 = _signed_volume_m3(vertices, kept)
    return {
        "removed_area_m2": float(area_m2[fins].sum()),
        "largest_removed_triangle_m": float(np.ptp(vertices[faces][fins], axis=1).max()) if fins.any() else 0.0,
        "volume_before_m3": before_m3,
        "volume_after_m3": after_m3,
        "volume_change_relative": abs(after_m3 - before_m3) / max(abs(after_m3), 1e-30),
    }


def _fin_bound_exceeded(measures: dict[str, float], n_fins: int) -> str | None:
    """Why the fin removal of ``measures`` (:func:`_fin_measures`) is refused: the first of
    :data:`MAX_FIN_AREA_M2`, :data:`MAX_FIN_SIZE_M`, :data:`MAX_FIN_VOLUME_CHANGE` it exceeds;
    None if within all three."""
    fin_area_m2, fin_size_m = measures["removed_area_m2"], measures["largest_removed_triangle_m"]
    change = measures["volume_change_relative"]
    if fin_area_m2 > MAX_FIN_AREA_M2:
        return (
            f"the {n_fins} duplicated / zero-area triangles hold {fin_area_m2:.3g} m^2 "
            f"(at most {MAX_FIN_AREA_M2:g} m^2 is removed)"
        )
    if fin_size_m > MAX_FIN_SIZE_M:
        return (
            f"a duplicated / zero-area triangle spans {fin_size_m * 1000:.3g} mm "
            f"(at most {MAX_FIN_SIZE_M * 1000:g} mm is removed)"
        )
    if change > MAX_FIN_VOLUME_CHANGE:
        return (
            f"the enclosed volume changes by {100 * change:.3g} % "
            f"(at most {100 * MAX_FIN_VOLUME_CHANGE:g} %)"
        )
    return None


def _fin_repair_note(facts: dict, defect: str) -> str:
    """The report's line for a fin repair of ``facts`` (``facts["fin_repair"]``) on a mesh
    that had ``defect``."""
    return (
        f"removed fins: {facts['duplicate_triangles']} back-to-back duplicate and "
        f"{facts['zero_area_triangles']} zero-area triangle(s) ({facts['removed_area_m2']:.3g} m^2 "
        f"together, each within {facts['largest_removed_triangle_m'] * 1000:.3g} mm) and "
        f"{facts['collapsed_triangles']} collapsed triangle(s) (the mesh had {defect}); the rest "
        f"is closed, volume change {facts['volume_change_relative']:.2g} (relative)"
    )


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


def _split(mesh, face_label: NDArray[np.int64] | None = None) -> list:
    """Connected parts (sharing vertices) of a trimesh, as unprocessed trimeshes.

    (trimesh's own ``split`` may close small holes on the way, hiding what was repaired.)

    Args:
        face_label: (F,) :func:`_face_components` of the mesh, if already computed.
    """
    import trimesh

    faces = np.asarray(mesh.faces)
    n = len(mesh.vertices)
    if face_label is None:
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
        if len(pieces) == len(parts):
            # No two parts fused: each closed part is a body as it is (not grown).
            return _multi_part(sorted(parts, key=lambda p: -abs(p.volume)), report, source)
        return _multi_part([_trimesh_of(p) for p in pieces], report, source)
    report.add(f"fused {len(parts)} closed parts into {len(pieces)}")
    if len(pieces) > 1:
        report.add(f"kept the largest part, dropped {len(pieces) - 1} ({100 * share:.2f} % volume)")
    mesh = largest.to_mesh()
    return trimesh.Trimesh(
        np.asarray(mesh.vert_properties, float)[:, :3], np.asarray(mesh.tri_verts, np.int64)
    )


def _trimesh_of(solid):
    """A manifold3d solid as a trimesh (unprocessed)."""
    import trimesh

    out = solid.to_mesh()
    return trimesh.Trimesh(
        np.asarray(out.vert_properties, float)[:, :3],
        np.asarray(out.tri_verts, np.int64),
        process=False,
    )


def _multi_part(bodies: list, report: RepairReport, source: str):
    """Several disconnected closed bodies, none dominant, as one object (one trimesh).

    The bodies (closed trimeshes, largest first) are kept together,
    each checked closed and of at least :data:`MIN_VOLUME_M3`; the report's facts say
    ``multi_part`` and each body's volume share (``bodies``), and the decomposition then
    cuts body by body (:func:`cotograsp_gym.objects.cache.build_from_file`).

    Raises:
        InvalidMeshError: a body that is not closed or has no volume, naming it.
    """
    import trimesh

    volumes = [abs(float(b.volume)) for b in bodies]
    total_m3 = sum(volumes)
    shares = []
    for number, (mesh, volume) in enumerate(zip(bodies, volumes), start=1):
        if not (mesh.is_watertight and mesh.is_winding_consistent) or volume < MIN_VOLUME_M3:
            raise InvalidMeshError(
                source,
                f"{len(bodies)} disconnected parts, none holding over "
                f"{100 * (1 - MAX_DROPPED_VOLUME_SHARE):g} % of the volume, and part {number} "
                f"is not a valid closed body ({volume * 1e6:.4g} cm^3"
                f"{'' if mesh.is_watertight else ', open'}); not loaded as a multi-part object",
            )
        shares.append(volume / total_m3)
    report.add(
        f"multi-part object: {len(bodies)} disconnected closed bodies kept together (volume "
        f"shares {', '.join(f'{100 * s:.1f} %' for s in shares)}; the largest holds under "
        f"{100 * (1 - MAX_DROPPED_VOLUME_SHARE):g} %, so none is dropped)"
    )
    report.facts["multi_part"] = True
    report.facts["bodies"] = [{"volume_m3": v, "volume_share": s} for v, s in zip(volumes, shares)]
    offsets = np.cumsum([0] + [len(b.vertices) for b in bodies[:-1]])
    return trimesh.Trimesh(
        np.concatenate([np.asarray(b.vertices, float) for b in bodies]),
        np.concatenate([np.asarray(b.faces, np.int64) + o for b, o in zip(bodies, offsets)]),
        process=False,
    )
