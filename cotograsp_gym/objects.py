"""Objects: the narrow interface the environment needs, and the registry of object sets.

An :class:`ObjectSpec` is what scoring and observation need of an object and nothing more:
its convex collision pieces, a pool of surface points with outward normals, its extent,
and a signed-distance query. Objects are named by id ``"<set>/<name>"``
(``"primitives/can"``, ``"default/mug_01"``, ``"folder:scans/025_mug"``), never by path.
Object frames are centred: the object sits at the world origin with identity orientation
at the start of every grasp, so object frame = world frame at t = 0.

Sets (:func:`available_object_sets`, :func:`open_object_set`):

- ``primitives``: analytic MuJoCo primitives (``objects/primitives.toml``); exact SDFs, no
  cache. Pieces are :class:`CollisionPiece`.
- ``default`` (and its subset ``default-quick``, 8 objects for smoke runs): the generated
  household set of ``objects/default.toml`` (:mod:`cotograsp_gym.object_generators`).
- a folder of ``.obj`` / ``.stl`` / ``.ply`` meshes, given by path (optionally nested one
  level, as YCB-style ``NAME/textured.obj`` layouts): set ``folder:<folder name>``, ids
  ``folder:<folder name>/<mesh name>``. Units, repair and bad-mesh rules are those of
  :mod:`cotograsp_gym.mesh_processing`; a bad mesh is skipped with its reason
  (:attr:`ObjectSet.skipped`), never stopping the others, and so are files of other mesh
  formats, dangling links and names that collide beyond repair (:func:`scan_folder`);
  other files are listed in :attr:`ObjectSet.ignored`. A path that is not a folder is
  an ``AssetNotFoundError`` saying so.
- ``pybullet``: a curated list of ``pybullet_data/random_urdfs`` shapes
  (``objects/pybullet.toml``), only if the optional ``pybullet`` package is installed.

Mesh objects (:class:`MeshObjectSpec`, pieces :class:`MeshPiece`) are processed once and
cached by content (:mod:`cotograsp_gym.object_cache`): the first use of an object builds
its entry (seconds), later uses read it. ``python -m cotograsp_gym objects build-cache SET``
builds a whole set ahead of time (``--workers N`` processes, a tqdm bar; in code
:func:`build_object_set`, or :func:`open_object_set` with ``workers``) and draws its
contact sheet; ``list`` and ``show`` print what is there
(:mod:`cotograsp_gym.object_figures`).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cache, cached_property
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym._toml import load_toml
from cotograsp_gym.errors import AssetNotFoundError, CoToGraspError, UnknownObjectError
from cotograsp_gym.geometry import (
    SAMPLED_GEOM_TYPES,
    primitive_signed_distance_m,
    primitive_surface_area_m2,
    quat_to_matrix,
    sample_primitive_surface,
)
from cotograsp_gym.paths import cache_root, package_dir

logger = logging.getLogger(__name__)

SURFACE_POOL_POINTS = 8192  # pool the 2048 observed points are drawn from (issue 4: 2048 served)
OBJECT_RGBA = (0.85, 0.55, 0.2, 1.0)


@dataclass(frozen=True)
class CollisionPiece:
    """One convex collision piece of an object, in the object frame.

    Attributes:
        geom_type: MuJoCo geom type name ("box", "sphere", "cylinder", "capsule").
        size_m: MuJoCo geom size (half-sizes for boxes; radius[, half-length]).
        pos_m: (3,) piece centre.
        quat: (4,) piece orientation (w, x, y, z).
    """

    geom_type: str
    size_m: tuple[float, ...]
    pos_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @property
    def mj_type(self) -> int:
        return SAMPLED_GEOM_TYPES[self.geom_type]

    @property
    def mj_size(self) -> NDArray[np.float64]:
        size = np.zeros(3)
        size[: len(self.size_m)] = self.size_m
        return size

    def volume_m3(self) -> float:
        s = self.size_m
        if self.geom_type == "box":
            return 8.0 * s[0] * s[1] * s[2]
        if self.geom_type == "sphere":
            return 4.0 / 3.0 * math.pi * s[0] ** 3
        if self.geom_type == "cylinder":
            return math.pi * s[0] ** 2 * 2.0 * s[1]
        if self.geom_type == "capsule":
            return math.pi * s[0] ** 2 * (2.0 * s[1] + 4.0 / 3.0 * s[0])
        raise CoToGraspError(f"no volume for piece type {self.geom_type!r}")

    def half_extent_m(self) -> NDArray[np.float64]:
        """(3,) half-size of the piece's axis-aligned box in the object frame."""
        s = self.size_m
        if self.geom_type == "box":
            local = np.array(s[:3])
        elif self.geom_type == "sphere":
            local = np.full(3, s[0])
        elif self.geom_type == "cylinder":
            local = np.array([s[0], s[0], s[1]])
        else:  # capsule
            local = np.array([s[0], s[0], s[1] + s[0]])
        return np.abs(quat_to_matrix(np.array(self.quat))) @ local

    def signed_distance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) exact signed distance of object-frame points (negative inside)."""
        local = np.asarray(points_m, dtype=np.float64)
        if any(self.pos_m):
            local = local - np.array(self.pos_m)
        if tuple(self.quat) != (1.0, 0.0, 0.0, 0.0):  # most pieces are axis-aligned: skip the product
            local = local @ quat_to_matrix(np.array(self.quat))
        return primitive_signed_distance_m(self.mj_type, self.mj_size, local)


@dataclass(frozen=True, eq=False)
class ObjectSpec:
    """An object as the environment sees it.

    Attributes:
        id: "<set>/<name>".
        description: what it is.
        pieces: convex collision pieces (object frame).
    """

    id: str
    description: str
    pieces: tuple[CollisionPiece, ...]

    @cached_property
    def half_extent_m(self) -> NDArray[np.float64]:
        """(3,) half-size of the object's axis-aligned bounding box (centred objects)."""
        corners = [np.abs(np.array(p.pos_m)) + p.half_extent_m() for p in self.pieces]
        return np.max(corners, axis=0)

    @property
    def bounding_radius_m(self) -> float:
        """Radius of the sphere around the origin that holds the object (<= |half extent|)."""
        return float(np.linalg.norm(self.half_extent_m))

    @cached_property
    def volume_m3(self) -> float:
        return float(sum(p.volume_m3() for p in self.pieces))

    @cached_property
    def convexity(self) -> float:
        """V / V_hull: 1 for one convex piece; for several, estimated from the surface pool."""
        if len(self.pieces) == 1:
            return 1.0
        from scipy.spatial import ConvexHull

        return min(1.0, self.volume_m3 / float(ConvexHull(self.surface_pool[0]).volume))

    def signed_distance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) signed distance of object-frame points to the object (min over pieces)."""
        points_m = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        return np.min([p.signed_distance_m(points_m) for p in self.pieces], axis=0)

    def surface_normals_at(
        self, points_m: NDArray[np.float64], step_m: float = 1e-5
    ) -> NDArray[np.float64]:
        """(N, 3) outward unit normals: normalised central-difference SDF gradient."""
        points_m = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        gradient = np.empty_like(points_m)
        for axis in range(3):
            offset = np.zeros(3)
            offset[axis] = step_m
            gradient[:, axis] = self.signed_distance_m(points_m + offset) - self.signed_distance_m(
                points_m - offset
            )
        norm = np.linalg.norm(gradient, axis=1, keepdims=True)
        return gradient / np.where(norm > 0.0, norm, 1.0)

    @cached_property
    def surface_pool(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points (P, 3) uniform by area on the outer surface and their outward unit normals.

        Deterministic: seeded by the object id. Points of a piece that lie inside another
        piece are not on the outer surface and are dropped.
        """
        rng = np.random.default_rng(zlib.crc32(self.id.encode()))
        areas = np.array([primitive_surface_area_m2(p.mj_type, p.mj_size) for p in self.pieces])
        counts = np.maximum(1, np.round(2 * SURFACE_POOL_POINTS * areas / areas.sum())).astype(int)
        points, normals = [], []
        for i, (piece, n) in enumerate(zip(self.pieces, counts)):
            local_points, local_normals = sample_primitive_surface(
                piece.mj_type, piece.mj_size, n, rng
            )
            rotation = quat_to_matrix(np.array(piece.quat))
            p = local_points @ rotation.T + np.array(piece.pos_m)
            keep = np.ones(len(p), dtype=bool)
            for j, other in enumerate(self.pieces):
                if j != i:
                    keep &= other.signed_distance_m(p) > -1e-9
            points.append(p[keep])
            normals.append((local_normals @ rotation.T)[keep])
        all_points, all_normals = np.concatenate(points), np.concatenate(normals)
        chosen = rng.choice(
            len(all_points), size=min(SURFACE_POOL_POINTS, len(all_points)), replace=False
        )
        return all_points[chosen], all_normals[chosen]


@dataclass(frozen=True, eq=False)
class MeshPiece:
    """One convex collision piece given by its hull vertices (object frame).

    MuJoCo collides a mesh geom as the convex hull of its vertices, so the vertices are
    all it needs.

    Attributes:
        vertices_m: (n, 3) hull vertices.
    """

    vertices_m: NDArray[np.float64]
    geom_type: str = "mesh"
    pos_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @property
    def mj_type(self) -> int:
        return int(mujoco.mjtGeom.mjGEOM_MESH)

    @cached_property
    def _hull(self):
        from scipy.spatial import ConvexHull

        return ConvexHull(self.vertices_m)

    def volume_m3(self) -> float:
        return float(self._hull.volume)

    def half_extent_m(self) -> NDArray[np.float64]:
        """(3,) half-size of the axis-aligned box about the origin that holds the piece."""
        return np.abs(self.vertices_m).max(axis=0)

    def signed_distance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) largest face-plane distance: exact inside and in front of a face, a lower
        bound near edges and corners outside (use the object's SDF for exact values)."""
        equations = self._hull.equations  # (F, 4): unit normal, offset
        points = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        return np.max(points @ equations[:, :3].T + equations[:, 3], axis=1)


@dataclass(frozen=True, eq=False)
class MeshObjectSpec(ObjectSpec):
    """A processed mesh object read from the object cache.

    The collision pieces and the scalar results are read at once; the surface pool, the
    signed-distance grid and the mesh are read on first use.

    Attributes:
        meta: the cache entry's metadata (source, repair notes, volume, convexity, mass
            properties, SDF accuracy; see :mod:`cotograsp_gym.object_cache`).
    """

    meta: Mapping[str, Any] = field(default_factory=dict)
    entry: Any = field(default=None, repr=False)

    @cached_property
    def half_extent_m(self) -> NDArray[np.float64]:
        """(3,) half-size of the bounding box (objects are centred at its centre)."""
        return np.array(self.meta["half_extent_m"], dtype=np.float64)

    @property
    def bounding_radius_m(self) -> float:
        """Largest distance of the surface from the object's origin."""
        return float(self.meta["bounding_radius_m"])

    @cached_property
    def volume_m3(self) -> float:
        return float(self.meta["volume_m3"])

    @cached_property
    def convexity(self) -> float:
        """V / V_hull of the watertight mesh."""
        return float(self.meta["convexity"])

    @cached_property
    def com_m(self) -> NDArray[np.float64]:
        """(3,) centre of mass (uniform density)."""
        return np.array(self.meta["com_m"], dtype=np.float64)

    @cached_property
    def inertia_per_kg_m2(self) -> NDArray[np.float64]:
        """(3, 3) inertia about the centre of mass of the object at 1 kg."""
        return np.array(self.meta["inertia_per_kg_m2"], dtype=np.float64)

    @cached_property
    def sdf(self):
        """The :class:`cotograsp_gym.sdf_grid.SDFGrid` of the object."""
        return self.entry.sdf()

    @cached_property
    def mesh(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The watertight mesh: vertices (V, 3), outward-wound faces (F, 3)."""
        return self.entry.mesh()

    def signed_distance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) signed distance (negative inside) by trilinear lookup in the SDF grid."""
        return self.sdf.signed_distance_m(points_m)

    def surface_normals_at(
        self, points_m: NDArray[np.float64], step_m: float = 1e-5
    ) -> NDArray[np.float64]:
        """(N, 3) outward unit normals: the normalised gradient of the SDF grid."""
        return self.sdf.normals(points_m)

    @cached_property
    def surface_pool(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points (P, 3) uniform by area on the watertight mesh and their outward normals."""
        return self.entry.surface_pool()


# ---------------------------------------------------------------------------- sets


@dataclass(frozen=True)
class SkippedObject:
    """An object of a set that could not be used, and why (for the benchmark's records).

    Attributes:
        id: the object's id.
        file: the mesh file, relative to its set's folder ("" for generated objects).
        reason: what is wrong with it.
    """

    id: str
    file: str
    reason: str


@dataclass(frozen=True, eq=False)
class ObjectSet:
    """The usable objects of a set and the skipped ones.

    Attributes:
        name: set name ("default", "folder:scans", ...).
        objects: the objects, in the set's order.
        skipped: objects that failed validation, and files of a folder meant as meshes
            that are not loaded (another format, a dangling link, a colliding name), with
            reasons.
        ignored: folder sets: ``(file, reason)`` of the other files (textures, notes).
    """

    name: str
    objects: tuple[ObjectSpec, ...]
    skipped: tuple[SkippedObject, ...] = ()
    ignored: tuple[tuple[str, str], ...] = ()


def _primitive_set(set_name: str) -> dict[str, ObjectSpec]:
    data = load_toml(package_dir("objects") / f"{set_name}.toml")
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
GENERATED_SET_FILES = {"default": "default.toml"}  # generated sets: name -> objects/ file


@cache
def _generated_catalogue(set_name: str) -> dict[str, Any]:
    """``{"set": ..., "entries": {name: entry}, "subsets": {subset: [names]}}`` of a TOML."""
    path = package_dir("objects") / GENERATED_SET_FILES[set_name]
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
_OBJECT_MEMO: dict[tuple[str, str, str], ObjectSpec] = {}  # (id, cache root, key) -> spec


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
    from cotograsp_gym import object_cache

    entry = object_cache.open_entry(folder.parent.parent, folder.name)
    if entry is None:
        raise CoToGraspError(
            f"object {object_id!r}: the cache entry just written to {folder} cannot be read "
            "back (a full disk or a cache folder shared with another version?)"
        )
    return entry


def _generated_key(set_name: str, name: str) -> str:
    from cotograsp_gym import object_cache

    entry = _generated_catalogue(set_name)["entries"][name]
    kind, params, seed = entry["kind"], entry.get("params", {}), int(entry.get("seed", 0))
    return object_cache.cache_key(
        object_cache.generated_source(kind, params, seed), {"pool_points": SURFACE_POOL_POINTS}
    )


def _generated_object(set_name: str, name: str, root: Path, build: bool) -> MeshObjectSpec:
    from cotograsp_gym import object_cache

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


# ------------------------------------------------------------------ folder sets


# Formats that are 3D meshes but are not read (a file of one of these is listed as skipped).
OTHER_MESH_SUFFIXES = (
    ".off", ".glb", ".gltf", ".fbx", ".dae", ".3ds", ".3mf", ".blend", ".wrl", ".x3d",
    ".vtk", ".step", ".stp", ".iges", ".igs", ".usd", ".usda", ".usdc", ".usdz", ".xyz",
)  # fmt: skip


@dataclass(frozen=True)
class FolderScan:
    """What a mesh folder holds (:func:`scan_folder`).

    Attributes:
        meshes: object name -> mesh file, sorted by name.
        skipped: ``(name, file relative to the folder, reason)`` for every file that is
            meant as a mesh but is not loaded: another 3D format, a dangling symbolic
            link, a name that collides beyond repair.
        ignored: ``(file, reason)`` for the other, non-hidden files (textures, materials,
            notes): listed, never counted as skipped objects.
    """

    meshes: dict[str, Path]
    skipped: tuple[tuple[str, str, str], ...] = ()
    ignored: tuple[tuple[str, str], ...] = ()


def scan_folder(folder: str | os.PathLike[str]) -> FolderScan:
    """The mesh files of a folder set, and every other file with why it is not loaded.

    Files directly in the folder are named by their stem. A sub-folder (searched two
    levels deep, as ``NAME/textured.obj`` or ``NAME/google_16k/textured.obj``) holding
    one mesh names it by the sub-folder; holding several, by ``<sub-folder>-<stem>``.
    Where two files would get one name (``cup.obj`` and ``cup.stl``), each of them is
    named by its path inside the folder instead, extension kept, with ``/`` as ``-``
    (``cup.obj``, ``cup.stl``); a file whose name still collides is skipped with a
    reason. Hidden files and folders are ignored. Order: sorted by name.

    Raises:
        AssetNotFoundError: the folder does not exist (or is not a folder).
    """
    from cotograsp_gym.mesh_processing import MESH_SUFFIXES

    folder = Path(folder)
    if not folder.is_dir():
        what = "is a file, not a folder" if folder.exists() else "does not exist"
        raise AssetNotFoundError(f"object folder {str(folder)!r} {what}")
    skipped: list[tuple[str, str, str]] = []
    ignored: list[tuple[str, str]] = []
    candidates: list[tuple[str, Path]] = []  # (preferred name, path)

    def relative(path: Path) -> str:
        return path.relative_to(folder).as_posix()

    def hidden(path: Path) -> bool:
        return any(part.startswith(".") for part in path.relative_to(folder).parts)

    def sort_out(paths: list[Path]) -> list[Path]:
        """The readable meshes of ``paths``; the rest go to skipped / ignored."""
        meshes = []
        for path in paths:
            suffix = path.suffix.lower()
            if path.is_symlink() and not path.exists():
                target = os.readlink(path)
                skipped.append(
                    (
                        path.stem,
                        relative(path),
                        f"dangling symbolic link (to {target!r}, which does not exist)",
                    )
                )
            elif not path.is_file():
                continue
            elif suffix in MESH_SUFFIXES:
                meshes.append(path)
            elif suffix in OTHER_MESH_SUFFIXES:
                skipped.append(
                    (
                        path.stem,
                        relative(path),
                        (
                            f"mesh format {suffix!r} is not read; formats read: "
                            f"{', '.join(MESH_SUFFIXES)} (convert it, e.g. with trimesh)"
                        ),
                    )
                )
            else:
                ignored.append((relative(path), f"not a mesh file ({suffix or 'no extension'})"))
        return meshes

    for path in sorted(folder.iterdir()):
        if path.name.startswith("."):
            continue
        if path.is_dir():
            inside = sort_out(
                sorted(p for p in (*path.glob("*"), *path.glob("*/*")) if not hidden(p))
            )
            if len(inside) == 1:
                candidates.append((path.name, inside[0]))
            else:
                candidates.extend((f"{path.name}-{mesh.stem}", mesh) for mesh in inside)
        else:
            candidates.extend((p.stem, p) for p in sort_out([path]))

    preferred: dict[str, list[Path]] = {}
    for name, path in candidates:
        preferred.setdefault(name, []).append(path)
    found: dict[str, Path] = {}
    for name, paths in preferred.items():
        if len(paths) == 1 and name not in found:
            found[name] = paths[0]
    for name, paths in preferred.items():
        if len(paths) == 1 and found.get(name) == paths[0]:
            continue
        for path in paths:  # colliding: each is named by its path inside the folder
            unique = relative(path).replace("/", "-")
            if unique in found or unique in preferred:
                other = found.get(unique) or preferred[unique][0]
                skipped.append(
                    (
                        unique,
                        relative(path),
                        f"its name {unique!r} is already taken by {relative(other)!r}; rename the file",
                    )
                )
            else:
                found[unique] = path
    return FolderScan(dict(sorted(found.items())), tuple(skipped), tuple(ignored))


def folder_meshes(folder: str | os.PathLike[str]) -> dict[str, Path]:
    """Mesh files of a folder set: name -> path (the naming rule of :func:`scan_folder`).

    Raises:
        AssetNotFoundError: the folder does not exist.
    """
    return scan_folder(folder).meshes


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
    from cotograsp_gym import object_cache
    from cotograsp_gym.mesh_processing import InvalidMeshError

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
    from cotograsp_gym import object_cache

    key = _mesh_key(path, units, decomposition, max_pieces, source_name)
    memo = _OBJECT_MEMO.get((object_id, str(root), key))
    if memo is not None:
        return memo  # type: ignore[return-value]
    cached = object_cache.open_entry(root, key)
    if cached is None:
        if not build:
            raise _miss(object_id, object_id.rpartition("/")[0])
        logger.info("processing %s (%s) into the object cache %s", object_id, path.name, root)
        processed = object_cache.build_from_file(
            key, path, units, decomposition, max_pieces, source_name=source_name
        )
        cached = _reopen(object_id, object_cache.save(processed, root))
    spec = _spec_from_entry(object_id, description or f"mesh {source_name or path.name}", cached)
    _OBJECT_MEMO[(object_id, str(root), key)] = spec
    return spec


def _open_folder_set(
    folder: Path, root: Path, build: bool, units: str, decomposition: str, names=None
) -> ObjectSet:
    from cotograsp_gym.mesh_processing import InvalidMeshError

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
            logger.warning("skipping %s: %s", object_id, error)
            skipped.append(SkippedObject(object_id, relative, error.problem))
        except AssetNotFoundError:  # build=False and not cached
            skipped.append(SkippedObject(object_id, relative, "not in the object cache"))
    for name, relative, reason in scan.skipped:
        if names is None or name in names:
            logger.warning("skipping %s/%s (%s): %s", set_name, name, relative, reason)
            skipped.append(SkippedObject(f"{set_name}/{name}", relative, reason))
    return ObjectSet(set_name, tuple(objects), tuple(skipped), scan.ignored)


# ------------------------------------------------------------------ pybullet (optional)


def _pybullet_set(root: Path, build: bool, names=None) -> ObjectSet:
    """The curated ``pybullet_data/random_urdfs`` shapes of ``objects/pybullet.toml``."""
    from cotograsp_gym.mesh_processing import InvalidMeshError

    try:
        data_dir = package_dir("pybullet_data")
    except AssetNotFoundError as error:
        raise AssetNotFoundError(
            "object set 'pybullet' needs the optional pybullet package: "
            "pip install 'cotograsp-gym[pybullet]'"
        ) from error
    listing = load_toml(package_dir("objects") / "pybullet.toml")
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

    from cotograsp_gym.mesh_processing import InvalidMeshError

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


# ------------------------------------------------------------------ the public registry


def _is_path(name: str | os.PathLike[str]) -> bool:
    """A folder argument: a path object, an absolute / explicit relative / home path, or an
    existing directory (ids like "default/mug_01" are not paths)."""
    if isinstance(name, os.PathLike):
        return True
    return name.startswith(("/", "./", "../", "~")) or (
        name not in available_object_sets() and Path(name).is_dir()
    )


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
            :func:`cotograsp_gym.mesh_processing.units_scale`).
        decomposition: folder sets only: "auto", "coacd", "parts" or "hull" (see
            :func:`cotograsp_gym.object_cache.build_from_file`).

    Raises:
        UnknownObjectError: unknown set name, listing the valid ones.
        AssetNotFoundError: a folder that does not exist.
    """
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
    opened = open_object_set(set_name, cache_dir=root)
    for skipped in opened.skipped:
        logger.warning("object %s skipped: %s", skipped.id, skipped.reason)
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


@cache
def _analytic_set(set_name: str) -> tuple[ObjectSpec, ...]:
    return tuple(_SETS[set_name](set_name).values())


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
    from cotograsp_gym.mesh_processing import MESH_SUFFIXES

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


@dataclass(frozen=True)
class BuildRecord:
    """One object's outcome in :func:`build_object_set`.

    Attributes:
        id: object id.
        seconds: wall time to build (or load) it.
        cached: it was already in the cache.
        error: why it was skipped ("" if it was built).
        warning: what to check although it was built (a guessed unit), else "".
    """

    id: str
    seconds: float
    cached: bool
    error: str = ""
    warning: str = ""


def build_object_set(
    set_name: str | os.PathLike[str],
    cache_dir: str | os.PathLike[str] | None = None,
    workers: int = 1,
    units: str = "auto",
    decomposition: str = "auto",
    progress: bool | None = None,
) -> list[BuildRecord]:
    """Build (or load) every object of a set into the cache; per-object times and errors.

    The function to call for parallel builds (``build-cache --workers``, the harness's
    first use of a set through :func:`open_object_set`'s ``workers``).

    Args:
        set_name: a set name or a folder of meshes.
        workers: processes building at once (each object is built by one process; the
            exact-distance queries inside use libigl's own threads). 1 builds here.
        units, decomposition: folder sets (see :func:`open_object_set`).
        progress: draw a tqdm bar on stderr (default: only when stderr is a terminal).

    Returns:
        One :class:`BuildRecord` per object in the set's order, then one per folder file
        that is skipped before building (another format, a dangling link, a colliding
        name).

    Raises:
        ValueError: ``workers`` is not a positive integer.
        UnknownObjectError / AssetNotFoundError: unknown set, missing folder.
    """
    import time
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, not {workers!r}")
    root = str(cache_root(cache_dir))
    if isinstance(set_name, os.PathLike) or (isinstance(set_name, str) and _is_path(set_name)):
        set_name = _register_folder(Path(set_name))
    folder = str(_FOLDERS[set_name]) if set_name in _FOLDERS else None
    if set_name in _SETS:
        return [BuildRecord(o.id, 0.0, True) for o in _analytic_set(set_name)]
    if set_name == "pybullet":
        started = time.perf_counter()
        opened = _pybullet_set(Path(root), True)
        seconds = time.perf_counter() - started
        return [
            BuildRecord(o.id, seconds / max(1, len(opened.objects)), False) for o in opened.objects
        ] + [BuildRecord(s.id, 0.0, False, s.reason) for s in opened.skipped]
    unloaded: list[BuildRecord] = []
    if folder is not None:
        scan = scan_folder(folder)
        ids = [f"{set_name}/{n}" for n in scan.meshes]
        unloaded = [BuildRecord(f"{set_name}/{n}", 0.0, False, r) for n, _f, r in scan.skipped]
    else:
        ids = list(_subset_ids(set_name))
    records: dict[str, BuildRecord] = {}
    jobs = []
    for object_id in ids:
        job = (object_id, root, folder, units, decomposition)
        meta = _cached_meta(job)
        if meta is not None:  # no process is started for what is built
            warning = meta.get("units_warning", "")
            records[object_id] = BuildRecord(object_id, 0.0, True, warning=warning)
        else:
            jobs.append(job)
    show = sys.stderr.isatty() if progress is None else progress
    bar = _progress_bar(len(jobs), f"building {set_name}", show)
    try:
        if workers == 1 or len(jobs) <= 1:
            for job in jobs:
                records[job[0]] = _build_one(job)
                bar.update(1)
        else:
            # spawn, not fork: the parent may hold torch / OpenMP threads that fork breaks.
            with ProcessPoolExecutor(
                max_workers=min(workers, len(jobs)), mp_context=get_context("spawn")
            ) as pool:
                futures = {pool.submit(_build_one, job): job[0] for job in jobs}
                for future in as_completed(futures):
                    records[futures[future]] = future.result()
                    bar.update(1)
    finally:
        bar.close()
    return [records[object_id] for object_id in ids] + unloaded


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(total: int, description: str, show: bool):
    if not show or total == 0:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=description, unit="object", file=sys.stderr)


def _subset_ids(set_name: str) -> list[str]:
    subsets = _generated_subsets()
    if set_name not in GENERATED_SET_FILES and set_name not in subsets:
        raise UnknownObjectError(set_name, available_object_sets())
    parent, subset = subsets.get(set_name, (set_name, None))
    catalogue = _generated_catalogue(parent)
    names = catalogue["subsets"][subset] if subset else list(catalogue["entries"])
    return [f"{parent}/{n}" for n in names]


def _cached_meta(job: tuple[str, str, str | None, str, str]) -> dict[str, Any] | None:
    """The metadata of a build job's entry if it is readable in the cache, else None."""
    from cotograsp_gym import object_cache
    from cotograsp_gym.mesh_processing import InvalidMeshError

    object_id, root, folder, units, decomposition = job
    set_name, _, name = object_id.rpartition("/")
    try:
        if folder is None:
            key = _generated_key(set_name, name)
        else:
            path = folder_meshes(folder)[name]
            key = _mesh_key(path, units, decomposition, 24, None)
    except InvalidMeshError:
        return None  # the build records why
    entry = object_cache.open_entry(Path(root), key)
    return None if entry is None else entry.meta


def _build_one(job: tuple[str, str, str | None, str, str]) -> BuildRecord:
    import time

    from cotograsp_gym import object_cache
    from cotograsp_gym.mesh_processing import InvalidMeshError

    object_id, root, folder, units, decomposition = job
    set_name, _, name = object_id.rpartition("/")
    started = time.perf_counter()
    try:
        if folder is None:
            key = _generated_key(set_name, name)
            cached = object_cache.open_entry(Path(root), key) is not None
            spec = _generated_object(set_name, name, Path(root), True)
        else:
            _register_folder(Path(folder))
            path = folder_meshes(folder)[name]
            relative = str(path.relative_to(folder))
            key = _mesh_key(path, units, decomposition, 24, relative)
            cached = object_cache.open_entry(Path(root), key) is not None
            spec = _mesh_object(
                object_id, path, Path(root), True, units, decomposition, source_name=relative
            )
    except InvalidMeshError as error:
        return BuildRecord(object_id, time.perf_counter() - started, False, error.problem)
    except Exception as error:  # a library failure on one object must not stop the set
        logger.exception("building %s failed", object_id)
        reason = f"build failed: {type(error).__name__}: {error}"
        return BuildRecord(object_id, time.perf_counter() - started, False, reason)
    return BuildRecord(
        object_id, time.perf_counter() - started, cached, warning=spec.meta.get("units_warning", "")
    )


def add_object_body(
    spec: mujoco.MjSpec, obj: ObjectSpec, name: str, mass_kg: float
) -> mujoco.MjsBody:
    """Add ``obj`` as a free body at the origin with one geom per piece and total ``mass_kg``.

    Primitive pieces: piece masses proportional to piece volume (uniform density).
    Mesh objects: one mesh asset and one mesh geom per convex piece (MuJoCo collides each
    as its convex hull), and the body's inertia given explicitly from the watertight mesh
    (uniform density; centre of mass ``obj.com_m``), so overlapping pieces do not count
    twice and the mass is exactly ``mass_kg``.
    """
    body = spec.worldbody.add_body(name=name)
    body.add_freejoint(name=f"{name}_free")
    if isinstance(obj, MeshObjectSpec):
        inertia = mass_kg * obj.inertia_per_kg_m2
        body.explicitinertial = True
        body.mass = mass_kg
        body.ipos = obj.com_m.tolist()
        body.fullinertia = [
            inertia[0, 0],
            inertia[1, 1],
            inertia[2, 2],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 2],
        ]
    volume = obj.volume_m3
    for i, piece in enumerate(obj.pieces):
        if isinstance(piece, MeshPiece):
            mesh_name = f"{name}_piece{i}"
            spec.add_mesh(name=mesh_name, uservert=piece.vertices_m.ravel().tolist())
            body.add_geom(
                name=f"{name}_piece{i}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh_name,
                rgba=list(OBJECT_RGBA),
            )
            continue
        body.add_geom(
            name=f"{name}_piece{i}",
            type=mujoco.mjtGeom(piece.mj_type),
            size=list(piece.mj_size),
            pos=list(piece.pos_m),
            quat=list(piece.quat),
            mass=mass_kg * piece.volume_m3() / volume,
            rgba=list(OBJECT_RGBA),
        )
    return body
