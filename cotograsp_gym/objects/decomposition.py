"""Convex decomposition: the convex pieces MuJoCo collides a mesh object as.

Step 4 of the mesh pipeline (:mod:`cotograsp_gym.objects.meshes`): CoACD (seeded, capped at
``max_pieces``, within a :class:`CoacdBudget`; scans are decimated first) or the hull of a
nearly convex mesh (:func:`convex_decomposition`), the closed convex parts of a mesh that is
already a union of them (:func:`closed_convex_parts`), and how far the pieces are from the
exact mesh (:func:`collision_fidelity_m`). Lengths in metres.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.extras import import_optional
from cotograsp_gym.objects.meshes import (
    CONVEX_ENOUGH,
    hull_volume_m3,
    mass_properties,
    sample_surface,
)
from cotograsp_gym.objects.repair import MERGE_DIGITS, _edge_use, _face_components, _split

logger = logging.getLogger(__name__)

DEFAULT_MAX_PIECES = 24


@dataclass(frozen=True)
class CoacdBudget:
    """How much work CoACD may do on one mesh (:func:`convex_decomposition`).

    CoACD on a 16k-face scan with its defaults takes 90-150 s (docs/sources.md#scans: 1-123 s per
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
    coacd = import_optional("coacd", "convex decomposition of a non-convex mesh")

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

    from cotograsp_gym.objects.sdf import exact_signed_distance_m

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
