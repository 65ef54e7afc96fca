"""Where each kind of object set gets its objects: the primitives TOML, the generated
catalogue, mesh folders and the optional pybullet shapes.

Each source turns a name into an :class:`~cotograsp_gym.objects.spec.ObjectSpec`, building
its cache entry (:mod:`cotograsp_gym.objects.cache`) where it is missing, and remembers the
opened specs in one memo. The public registry on top is :mod:`cotograsp_gym.objects.sets`;
the ahead-of-time build is :mod:`cotograsp_gym.objects.build`.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym._toml import load_toml
from cotograsp_gym.errors import AssetNotFoundError, CoToGraspError
from cotograsp_gym.geometry import (
    SAMPLED_GEOM_TYPES,
)
from cotograsp_gym.objects.folders import scan_folder
from cotograsp_gym.objects.spec import (
    SURFACE_POOL_POINTS,
    CollisionPiece,
    MeshObjectSpec,
    MeshPiece,
    ObjectSet,
    ObjectSpec,
    SkippedObject,
)
from cotograsp_gym.paths import object_sets_dir, package_dir

logger = logging.getLogger(__name__)


def _primitive_set(set_name: str) -> dict[str, ObjectSpec]:
    data = load_toml(object_sets_dir() / f"{set_name}.toml")
    objects = {}
    for entry in data["object"]:
        if entry["primitive"] not in SAMPLED_GEOM_TYPES:
            raise CoToGraspError(
                f"objects/{set_name}.toml: {entry['name']}: primitive {entry['primitive']!r} "
                f"not in {sorted(SAMPLED_GEOM_TYPES)}"
            )
        object_id = f"{set_name}/{entry['name']}"
        piece = CollisionPiece(entry["primitive"], tuple(float(v) for v in entry["size_m"]))
        objects[object_id] = ObjectSpec(object_id, entry.get("description", ""), (piece,))
    return objects


_SETS = {"primitives": _primitive_set}  # analytic sets: built in memory, no cache
GENERATED_SET_FILES = {"default": "default.toml", "training": "training.toml"}  # generated sets: name -> objects/ file


@cache
def _generated_catalogue(set_name: str) -> dict[str, Any]:
    """``{"set": ..., "entries": {name: entry}, "subsets": {subset: [names]}}`` of a TOML."""
    path = object_sets_dir() / GENERATED_SET_FILES[set_name]
    data = load_toml(path)
    entries: dict[str, Any] = {}
    for entry in data["object"]:
        name = entry["name"]
        if name in entries:
            raise CoToGraspError(f"{path}: duplicate object name {name!r}")
        entries[name] = entry
    subsets = {}
    for subset, names in data.get("subsets", {}).items():
        unknown = sorted(set(names) - set(entries))
        if unknown:
            raise CoToGraspError(f"{path}: subset {subset!r} names unknown objects {unknown}")
        subsets[subset] = list(names)
    return {"set": data.get("set", {}), "entries": entries, "subsets": subsets}


def _generated_subsets() -> dict[str, tuple[str, str]]:
    """Subset name -> (generated set, subset) for every declared subset."""
    found = {}
    for set_name in GENERATED_SET_FILES:
        for subset in _generated_catalogue(set_name)["subsets"]:
            found[subset] = (set_name, subset)
    return found


_FOLDERS: dict[str, Path] = {}  # folder set name ("folder:scans") -> folder, once opened


@dataclass(frozen=True)
class _Rejection:
    """A mesh judged unusable in this process (its reason), kept in the memo like a spec."""

    reason: str


# (id, cache root, key) -> spec, or the rejection of a mesh judged unusable: each file is
# opened and judged once per process: a harness run used to judge each rejected scan 8 times.
_OBJECT_MEMO: dict[tuple[str, str, str], ObjectSpec | _Rejection] = {}
_WARNED: set[tuple[str, str]] = set()  # (id, reason) skips already logged in this process


def _warn_skip_once(object_id: str, text: str, reason: str) -> None:
    """Log a skipped object the first time this process sees it skipped for ``reason``."""
    if (object_id, reason) not in _WARNED:
        _WARNED.add((object_id, reason))
        logger.warning("skipping %s", text)


def available_object_sets() -> tuple[str, ...]:
    """Names of the built-in sets, plus the folder sets opened in this process."""
    names = set(_SETS) | set(GENERATED_SET_FILES) | set(_generated_subsets()) | {"pybullet"}
    return tuple(sorted(names | set(_FOLDERS)))


def _spec_from_entry(object_id: str, description: str, entry) -> MeshObjectSpec:
    pieces = tuple(MeshPiece(_read_only(p)) for p in entry.pieces())
    return MeshObjectSpec(object_id, description, pieces, meta=entry.meta, entry=entry)


def _read_only(array: NDArray[Any]) -> NDArray[Any]:
    array = np.ascontiguousarray(array)
    array.flags.writeable = False
    return array


def _miss(object_id: str, set_name: str) -> AssetNotFoundError:
    return AssetNotFoundError(
        f"object {object_id!r} is not in the object cache and building was not allowed; run "
        f"`python -m cotograsp_gym objects build-cache {set_name}`"
    )


def _reopen(object_id: str, folder: Path):
    """The entry just written to ``folder``; a clear error if it cannot be read back."""
    from cotograsp_gym.objects import cache as object_cache

    entry = object_cache.open_entry(folder.parent.parent, folder.name)
    if entry is None:
        raise CoToGraspError(
            f"object {object_id!r}: the cache entry just written to {folder} cannot be read "
            "back (a full disk or a cache folder shared with another version?)"
        )
    return entry


def _generated_key(set_name: str, name: str) -> str:
    from cotograsp_gym.objects import cache as object_cache

    entry = _generated_catalogue(set_name)["entries"][name]
    kind, params, seed = entry["kind"], entry.get("params", {}), int(entry.get("seed", 0))
    return object_cache.cache_key(
        object_cache.generated_source(kind, params, seed), {"pool_points": SURFACE_POOL_POINTS}
    )


def _generated_object(set_name: str, name: str, root: Path, build: bool) -> MeshObjectSpec:
    from cotograsp_gym.objects import cache as object_cache

    object_id = f"{set_name}/{name}"
    key = _generated_key(set_name, name)
    memo = _OBJECT_MEMO.get((object_id, str(root), key))
    if memo is not None:
        return memo  # type: ignore[return-value]
    entry = _generated_catalogue(set_name)["entries"][name]
    kind, params, seed = entry["kind"], entry.get("params", {}), int(entry.get("seed", 0))
    cached = object_cache.open_entry(root, key)
    if cached is None:
        if not build:
            raise _miss(object_id, set_name)
        logger.info("building %s into the object cache %s", object_id, root)
        folder = object_cache.save(
            object_cache.build_generated(key, name, kind, params, seed), root
        )
        cached = _reopen(object_id, folder)
    spec = _spec_from_entry(object_id, entry.get("description", ""), cached)
    _OBJECT_MEMO[(object_id, str(root), key)] = spec
    return spec


def _folder_set_name(folder: Path) -> str:
    return f"folder:{folder.name}"


def _register_folder(folder: Path) -> str:
    given = folder
    folder = folder.expanduser().resolve()
    if not folder.is_dir():
        what = "is a file, not a folder of meshes" if folder.exists() else "does not exist"
        raise AssetNotFoundError(f"object folder {str(given)!r} {what}")
    name = _folder_set_name(folder)
    known = _FOLDERS.get(name)
    if known is not None and known != folder:
        # Ids are named after the folder: the latest folder of a name wins.
        logger.warning("object set %s now refers to %s (was %s)", name, folder, known)
    _FOLDERS[name] = folder
    return name


def _mesh_key(
    path: Path, units: str, decomposition: str, max_pieces: int, source_name: str | None
) -> str:
    from cotograsp_gym.objects import cache as object_cache
    from cotograsp_gym.objects.meshes import InvalidMeshError

    parameters = object_cache.mesh_file_parameters(units, decomposition, max_pieces)
    parameters["pool_points"] = SURFACE_POOL_POINTS
    try:
        source = path.read_bytes()
    except OSError as error:
        raise InvalidMeshError(source_name or path.name, f"unreadable file ({error})") from error
    return object_cache.cache_key(source + path.suffix.lower().encode(), parameters)


def _mesh_object(
    object_id: str,
    path: Path,
    root: Path,
    build: bool,
    units: str = "auto",
    decomposition: str = "auto",
    max_pieces: int = 24,
    source_name: str | None = None,
    description: str = "",
) -> MeshObjectSpec:
    from cotograsp_gym.objects import cache as object_cache
    from cotograsp_gym.objects.meshes import InvalidMeshError
    from cotograsp_gym.objects.rejections import recalled_rejection, remember_rejection

    key = _mesh_key(path, units, decomposition, max_pieces, source_name)
    memo = _OBJECT_MEMO.get((object_id, str(root), key))
    if memo is None:
        # A mesh rejected before (by any process) is reported at once, not judged again.
        reason = recalled_rejection(root, key)
        if reason is not None:
            memo = _OBJECT_MEMO[(object_id, str(root), key)] = _Rejection(reason)
    if isinstance(memo, _Rejection):
        raise InvalidMeshError(source_name or path.name, memo.reason)
    if memo is not None:
        return memo  # type: ignore[return-value]
    cached = object_cache.open_entry(root, key)
    if cached is None:
        if not build:
            raise _miss(object_id, object_id.rpartition("/")[0])
        logger.info("processing %s (%s) into the object cache %s", object_id, path.name, root)
        try:
            processed = object_cache.build_from_file(
                key, path, units, decomposition, max_pieces, source_name=source_name
            )
        except InvalidMeshError as error:
            _OBJECT_MEMO[(object_id, str(root), key)] = _Rejection(error.problem)
            remember_rejection(root, key, error.problem)
            raise
        cached = _reopen(object_id, object_cache.save(processed, root))
    spec = _spec_from_entry(object_id, description or f"mesh {source_name or path.name}", cached)
    _OBJECT_MEMO[(object_id, str(root), key)] = spec
    return spec


def _open_folder_set(
    folder: Path, root: Path, build: bool, units: str, decomposition: str, names=None
) -> ObjectSet:
    from cotograsp_gym.objects.meshes import InvalidMeshError

    set_name = _register_folder(folder)
    folder = _FOLDERS[set_name]
    scan = scan_folder(folder)
    objects, skipped = [], []
    for name, path in scan.meshes.items():
        if names is not None and name not in names:
            continue
        object_id = f"{set_name}/{name}"
        relative = path.relative_to(folder).as_posix()
        try:
            objects.append(
                _mesh_object(
                    object_id, path, root, build, units, decomposition, source_name=relative
                )
            )
        except InvalidMeshError as error:
            _warn_skip_once(object_id, f"{object_id}: {error}", error.problem)
            skipped.append(SkippedObject(object_id, relative, error.problem))
        except AssetNotFoundError:  # build=False and not cached
            skipped.append(SkippedObject(object_id, relative, "not in the object cache"))
    for name, relative, reason in scan.skipped:
        if names is None or name in names:
            object_id = f"{set_name}/{name}"
            _warn_skip_once(object_id, f"{object_id} ({relative}): {reason}", reason)
            skipped.append(SkippedObject(object_id, relative, reason))
    return ObjectSet(set_name, tuple(objects), tuple(skipped), scan.ignored)


# ------------------------------------------------------------------ pybullet (optional)


def _pybullet_set(root: Path, build: bool, names=None) -> ObjectSet:
    """The curated ``pybullet_data/random_urdfs`` shapes of ``objects/pybullet.toml``."""
    from cotograsp_gym.objects.meshes import InvalidMeshError

    try:
        data_dir = package_dir("pybullet_data")
    except AssetNotFoundError as error:
        raise AssetNotFoundError(
            "object set 'pybullet' needs the optional pybullet package: "
            "pip install 'cotograsp-gym[pybullet]'"
        ) from error
    listing = load_toml(object_sets_dir() / "pybullet.toml")
    objects, skipped = [], []
    for number in listing["random_urdfs"]["numbers"]:
        name = f"{int(number):03d}"
        if names is not None and name not in names:
            continue
        object_id = f"pybullet/{name}"
        urdf = data_dir / "random_urdfs" / name / f"{name}.urdf"
        try:
            mesh_path, scale = _urdf_mesh(urdf)
            objects.append(
                _mesh_object(
                    object_id,
                    mesh_path,
                    root,
                    build,
                    units=f"scale:{scale:g}",
                    decomposition="auto",
                    source_name=f"random_urdfs/{name}/{mesh_path.name}",
                    description=f"pybullet random_urdfs shape {name}",
                )
            )
        except InvalidMeshError as error:
            logger.warning("skipping %s: %s", object_id, error)
            skipped.append(SkippedObject(object_id, f"random_urdfs/{name}", error.problem))
    return ObjectSet("pybullet", tuple(objects), tuple(skipped))


def _urdf_mesh(urdf: Path) -> tuple[Path, float]:
    """The collision mesh file of a one-link URDF and its (uniform) scale."""
    from xml.etree import ElementTree

    from cotograsp_gym.objects.meshes import InvalidMeshError

    try:
        tree = ElementTree.parse(urdf)
    except (OSError, ElementTree.ParseError) as error:
        raise InvalidMeshError(urdf.name, f"unreadable URDF ({error})") from error
    mesh = tree.find(".//collision/geometry/mesh")
    if mesh is None:
        raise InvalidMeshError(urdf.name, "URDF has no collision mesh")
    scale = [float(v) for v in mesh.get("scale", "1 1 1").split()]
    if len(set(scale)) != 1:
        raise InvalidMeshError(urdf.name, f"non-uniform mesh scale {scale} is not supported")
    return urdf.parent / mesh.get("filename", ""), scale[0]


def _is_path(name: str | os.PathLike[str]) -> bool:
    """A folder argument: a path object, an absolute / explicit relative / home path, or an
    existing directory (ids like "default/mug_01" are not paths)."""
    if isinstance(name, os.PathLike):
        return True
    return name.startswith(("/", "./", "../", "~")) or (
        name not in available_object_sets() and Path(name).is_dir()
    )


@cache
def _analytic_set(set_name: str) -> tuple[ObjectSpec, ...]:
    return tuple(_SETS[set_name](set_name).values())
