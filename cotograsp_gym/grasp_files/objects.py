"""The object a grasp file names, as an :class:`~cotograsp_gym.objects.spec.ObjectSpec`.

- a registered id goes through :func:`cotograsp_gym.objects.get_object`;
- a mesh path goes through the mesh-file pipeline of the object sets (read, repair,
  decomposition, cache: :mod:`cotograsp_gym.objects.cache`) with the uniform scale given as
  the explicit units ``"scale:<factor>"``, so the scale is a processing parameter of the cache
  key: two scales of one file are two entries, never one;
- a mesh flagged ``predecomposed`` (one OBJ whose ``o`` groups are its convex pieces, as
  DexGraspNet and BODex ship objects) goes through
  :func:`cotograsp_gym.objects.predecomposed.predecomposed_object`.

Frames: a processed mesh is centred at its bounding-box centre (:mod:`cotograsp_gym.objects.cache`),
while a grasp file's poses are in the scaled mesh's own coordinates. :func:`frame_offset_m`
is that centre, to subtract from a file's palm translations (rotations are unchanged).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.grasp_files.table import ObjectRef
from cotograsp_gym.objects.spec import ObjectSpec

# The object cache's pieces budget for a mesh file: the default of _mesh_object (sources.py).
MAX_PIECES = 24


def mesh_object_id(ref: ObjectRef) -> str:
    """The id a mesh reference is scored under: ``mesh:<last 3 path parts>@<scale>``.

    The parent folders are kept because dataset meshes share file names
    (``<object>/coacd/decomposed.obj``); the scale is printed with 12 significant digits.
    """
    if ref.mesh_path is None:
        raise ValueError("mesh_object_id needs a mesh reference")
    tail = "/".join(Path(ref.mesh_path).parts[-3:])
    return f"mesh:{tail}@{ref.scale:.12g}"


def units_of_scale(scale: float) -> str:
    """The mesh pipeline's explicit units for a uniform ``scale`` (exact: ``repr`` of the float)."""
    return f"scale:{float(scale)!r}"


def resolve_object(ref: ObjectRef, cache_dir: str | os.PathLike | None = None) -> ObjectSpec:
    """The object ``ref`` names, processed (or read from the object cache).

    Args:
        ref: a registered id, or a mesh path with its uniform scale (and predecomposed flag:
            True: the file's ``o`` groups are the convex pieces; False: decompose it with
            CoACD; None: the pipeline's "auto" decides).
        cache_dir: object cache root (default: :func:`cotograsp_gym.paths.cache_root`).

    Raises:
        UnknownObjectError: an unregistered id (listing the valid ones).
        InvalidMeshError: a mesh the pipeline cannot use (naming the file and problem).
    """
    if ref.object_id is not None:
        from cotograsp_gym.objects.sets import get_object

        return get_object(ref.object_id, cache_dir=cache_dir)
    path = Path(ref.mesh_path)
    if not path.is_file():
        from cotograsp_gym.errors import AssetNotFoundError

        raise AssetNotFoundError(f"mesh file {str(path)!r} does not exist")
    if ref.predecomposed:
        from cotograsp_gym.objects.predecomposed import predecomposed_object

        return predecomposed_object(path, scale=ref.scale, cache_dir=cache_dir)
    from cotograsp_gym.objects.sources import _mesh_object
    from cotograsp_gym.paths import cache_root

    decomposition = "auto" if ref.predecomposed is None else "coacd"
    return _mesh_object(
        mesh_object_id(ref), path, cache_root(cache_dir), True, units=units_of_scale(ref.scale),
        decomposition=decomposition, max_pieces=MAX_PIECES, source_name=path.name,
        description=f"mesh {path.name} at scale {ref.scale:g}",
    )


def frame_offset_m(ref: ObjectRef, spec: ObjectSpec) -> NDArray[np.float64]:
    """(3,) where the scored object's origin lies in the coordinates ``ref``'s grasps are given
    in, metres: a file's palm translation t is ``t - offset`` in the object frame.

    A registered id's grasps are in our object frame already (zero offset); a mesh file's are in
    the scaled mesh's own coordinates, and the processed object is centred at its bounding-box
    centre ``meta["centre_offset_m"]`` (source = object + offset).
    """
    if ref.object_id is not None:
        return np.zeros(3)
    meta = getattr(spec, "meta", None) or {}
    return np.asarray(meta.get("centre_offset_m", (0.0, 0.0, 0.0)), dtype=np.float64)
