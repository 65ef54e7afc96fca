"""Objects: what the environment needs of an object, and where objects come from.

This subpackage owns the object types (:mod:`.spec`: :class:`ObjectSpec`, its collision and
mesh pieces, :class:`ObjectSet`), the set registry (:mod:`.sets`: :func:`get_object` by id,
:func:`open_object_set`) over the set sources (:mod:`.sources`: primitives, the generated
``default`` set, mesh folders scanned by :mod:`.folders`, pybullet shapes), the
ahead-of-time build step (:mod:`.build`), MjSpec body assembly (:mod:`.bodies`), the shape
generators (:mod:`.generators`, built from the convex pieces of :mod:`.pieces`), mesh
reading, repair and decomposition (:mod:`.meshes`, :mod:`.repair`, :mod:`.decomposition`),
remembered rejections (:mod:`.rejections`), objects that come already decomposed
(:mod:`.predecomposed`),
signed-distance grids (:mod:`.sdf`), the content-addressed cache (:mod:`.cache`) and the
figures of the ``python -m cotograsp_gym objects`` command (:mod:`.figures`). Object data (the
TOML set files) lives in the separate top-level ``objects`` data package. Public names are
re-exported lazily, so importing the subpackage loads none of its modules.
"""

from __future__ import annotations

from cotograsp_gym._lazy import lazy_exports

_MODULES = {
    "cotograsp_gym.objects.spec": (
        "SURFACE_POOL_POINTS", "OBJECT_RGBA", "CollisionPiece", "ObjectSpec", "MeshPiece",
        "MeshObjectSpec", "SkippedObject", "ObjectSet",
    ),
    "cotograsp_gym.objects.sets": (
        "open_object_set", "load_object_set", "get_object", "resolve_objects",
        "register_object_folder",
    ),
    "cotograsp_gym.objects.sources": ("GENERATED_SET_FILES", "available_object_sets"),
    "cotograsp_gym.objects.folders": (
        "OTHER_MESH_SUFFIXES", "FolderScan", "scan_folder", "folder_meshes",
    ),
    "cotograsp_gym.objects.build": ("BuildRecord", "build_object_set"),
    "cotograsp_gym.objects.bodies": ("add_object_body",),
    "cotograsp_gym.objects.predecomposed": ("predecomposed_object",),
}

__all__ = sorted(name for names in _MODULES.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, _MODULES)
