"""Mesh reading, units, surface sampling and mass properties; the overview of the mesh pipeline.

Turning an arbitrary mesh file into something the simulator and the scorers can trust:

1. **Read** (``.obj``, ``.stl``, ``.ply``; trimesh, imported lazily). Unreadable or empty
   files raise :class:`InvalidMeshError` naming the file.
2. **Units** (:func:`units_scale`): meshes are taken to be in metres; a mesh whose longest
   side only makes sense in millimetres (50-500 file units) is scaled by 1/1000, with a
   warning that is logged and kept in the cache metadata (``units_warning``). 10-50 file
   units is ambiguous (1-5 cm in mm, 10-50 cm in cm) and an error asking for ``units=``;
   anything else outside the object size range (1-50 cm) is an "absurd size" error.
   ``units="mm" | "cm" | "m"`` forces a unit.
3. **Repair where safe** (:func:`cotograsp_gym.objects.repair.repair_mesh`, the rule in
   its docstring): merge vertices
   closer than 1 um, drop collapsed and duplicate triangles, drop sliver parts (loose
   parts under 1 % of the area or of zero area), fill holes whose boundary is a simple
   loop that is nearly planar (any size) or warped but of <= 8 edges (a fan from the
   loop's centre), remove scans' fins (back-to-back duplicate triangles of <= 1e-8 m^2
   in all, when that closes the body; ``docs/mesh_repair.md``), fuse overlapping closed
   parts (a boolean union, manifold3d) and keep the largest part if the dropped ones are
   small (< 20 % of the volume), else keep every closed body as one multi-part object,
   fix the winding so normals point outwards. What cannot be repaired safely raises
   :class:`InvalidMeshError`: other non-manifold edges, tangled holes, warped holes of
   more than 8 edges, an invalid body, no volume. Errors describe the kept mesh, never a
   dropped sliver. A rejection is remembered in the cache
   (:mod:`cotograsp_gym.objects.rejections`).
4. **Convex decomposition** (:func:`cotograsp_gym.objects.decomposition.convex_decomposition`): MuJoCo collides a mesh geom as
   its convex hull, so a non-convex object is split into convex pieces with CoACD (seeded,
   capped at ``max_pieces``, within a ``CoacdBudget``: scans are decimated first);
   a nearly convex one (convexity >= 0.97) is its hull. ``collision_fidelity_m``
   measures how far the pieces are from the exact mesh.
5. **Surface samples** with outward normals (:func:`sample_surface`) and **mass
   properties** (:func:`mass_properties`) of the repaired mesh.

All lengths are metres once step 2 has run.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import InvalidMeshError  # raised here; defined with the other errors

logger = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".stl", ".ply")
MIN_SIZE_M = 0.01  # longest side of a graspable object: 1 cm ...
MAX_SIZE_M = 0.5  # ... to 50 cm (the default set spans 2-25 cm)
UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001}
CONVEX_ENOUGH = 0.97  # convexity above which the hull is the only collision piece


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
    if path.suffix.lower() == ".stl":
        problem = stl_problem(path.read_bytes())
        if problem is not None:
            raise InvalidMeshError(name, problem)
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


STL_HEADER_BYTES = 84  # binary STL: an 80-byte header and a uint32 triangle count
STL_TRIANGLE_BYTES = 50  # binary STL: normal, three vertices (12 float32) and a uint16


def stl_problem(data: bytes) -> str | None:
    """What is wrong with the bytes of an ``.stl`` file, or None if they are a complete
    binary STL (its size matches its triangle count) or an ASCII STL that ends with
    ``endsolid``. Read before trimesh, whose reason for a damaged file is "no triangles"
    or an import error of its text decoder.
    """
    size = len(data)
    declared = int.from_bytes(data[80:84], "little") if size >= STL_HEADER_BYTES else None
    expected = None if declared is None else STL_HEADER_BYTES + STL_TRIANGLE_BYTES * declared
    if expected is not None and size == expected:
        return None  # binary (its header may start with "solid", as some exporters write)
    if data.lstrip()[:5].lower() == b"solid":
        try:
            text = data.decode("ascii")
        except UnicodeDecodeError:
            text = None
        if text is not None:
            facets = text.count("endfacet")
            if "endsolid" not in text[-256:].lower():
                return (
                    f"ASCII STL cut short: it has no closing 'endsolid' line ({facets} complete "
                    f"facet(s) before the end)"
                )
            return None
    if expected is None:
        return f"not an STL file: {size} bytes, shorter than a binary STL header ({STL_HEADER_BYTES} bytes), and no ASCII STL text"
    if STL_HEADER_BYTES + STL_TRIANGLE_BYTES <= size < expected <= 2 * size:
        return (
            f"binary STL cut short: its header declares {declared} triangles ({expected} bytes), "
            f"the file has {size} bytes"
        )
    return (
        f"not an STL file: no ASCII STL text (no leading 'solid') and not a binary STL (its header "
        f"declares {declared} triangles, {expected} bytes; the file has {size})"
    )


UNIT_CHOICES = "'auto', 'm', 'cm', 'mm', 'scale:<factor>'"


def check_units(units: object) -> str:
    """``units`` if it is a valid mesh-units argument ("auto", "m", "cm", "mm" or
    "scale:<factor>" with a finite factor > 0).

    Raises:
        ValueError: naming the bad value and the valid ones.
    """
    if isinstance(units, str):
        if units == "auto" or units in UNIT_SCALES:
            return units
        if units.startswith("scale:"):
            try:
                factor = float(units.partition(":")[2])
            except ValueError:
                factor = float("nan")
            if np.isfinite(factor) and factor > 0:
                return units
            raise ValueError(f"units {units!r}: the factor must be a finite number > 0; valid: {UNIT_CHOICES}")
    raise ValueError(f"units {units!r} is not one of {UNIT_CHOICES}")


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
    if check_units(units) != "auto":
        scale = float(units.partition(":")[2]) if units.startswith("scale:") else UNIT_SCALES[units]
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
            # metres (docs/sources.md#mesh-units: a 10 m box was read as a 1 cm cube). Only the user knows.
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
