"""Objects that come already cut into convex pieces, loaded as they are (:func:`predecomposed_object`).

Grasp datasets ship each object as one OBJ whose ``o`` groups are its convex pieces
(DexGraspNet's ``coacd/decomposed.obj``, BODex's ``coacd.obj``), normalised and then scaled
uniformly per grasp set. The grasps were made against those pieces, so they are used as
the collision geometry as they are: no repair and no second decomposition. The pieces are
usually only touching, so the concatenated file is not a closed surface (edges of two
pieces coincide, pieces touch face to face) and the mesh pipeline
(:mod:`cotograsp_gym.objects.meshes`) would reject or re-cut it. Here:

- **pieces**: each ``o`` group's vertices (those its faces use), times ``scale``; each must
  be convex within :data:`CONVEX_TOLERANCE` (no vertex deeper inside the group's hull than
  that share of the group's size), else an error naming the group;
- **surface** for the point pool, the SDF and the zones: the union of the pieces, built as
  the generated objects' is (:func:`cotograsp_gym.objects.generators.union_mesh`: each piece
  grown by 20 um so that touching pieces fuse), checked closed;
- the derived artefacts and the cache entry are those of every object
  (:func:`cotograsp_gym.objects.cache.finish_object`); ``scale`` is part of the cache key.

See ``docs/objects_outside.md`` ("Pre-decomposed objects").
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import InvalidMeshError
from cotograsp_gym.objects.spec import SURFACE_POOL_POINTS, MeshObjectSpec

# A piece is convex if no vertex lies deeper inside its own hull than 1e-3 of the piece's
# longest side (0.1 mm on a 10 cm piece): CoACD writes hull vertices, off their hull only by
# the rounding of the OBJ's printed decimals (6 significant digits: ~1e-6 of the size); a
# real dent in a piece (a non-convex group) is far deeper.
CONVEX_TOLERANCE = 1e-3
SET_NAME = "predecomposed"
# File and folder names the datasets give every object alike (DexGraspNet:
# meshdata/<object code>/coacd/decomposed.obj; BODex: <object>/urdf/coacd.obj): an object is
# named by the first path component above them.
GENERIC_NAMES = frozenset({"decomposed", "coacd", "urdf", "meshes", "mesh", "model", "models"})


def object_name(path: Path) -> str:
    """The name in a pre-decomposed object's id: the file's stem, or, where the stem is a
    name every object of a dataset has (:data:`GENERIC_NAMES`), the nearest folder above
    it that is not (``meshdata/core-mug-1a2b/coacd/decomposed.obj`` -> ``core-mug-1a2b``)."""
    path = Path(path).expanduser().absolute()
    for part in (path.stem, *(parent.name for parent in path.parents)):
        if part and part.lower() not in GENERIC_NAMES:
            return part
    return path.stem


def predecomposed_object(
    path: str | os.PathLike[str],
    *,
    scale: float = 1.0,
    cache_dir: str | os.PathLike[str] | None = None,
    build: bool = True,
) -> MeshObjectSpec:
    """The object of a pre-decomposed OBJ (``o`` groups = convex pieces), scaled uniformly.

    Args:
        path: the ``.obj`` file.
        scale: uniform scale applied to the file's coordinates (the dataset's per-grasp-set
            object scale); the result must be 1-50 cm long. Part of the cache key.
        cache_dir: object cache root (default: :func:`cotograsp_gym.paths.cache_root`).
        build: build the cache entry if missing (else a miss is an ``AssetNotFoundError``).

    Returns:
        A :class:`~cotograsp_gym.objects.spec.MeshObjectSpec` with id
        ``"predecomposed/<name>@<scale>"`` (the name: :func:`object_name`), one
        :class:`MeshPiece` per ``o`` group (in file order),
        ``meta["decomposition"] == "pre-decomposed"``.

    Raises:
        TypeError / ValueError: ``scale`` is not a number / not positive and finite.
        InvalidMeshError: a missing, unreadable or non-OBJ file, no ``o`` groups, NaN
            coordinates, a bad face index, a flat or non-convex group, an absurd size.
        AssetNotFoundError: ``build=False`` and the object is not in the cache.
    """
    from cotograsp_gym.errors import AssetNotFoundError
    from cotograsp_gym.objects import cache as object_cache
    from cotograsp_gym.objects.sources import _OBJECT_MEMO, _reopen, _spec_from_entry
    from cotograsp_gym.paths import cache_root

    if isinstance(scale, bool) or not isinstance(scale, (int, float)):
        raise TypeError(f"scale must be a positive number, not {scale!r}")
    scale = float(scale)
    if not math.isfinite(scale) or scale <= 0.0:
        raise ValueError(f"scale must be a positive finite number, not {scale!r}")
    path = Path(path)
    source = path.name
    if path.suffix.lower() != ".obj":
        raise InvalidMeshError(
            source, f"a pre-decomposed object must be an .obj file, not {path.suffix!r}"
        )
    try:
        data = path.read_bytes()
    except FileNotFoundError as error:
        raise InvalidMeshError(str(path), "file not found") from error
    except OSError as error:
        raise InvalidMeshError(str(path), f"unreadable file ({error})") from error
    root = cache_root(cache_dir)
    parameters = {
        "kind": "pre-decomposed",
        "scale": scale,
        "convex_tolerance": CONVEX_TOLERANCE,
        "pool_points": SURFACE_POOL_POINTS,
    }
    key = object_cache.cache_key(data + b".obj:pre-decomposed", parameters)
    object_id = f"{SET_NAME}/{object_name(path)}@{scale:.6g}"
    memo = _OBJECT_MEMO.get((object_id, str(root), key))
    if isinstance(memo, MeshObjectSpec):
        return memo
    cached = object_cache.open_entry(root, key)
    if cached is None:
        if not build:
            raise AssetNotFoundError(
                f"object {object_id!r} is not in the object cache {root} and building was "
                "not allowed; call predecomposed_object with build=True once"
            )
        processed = build_predecomposed(key, data, source, scale)
        cached = _reopen(object_id, object_cache.save(processed, root))
    spec = _spec_from_entry(object_id, f"pre-decomposed {source} at scale {scale:g}", cached)
    _OBJECT_MEMO[(object_id, str(root), key)] = spec
    return spec


def build_predecomposed(key: str, data: bytes, source: str, scale: float):
    """The cache artefacts (:class:`~cotograsp_gym.objects.cache.ProcessedObject`) of a
    pre-decomposed OBJ's bytes at ``scale``.

    Raises:
        InvalidMeshError: as :func:`predecomposed_object`.
    """
    from cotograsp_gym.objects.cache import finish_object
    from cotograsp_gym.objects.generators import union_mesh
    from cotograsp_gym.objects.meshes import MAX_SIZE_M, MIN_SIZE_M, mass_properties
    from cotograsp_gym.objects.repair import _edge_use, _face_components

    started = time.perf_counter()
    names, groups = read_obj_groups(data, source)
    pieces = [convex_piece(points * scale, name, source) for name, points in zip(names, groups)]
    longest_m = float(np.ptp(np.concatenate(pieces), axis=0).max())
    if not MIN_SIZE_M <= longest_m <= MAX_SIZE_M:
        raise InvalidMeshError(
            source,
            f"absurd size: longest side {longest_m:.4g} m at scale {scale:g} (objects must be "
            f"{MIN_SIZE_M * 100:.0f}-{MAX_SIZE_M * 100:.0f} cm); check the scale",
        )
    vertices, faces = union_mesh(pieces)
    if len(faces) == 0 or np.any(_edge_use(faces)[1] != 2):
        raise InvalidMeshError(source, "the union of the pieces is not a closed surface")
    volume = mass_properties(vertices, faces)[0]
    if volume <= 0.0:
        raise InvalidMeshError(source, f"the union of the pieces has no volume ({volume:.3g} m^3)")
    components = len(np.unique(_face_components(faces, len(vertices))))
    meta = {
        "source": {"type": "pre-decomposed", "file": source, "scale": scale},
        "units_note": f"units: file units x scale {scale:g} (metres)",
        "units_warning": "",
        "repair_notes": [],
        "decomposition": "pre-decomposed",
        "piece_names": names,
        "union_components": components,
        "build_time_s": time.perf_counter() - started,
    }
    return finish_object(key, vertices, faces, pieces, meta)


def read_obj_groups(data: bytes, source: str) -> tuple[list[str], list[NDArray[np.float64]]]:
    """The ``o`` groups of an OBJ: names, and each group's (n, 3) vertices (those its faces
    use, file units). Texture and normal indices (``f 1/2/3``) and negative (relative)
    indices are understood; other statements (``vn``, ``vt``, ``g``, ``s``, ``usemtl``,
    comments) are ignored.

    Raises:
        InvalidMeshError: not text, no ``o`` groups, faces before the first ``o``, a
            malformed vertex or face, NaN / infinite coordinates, an index out of range,
            a group without faces.
    """
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise InvalidMeshError(source, f"not a text OBJ file ({error})") from error
    vertices: list[tuple[float, float, float]] = []
    names: list[str] = []
    group_faces: list[list[int]] = []
    orphan = 0  # the first line of a face outside any 'o' group
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if fields[0] == "v":
            try:
                vertices.append((float(fields[1]), float(fields[2]), float(fields[3])))
            except (IndexError, ValueError) as error:
                raise InvalidMeshError(
                    source, f"line {number}: malformed vertex {line!r}"
                ) from error
        elif fields[0] == "o":
            names.append(" ".join(fields[1:]) or f"piece{len(names)}")
            group_faces.append([])
        elif fields[0] == "f":
            if not names:
                orphan = orphan or number
                continue
            indices = []
            for item in fields[1:]:
                try:
                    index = int(item.split("/")[0])
                except ValueError as error:
                    raise InvalidMeshError(
                        source, f"line {number}: malformed face {line!r}"
                    ) from error
                resolved = index - 1 if index > 0 else len(vertices) + index
                if index == 0 or not 0 <= resolved < len(vertices):
                    raise InvalidMeshError(
                        source,
                        f"line {number}: face index {index} out of range "
                        f"(1..{len(vertices)} vertices so far)",
                    )
                indices.append(resolved)
            if len(indices) < 3:
                raise InvalidMeshError(source, f"line {number}: a face of {len(indices)} vertices")
            group_faces[-1].extend(indices)
    if not names:
        raise InvalidMeshError(
            source,
            "no 'o' groups: not a pre-decomposed OBJ (each convex piece is an 'o' group, as "
            "DexGraspNet's coacd/decomposed.obj); load a single mesh with the mesh pipeline",
        )
    if orphan:
        raise InvalidMeshError(
            source,
            f"line {orphan}: a face before the first 'o' group; a pre-decomposed OBJ names "
            "each convex piece with an 'o' line",
        )
    points = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(points)):
        bad = int(np.argmax(~np.all(np.isfinite(points), axis=1))) + 1
        raise InvalidMeshError(source, f"vertex {bad} has a NaN or infinite coordinate")
    groups = []
    for name, used in zip(names, group_faces):
        if not used:
            raise InvalidMeshError(source, f"'o' group {name!r} has no faces")
        groups.append(points[np.unique(used)])
    return names, groups


def convex_piece(points_m: NDArray[np.float64], name: str, source: str) -> NDArray[np.float64]:
    """The hull vertices (k, 3) of one group's points (n, 3), if the group is convex.

    Raises:
        InvalidMeshError: fewer than 4 points, a flat group, or a vertex deeper inside the
            hull than :data:`CONVEX_TOLERANCE` of the group's longest side.
    """
    from scipy.spatial import ConvexHull, QhullError

    size_m = float(np.ptp(points_m, axis=0).max()) if len(points_m) else 0.0
    if len(points_m) < 4 or size_m <= 0.0:
        raise InvalidMeshError(
            source, f"'o' group {name!r}: {len(points_m)} distinct vertices, not a solid"
        )
    try:
        hull = ConvexHull(points_m)
    except QhullError as error:
        raise InvalidMeshError(source, f"'o' group {name!r} is flat (no volume)") from error
    if hull.volume <= 1e-9 * size_m**3:
        raise InvalidMeshError(source, f"'o' group {name!r} is flat (no volume)")
    # Depth of each vertex inside the hull: the distance to the nearest hull plane.
    depth_m = np.min(-(points_m @ hull.equations[:, :3].T + hull.equations[:, 3]), axis=1)
    deepest = float(depth_m.max())
    if deepest > CONVEX_TOLERANCE * size_m:
        raise InvalidMeshError(
            source,
            f"'o' group {name!r} is not convex: a vertex lies {deepest * 1000:.3g} mm inside its "
            f"hull (tolerance {CONVEX_TOLERANCE:g} of its {size_m * 1000:.3g} mm size); the "
            "groups of a pre-decomposed OBJ must be convex pieces",
        )
    return np.asarray(points_m, float)[hull.vertices]
