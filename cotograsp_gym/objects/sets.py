"""The registry of object sets: open a set, load it, get an object by id.

An :class:`~cotograsp_gym.objects.spec.ObjectSpec` (:mod:`cotograsp_gym.objects.spec`) is what
scoring and observation need of an object; this module says where one comes from. Objects are named by id ``"<set>/<name>"``
(``"primitives/can"``, ``"default/mug_01"``, ``"folder:scans/025_mug"``), never by path.
Object frames are centred: the object sits at the world origin with identity orientation
at the start of every grasp, so object frame = world frame at t = 0.

Sets (:func:`~cotograsp_gym.objects.sources.available_object_sets`, :func:`open_object_set`):

- ``primitives``: analytic MuJoCo primitives (``objects/primitives.toml``); exact SDFs, no
  cache. Pieces are :class:`CollisionPiece`.
- ``default`` (and its subset ``default-quick``, 8 objects for smoke runs): the generated
  household set of ``objects/default.toml`` (:mod:`cotograsp_gym.objects.generators`).
- a folder of ``.obj`` / ``.stl`` / ``.ply`` meshes, given by path (optionally nested one
  level, as YCB-style ``NAME/textured.obj`` layouts): set ``folder:<folder name>``, ids
  ``folder:<folder name>/<mesh name>``. Units, repair and bad-mesh rules are those of
  :mod:`cotograsp_gym.objects.meshes`; a bad mesh is skipped with its reason
  (:attr:`ObjectSet.skipped`), never stopping the others, and so are files of other mesh
  formats, dangling links and names that collide beyond repair
  (:func:`cotograsp_gym.objects.folders.scan_folder`);
  other files are listed in :attr:`ObjectSet.ignored`. A path that is not a folder is
  an ``AssetNotFoundError`` saying so.
- ``pybullet``: a curated list of ``pybullet_data/random_urdfs`` shapes
  (``objects/pybullet.toml``), only if the optional ``pybullet`` package is installed.

Mesh objects (:class:`MeshObjectSpec`, pieces :class:`MeshPiece`) are processed once and
cached by content (:mod:`cotograsp_gym.objects.cache`): the first use of an object builds
its entry (seconds), later uses read it. ``python -m cotograsp_gym objects build-cache SET``
builds a whole set ahead of time (``--workers N`` processes, a tqdm bar; in code
:func:`cotograsp_gym.objects.build.build_object_set`, or :func:`open_object_set` with ``workers``) and draws its
contact sheet; ``list`` and ``show`` print what is there
(:mod:`cotograsp_gym.objects.figures`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from functools import cache
from pathlib import Path
from typing import Any

from cotograsp_gym.errors import AssetNotFoundError, CoToGraspError, UnknownObjectError
from cotograsp_gym.objects.build import build_object_set
from cotograsp_gym.objects.folders import OTHER_MESH_SUFFIXES, folder_meshes
from cotograsp_gym.objects.sources import (
    _FOLDERS,
    _SETS,
    GENERATED_SET_FILES,
    _analytic_set,
    _generated_catalogue,
    _generated_object,
    _generated_subsets,
    _is_path,
    _mesh_object,
    _open_folder_set,
    _pybullet_set,
    _register_folder,
    available_object_sets,
)
from cotograsp_gym.objects.spec import ObjectSet, ObjectSpec
from cotograsp_gym.paths import cache_root

logger = logging.getLogger(__name__)


def open_object_set(
    set_name: str | os.PathLike[str],
    cache_dir: str | os.PathLike[str] | None = None,
    build: bool = True,
    units: str = "auto",
    decomposition: str = "auto",
    workers: int = 1,
    progress: bool | None = None,
) -> ObjectSet:
    """A set's usable objects and the skipped ones.

    Args:
        set_name: a set name (:func:`available_object_sets`) or a folder of meshes.
        cache_dir: object cache root (default: ``COTOGRASP_CACHE``, else the user cache).
        build: build missing cache entries (else a miss raises ``AssetNotFoundError``).
        workers: with ``build``, build the missing entries first in this many processes
            (:func:`build_object_set`, with a tqdm bar where ``progress``); 1: build each
            missing entry here, on first use.
        progress: draw the build's progress bar (default: when stderr is a terminal).
        units: folder sets only: "auto", "m", "cm" or "mm" (see
            :func:`cotograsp_gym.objects.meshes.units_scale`).
        decomposition: folder sets only: "auto", "coacd", "parts" or "hull" (see
            :func:`cotograsp_gym.objects.cache.build_from_file`).

    Raises:
        UnknownObjectError: unknown set name, listing the valid ones.
        AssetNotFoundError: a folder that does not exist.
    """
    from cotograsp_gym.objects.meshes import check_units

    check_units(units)  # once, up front: not one failure per mesh
    root = cache_root(cache_dir)
    if isinstance(set_name, str):
        _refuse_missing_folder(set_name)
    if build and workers != 1 and (set_name not in _SETS):
        build_object_set(set_name, root, workers, units, decomposition, progress=progress)
    if not isinstance(set_name, str) or _is_path(set_name):
        return _open_folder_set(Path(set_name), root, build, units, decomposition)
    if set_name in _SETS:
        return ObjectSet(set_name, load_object_set(set_name))
    if set_name in _FOLDERS:
        return _open_folder_set(_FOLDERS[set_name], root, build, units, decomposition)
    if set_name == "pybullet":
        return _pybullet_set(root, build)
    subsets = _generated_subsets()
    if set_name in GENERATED_SET_FILES or set_name in subsets:
        parent, subset = subsets.get(set_name, (set_name, None))
        catalogue = _generated_catalogue(parent)
        names = catalogue["subsets"][subset] if subset else list(catalogue["entries"])
        return ObjectSet(
            set_name, tuple(_generated_object(parent, name, root, build) for name in names)
        )
    raise UnknownObjectError(set_name, available_object_sets())


@cache
def _load_set_cached(set_name: str, root: str) -> tuple[ObjectSpec, ...]:
    opened = open_object_set(set_name, cache_dir=root)  # its sources log what they skip
    if not opened.objects:
        raise CoToGraspError(f"object set {set_name!r} has no usable object")
    return opened.objects


def load_object_set(
    set_name: str | os.PathLike[str], cache_dir: str | os.PathLike[str] | None = None
) -> tuple[ObjectSpec, ...]:
    """All usable objects of a named set or a mesh folder (bad meshes skipped and logged).

    Mesh sets build missing cache entries on first use. Cached in memory per set and
    cache root: the same objects every time.

    Raises:
        UnknownObjectError: listing the valid set names.
    """
    if isinstance(set_name, str) and set_name in _SETS:
        return _analytic_set(set_name)
    if isinstance(set_name, str):
        _refuse_missing_folder(set_name)
    if not isinstance(set_name, str) or _is_path(set_name):
        set_name = _register_folder(Path(set_name))
    if set_name not in available_object_sets():
        raise UnknownObjectError(set_name, available_object_sets())
    return _load_set_cached(set_name, str(cache_root(cache_dir)))


def register_object_folder(folder: str | os.PathLike[str]) -> str:
    """Make a mesh folder's ids (``folder:<name>/...``) known in this process without
    opening or judging its objects (a worker process's set-up: each object is then opened
    on first use, from the cache the main process filled); returns the set name.

    Raises:
        AssetNotFoundError: the folder does not exist or is a file.
    """
    return _register_folder(Path(folder).expanduser())


def _set_names_of(set_name: str) -> list[str]:
    """Object names of a set without building anything (for lookups and messages)."""
    if set_name in _SETS:
        return [o.id.rpartition("/")[2] for o in _analytic_set(set_name)]
    if set_name in GENERATED_SET_FILES:
        return list(_generated_catalogue(set_name)["entries"])
    if set_name in _FOLDERS:
        return list(folder_meshes(_FOLDERS[set_name]))
    return []


def _all_known_ids() -> list[str]:
    return [f"{s}/{n}" for s in (*_SETS, *GENERATED_SET_FILES, *_FOLDERS) for n in _set_names_of(s)]


def get_object(
    object_id: str, cache_dir: str | os.PathLike[str] | None = None, build: bool = True
) -> ObjectSpec:
    """An object by id ("primitives/can", "default/mug_01", "folder:scans/mug"); a bare
    name is looked up in ``primitives``. Builds only that object's cache entry if missing.

    Raises:
        UnknownObjectError: listing the valid ids, with a close match.
        AssetNotFoundError: ``object_id`` is a path (of a folder that does not exist, or
            of a file): "object folder ... does not exist", not a list of every id.
    """
    if not isinstance(object_id, str):
        raise TypeError(f"object id must be a string, not {type(object_id).__name__}")
    _refuse_missing_folder(object_id)
    set_name, _, name = object_id.rpartition("/")
    set_name = set_name or "primitives"
    if set_name in _SETS:
        objects = {o.id: o for o in _analytic_set(set_name)}
        key = f"{set_name}/{name}"
        if key not in objects:
            raise UnknownObjectError(object_id, objects)
        return objects[key]
    names = _set_names_of(set_name)
    if set_name == "pybullet":
        found = _pybullet_set(cache_root(cache_dir), build, names={name})
        if found.objects:
            return found.objects[0]
        raise UnknownObjectError(object_id, [s.id for s in found.skipped] or ["pybullet/000"])
    if not names:
        raise UnknownObjectError(object_id, _all_known_ids())
    if name not in names:
        raise UnknownObjectError(object_id, [f"{set_name}/{n}" for n in names])
    root = cache_root(cache_dir)
    if set_name in GENERATED_SET_FILES:
        return _generated_object(set_name, name, root, build)
    folder = _FOLDERS[set_name]
    path = folder_meshes(folder)[name]
    return _mesh_object(object_id, path, root, build, source_name=str(path.relative_to(folder)))


def _looks_like_path(text: str) -> bool:
    """Whether a string that is no set name or id of a known set is meant as a path."""
    from cotograsp_gym.objects.meshes import MESH_SUFFIXES

    set_name = text.rpartition("/")[0]
    if set_name in available_object_sets() or set_name in ("", "primitives"):
        return False
    # "defualt/mug_01" stays an unknown id (a typo); "data/scans/cup" (a set name with a
    # slash), "/data/scans", "./scans" or "scans/cup.stl" are paths.
    return (
        text.startswith(("/", "./", "../", "~"))
        or "/" in set_name
        or Path(text).suffix.lower() in (*MESH_SUFFIXES, *OTHER_MESH_SUFFIXES)
    )


def _refuse_missing_folder(text: str) -> None:
    """Raise a short, plain error if ``text`` is a path that is not a folder of meshes."""
    if text in available_object_sets() or not _looks_like_path(text):
        return
    path = Path(text).expanduser()
    if path.is_dir():
        return
    if path.is_file():
        raise AssetNotFoundError(
            f"object folder {text!r} is a file, not a folder; give the folder that holds "
            f"the mesh ({str(path.parent)!r}) and its id 'folder:{path.parent.name}/<name>'"
        )
    raise AssetNotFoundError(f"object folder {text!r} does not exist")


def resolve_objects(
    objects: str | os.PathLike[str] | ObjectSpec | Iterable[Any],
) -> tuple[ObjectSpec, ...]:
    """The env's ``objects`` argument -> objects: a set name, a mesh folder, an id, or a
    list of any of these."""
    if isinstance(objects, ObjectSpec):
        return (objects,)
    if isinstance(objects, os.PathLike):
        return load_object_set(objects)
    if isinstance(objects, str):
        if objects in available_object_sets() and "/" not in objects:
            return load_object_set(objects)
        if _is_path(objects) and Path(objects).expanduser().is_dir():
            return load_object_set(objects)
        _refuse_missing_folder(objects)
        return (get_object(objects),)
    resolved: list[ObjectSpec] = []
    for item in objects:
        resolved.extend(resolve_objects(item))
    if not resolved:
        raise ValueError("objects is empty; give a set name, an object id or a list of them")
    return tuple(resolved)
