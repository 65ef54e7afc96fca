"""Objects: what the environment needs of an object, and where objects come from.

This subpackage owns the object types (:mod:`.spec`: :class:`ObjectSpec`, its collision and
mesh pieces, :class:`ObjectSet`), the set registry and loaders (:mod:`.sets`: primitives, the
generated ``default`` set, mesh folders, pybullet shapes; :func:`get_object` by id), mesh
folder scans (:mod:`.folders`), the ahead-of-time build step (:mod:`.build`), MjSpec body
assembly (:mod:`.bodies`), the shape generators (:mod:`.generators`), mesh reading, repair and
decomposition (:mod:`.meshes`), signed-distance grids (:mod:`.sdf`),
the content-addressed cache (:mod:`.cache`) and the figures of the
``python -m cotograsp_gym objects`` command (:mod:`.figures`). Object data (the TOML set
files) lives in the separate top-level ``objects`` data package. Public names are
re-exported lazily, so importing the subpackage loads none of its modules.
"""

from __future__ import annotations

from cotograsp_gym._lazy import lazy_exports

_EXPORTS = {
    "SURFACE_POOL_POINTS": "cotograsp_gym.objects.spec",
    "OBJECT_RGBA": "cotograsp_gym.objects.spec",
    "CollisionPiece": "cotograsp_gym.objects.spec",
    "ObjectSpec": "cotograsp_gym.objects.spec",
    "MeshPiece": "cotograsp_gym.objects.spec",
    "MeshObjectSpec": "cotograsp_gym.objects.spec",
    "SkippedObject": "cotograsp_gym.objects.spec",
    "ObjectSet": "cotograsp_gym.objects.spec",
    "open_object_set": "cotograsp_gym.objects.sets",
    "load_object_set": "cotograsp_gym.objects.sets",
    "get_object": "cotograsp_gym.objects.sets",
    "resolve_objects": "cotograsp_gym.objects.sets",
    "GENERATED_SET_FILES": "cotograsp_gym.objects.sources",
    "available_object_sets": "cotograsp_gym.objects.sources",
    "OTHER_MESH_SUFFIXES": "cotograsp_gym.objects.folders",
    "FolderScan": "cotograsp_gym.objects.folders",
    "scan_folder": "cotograsp_gym.objects.folders",
    "folder_meshes": "cotograsp_gym.objects.folders",
    "BuildRecord": "cotograsp_gym.objects.build",
    "build_object_set": "cotograsp_gym.objects.build",
    "add_object_body": "cotograsp_gym.objects.bodies",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
