"""The processed-object cache: build an object's artefacts once, keyed by content, load fast.

An object's artefacts are what the simulator and the scorers need and what is slow to
compute: the watertight mesh, the convex collision pieces, a pool of surface points with
outward normals, the mass properties, the convexity and a signed-distance grid. They live
in ``<cache root>/objects/<key>/`` (the root from :func:`cotograsp_gym.paths.cache_root`):

- ``meta.json``: the key's inputs (source description, processing parameters, tool
  versions), the repair notes, and the scalar results (volume, convexity, extent,
  mass properties, SDF accuracy, build time);
- ``arrays.npz``: the arrays (loaded with ``allow_pickle=False``: loading never runs code).

``key`` is the first 16 hex digits of sha256 over the source bytes (a mesh file's bytes,
or a generator's kind and parameters as canonical JSON) and the processing parameters and
tool versions, so a changed mesh, parameter or library version is a different entry and a
stale one is never read. Entries are written to a temporary folder and renamed into place,
so concurrent builders (benchmark workers) never see half-written entries. An entry that
cannot be read (truncated, corrupt, half-deleted) is a miss: it is rebuilt and the bad
folder replaced, never an error.

Object frame: every object is centred at the centre of its axis-aligned bounding box
(``meta["centre_offset_m"]`` is that centre in the source's coordinates, so source
coordinates = object coordinates + offset). The centre of mass is generally elsewhere
(``com_m``); the simulator uses it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import tempfile
import time
import zipfile
import zlib
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.objects.sdf import SDFGrid

logger = logging.getLogger(__name__)

# Bump when a change to the processing alters any artefact (invalidates every entry).
# 2: sliver / warped-hole repair, CoACD budget, collision fidelity in meta.
PIPELINE_VERSION = 2
CACHE_FORMAT = 1
POOL_POINTS = 8192
_TOOLS = ("numpy", "scipy", "trimesh", "manifold3d", "libigl", "coacd")


def tool_versions() -> dict[str, str]:
    """Installed versions of the libraries whose output the artefacts depend on."""
    versions = {}
    for name in _TOOLS:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


def _canonical_json(value: Any) -> bytes:
    return json.dumps(value, sort_keys=True, separators=(",", ":")).encode()


def cache_key(source: bytes, parameters: dict[str, Any]) -> str:
    """16 hex digits of sha256(source bytes, processing parameters, tool versions)."""
    digest = hashlib.sha256()
    digest.update(hashlib.sha256(source).digest())
    digest.update(_canonical_json({"parameters": parameters, "pipeline": PIPELINE_VERSION}))
    digest.update(_canonical_json(tool_versions()))
    return digest.hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class ProcessedObject:
    """The cached artefacts of one object (object frame, metres).

    Attributes:
        key: cache key.
        meta: JSON-able description and scalar results (see the module docstring).
        mesh_vertices_m / mesh_faces: the watertight, outward-wound mesh.
        pieces: convex collision pieces, each an (n, 3) array of hull vertices.
        pool_points_m / pool_normals: (P, 3) area-uniform surface samples, outward normals.
        sdf: the signed-distance grid.
    """

    key: str
    meta: dict[str, Any]
    mesh_vertices_m: NDArray[np.float64]
    mesh_faces: NDArray[np.int64]
    pieces: tuple[NDArray[np.float64], ...]
    pool_points_m: NDArray[np.float64]
    pool_normals: NDArray[np.float64]
    sdf: SDFGrid


def finish_object(
    key: str,
    vertices_m: NDArray[np.float64],
    faces: NDArray[np.int64],
    pieces: list[NDArray[np.float64]],
    meta: dict[str, Any],
    pool_points: int = POOL_POINTS,
) -> ProcessedObject:
    """Centre a repaired mesh and its pieces, and compute every derived artefact."""
    from cotograsp_gym.objects.decomposition import collision_fidelity_m
    from cotograsp_gym.objects.meshes import hull_volume_m3, mass_properties, sample_surface
    from cotograsp_gym.objects.sdf import build_sdf_grid, sdf_error_m

    started = time.perf_counter()
    low, high = vertices_m.min(axis=0), vertices_m.max(axis=0)
    centre = (low + high) / 2.0
    vertices = vertices_m - centre
    pieces = [np.asarray(p, float) - centre for p in pieces]
    volume, com, inertia = mass_properties(vertices, faces)
    hull = hull_volume_m3(vertices)
    seed = int(hashlib.sha256(key.encode()).hexdigest()[:8], 16)
    pool, normals = sample_surface(vertices, faces, pool_points, seed)
    sdf = build_sdf_grid(vertices, faces)
    errors = sdf_error_m(sdf, vertices, faces, pool, normals, seed=seed)
    measured = time.perf_counter()
    errors.update(collision_fidelity_m(vertices, faces, pieces, seed=seed))
    meta = dict(meta)
    meta.update(
        {
            "key": key,
            "format": CACHE_FORMAT,
            "pipeline_version": PIPELINE_VERSION,
            "tools": tool_versions(),
            "centre_offset_m": centre.tolist(),
            "half_extent_m": ((high - low) / 2.0).tolist(),
            "bounding_radius_m": float(np.max(np.linalg.norm(vertices, axis=1))),
            "volume_m3": volume,
            "hull_volume_m3": hull,
            "convexity": volume / hull,
            "com_m": com.tolist(),
            "inertia_per_kg_m2": inertia.tolist(),
            "n_pieces": len(pieces),
            "pieces_volume_m3": float(sum(hull_volume_m3(p) for p in pieces)),
            "n_vertices": len(vertices),
            "n_faces": len(faces),
            "sdf_spacing_m": sdf.spacing_m,
            "sdf_shape": list(sdf.shape),
            **errors,
        }
    )
    meta["stage_time_s"] = {
        **meta.get("stage_time_s", {}),
        "sdf_grid": measured - started,
        "collision_fidelity": time.perf_counter() - measured,
    }
    meta["build_time_s"] = meta.get("build_time_s", 0.0) + time.perf_counter() - started
    return ProcessedObject(
        key=key,
        meta=meta,
        mesh_vertices_m=vertices,
        mesh_faces=np.asarray(faces, np.int64),
        pieces=tuple(pieces),
        pool_points_m=pool,
        pool_normals=normals,
        sdf=sdf,
    )


# ---------------------------------------------------------------------------- builders


def generated_source(kind: str, params: dict[str, Any], seed: int) -> bytes:
    """The bytes a generated object's key is computed from."""
    return _canonical_json({"generator": kind, "params": params, "seed": int(seed)})


def build_generated(
    key: str, name: str, kind: str, params: dict[str, Any], seed: int = 0
) -> ProcessedObject:
    """Artefacts of a built-in generated object (pieces by construction, no decomposition)."""
    from cotograsp_gym.objects.generators import generate_pieces, union_mesh
    from cotograsp_gym.objects.meshes import InvalidMeshError
    from cotograsp_gym.objects.repair import repair_mesh

    started = time.perf_counter()
    pieces = generate_pieces(name, kind, params, seed)
    vertices, faces = union_mesh(pieces)
    try:
        vertices, faces, report = repair_mesh(vertices, faces, source=name, merge_digits=None)
    except InvalidMeshError as error:  # a generator bug, not a user error
        raise RuntimeError(f"generated object {name!r} is not a valid solid: {error}") from error
    meta = {
        "source": {"type": "generated", "kind": kind, "params": params, "seed": int(seed)},
        "units_note": "units: metres (generated)",
        "repair_notes": report.notes,
        "decomposition": "by construction",
        "build_time_s": time.perf_counter() - started,
    }
    return finish_object(key, vertices, faces, pieces, meta)


def mesh_file_parameters(units: str, decomposition: str, max_pieces: int) -> dict[str, Any]:
    """Processing parameters that enter a mesh file's key (CoACD's budget included)."""
    from cotograsp_gym.objects.decomposition import CoacdBudget

    return {
        "units": units,
        "decomposition": decomposition,
        "max_pieces": int(max_pieces),
        "coacd_budget": CoacdBudget().as_dict(),
    }


def build_from_file(
    key: str,
    path: Path,
    units: str = "auto",
    decomposition: str = "auto",
    max_pieces: int = 24,
    source_name: str | None = None,
) -> ProcessedObject:
    """Artefacts of a mesh file: read, units, repair, decomposition, then the derived data.

    Args:
        decomposition: "coacd" (CoACD on the repaired mesh; its hull if nearly convex),
            "parts" (the file's closed convex parts are the pieces, as in files exported
            from a decomposition), "hull" (one convex hull), or "auto" ("parts" where the
            file is such a union, else "coacd").

    Raises:
        InvalidMeshError: naming ``source_name`` (default: the file name) and the problem.
    """
    from cotograsp_gym.objects.decomposition import (
        CoacdBudget,
        closed_convex_parts,
        convex_decomposition,
    )
    from cotograsp_gym.objects.meshes import InvalidMeshError, read_mesh_file, units_scale
    from cotograsp_gym.objects.repair import repair_mesh

    started = time.perf_counter()
    source = source_name or path.name
    raw_vertices, raw_faces = read_mesh_file(path, source)
    scale, units_note = units_scale(float(np.ptp(raw_vertices, axis=0).max()), units, source)
    units_warning = units_note if units == "auto" and scale != 1.0 else ""
    raw_vertices = raw_vertices * scale
    vertices, faces, report = repair_mesh(raw_vertices, raw_faces, source=source)
    pieces = None
    if decomposition in ("auto", "parts"):
        pieces = closed_convex_parts(raw_vertices, raw_faces, max_parts=max_pieces)
        if pieces is None and decomposition == "parts":
            raise InvalidMeshError(
                source,
                f"decomposition 'parts': not a union of 2-{max_pieces} closed convex parts",
            )
    method = "parts"
    repaired = time.perf_counter()
    if pieces is None:
        method = "coacd" if decomposition in ("auto", "parts") else decomposition
        if report.facts.get("multi_part"):
            pieces = _decompose_bodies(vertices, faces, method, max_pieces)
        else:
            pieces = convex_decomposition(vertices, faces, method=method, max_pieces=max_pieces)
    meta = {
        "source": {"type": "file", "file": source, "scale": scale},
        "units_note": units_note,
        "units_warning": units_warning,
        "repair_notes": report.notes,
        "decomposition": method if len(pieces) > 1 else "hull",
        "coacd_budget": CoacdBudget().as_dict() if method == "coacd" else None,
        "build_time_s": time.perf_counter() - started,
        "stage_time_s": {
            "read_repair": repaired - started,
            "decomposition": time.perf_counter() - repaired,
        },
    }
    meta.update(report.facts)  # only fin repairs and multi-part objects have facts
    return finish_object(key, vertices, faces, pieces, meta)


def _decompose_bodies(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], method: str, max_pieces: int
) -> list[NDArray[np.float64]]:
    """Convex pieces of a multi-part mesh, body by body (each body its own decomposition,
    ``max_pieces`` shared out so the object has at most that many, at least one per body)."""
    from cotograsp_gym.objects.decomposition import convex_decomposition
    from cotograsp_gym.objects.repair import _split

    bodies = _split(_trimesh(vertices, faces))
    cap = max(1, max_pieces // len(bodies))
    pieces: list[NDArray[np.float64]] = []
    for body in bodies:
        body_v, body_f = np.asarray(body.vertices, float), np.asarray(body.faces, np.int64)
        pieces.extend(convex_decomposition(body_v, body_f, method=method, max_pieces=cap))
    return pieces


def _trimesh(vertices: NDArray[np.float64], faces: NDArray[np.int64]):
    import trimesh

    return trimesh.Trimesh(vertices, faces, process=False)


# ---------------------------------------------------------------------------- storage


def entry_dir(root: Path, key: str) -> Path:
    """Folder of one cache entry."""
    return Path(root) / "objects" / key


def save(processed: ProcessedObject, root: Path) -> Path:
    """Write an entry atomically (temporary folder, then rename); returns its folder.

    An existing folder for the key that is not a readable entry (a truncated
    ``arrays.npz`` or ``meta.json``, a folder left by a killed writer) is moved aside and
    replaced; a readable one written meanwhile by a concurrent builder is kept (same key,
    same content).
    """
    final = entry_dir(root, processed.key)
    final.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{processed.key}-", dir=final.parent))
    try:
        sizes = np.array([len(p) for p in processed.pieces], dtype=np.int64)
        np.savez_compressed(
            staging / "arrays.npz",
            mesh_vertices_m=processed.mesh_vertices_m,
            mesh_faces=processed.mesh_faces.astype(np.int32),
            piece_vertices_m=np.concatenate(processed.pieces),
            piece_sizes=sizes,
            pool_points_m=processed.pool_points_m,
            pool_normals=processed.pool_normals,
            sdf_values_m=processed.sdf.values_m,
            sdf_origin_m=processed.sdf.origin_m,
            sdf_spacing_m=np.array(processed.sdf.spacing_m),
        )
        (staging / "meta.json").write_text(json.dumps(processed.meta, indent=1, sort_keys=True))
        for _attempt in range(5):  # each failure is a concurrent writer's step; 5 is ample
            try:
                os.replace(staging, final)
                break
            except OSError:
                if _readable(final):
                    break  # a concurrent builder finished this entry
                _move_aside(final)
        else:
            raise OSError(f"could not put the cache entry {final} in place")
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return final


def _readable(folder: Path) -> bool:
    try:
        CacheEntry(folder)
    except (ValueError, OSError, KeyError, zipfile.BadZipFile, EOFError):
        return False
    return True


def _move_aside(folder: Path) -> None:
    """Rename a bad entry folder to a hidden name and delete it (gone: nothing to do)."""
    trash = folder.parent / f".{folder.name}-bad-{os.getpid()}-{time.monotonic_ns()}"
    try:
        os.replace(folder, trash)
    except FileNotFoundError:
        return
    logger.warning("replacing the unreadable cache entry %s", folder)
    shutil.rmtree(trash, ignore_errors=True)


ARRAY_NAMES = (
    "mesh_vertices_m",
    "mesh_faces",
    "piece_vertices_m",
    "piece_sizes",
    "pool_points_m",
    "pool_normals",
    "sdf_values_m",
    "sdf_origin_m",
    "sdf_spacing_m",
)


def _npy_header(archive: zipfile.ZipFile, member: str) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) from the header of one ``.npy`` member (read only the header: no data,
    no pickle)."""
    with archive.open(member) as handle:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(handle)
        elif version == (2, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(handle)
        else:
            raise ValueError(f"arrays.npz member {member} has .npy format {version}")
    return tuple(shape), dtype


class CacheEntry:
    """A cache entry on disk, read lazily: meta and pieces at once, the rest on demand.

    Opening checks the whole entry: ``meta.json`` parses and names this key and format,
    and ``arrays.npz`` is a complete zip (every member decompressed and its CRC checked)
    holding every array with the dtype and shape that :func:`save` writes (read from the
    ``.npy`` headers; the counts of ``meta.json``), piece sizes that add up.

    Raises:
        ValueError, OSError, KeyError, zipfile.BadZipFile: an unreadable entry.
    """

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.meta: dict[str, Any] = json.loads((self.folder / "meta.json").read_text())
        if not isinstance(self.meta, dict):
            # ValueError like every other unreadable-entry case (open_entry catches them)
            raise ValueError(f"{self.folder}: meta.json is not an object")  # noqa: TRY004
        if self.meta.get("format") != CACHE_FORMAT or self.meta.get("key") != self.folder.name:
            raise ValueError(f"{self.folder}: not a cache entry of format {CACHE_FORMAT}")
        with zipfile.ZipFile(self.folder / "arrays.npz") as archive:
            missing = sorted({f"{n}.npy" for n in ARRAY_NAMES} - set(archive.namelist()))
            if missing:
                raise ValueError(f"{self.folder}: arrays.npz lacks {missing}")
            try:
                bad = archive.testzip()
            except zlib.error as error:  # bad deflate data: testzip decompresses every member
                raise ValueError(f"{self.folder}: arrays.npz has a corrupt member ({error})") from None
            if bad is not None:
                raise ValueError(f"{self.folder}: arrays.npz member {bad} is corrupt")
            headers = {name: _npy_header(archive, f"{name}.npy") for name in ARRAY_NAMES}
            self._check_headers(headers)
            with archive.open("piece_sizes.npy") as member:
                sizes = np.lib.format.read_array(member, allow_pickle=False)
        if np.any(sizes < 1) or int(sizes.sum()) != headers["piece_vertices_m"][0][0]:  # (P, 3) checked
            raise ValueError(f"{self.folder}: arrays.npz piece_sizes do not add up to piece_vertices_m")

    def _check_headers(self, headers: dict[str, tuple[tuple[int, ...], np.dtype]]) -> None:
        """Every array's dtype and shape as :func:`save` writes them, the counts as
        ``meta.json`` states them: an object array, a float16 grid or a (N, 2) pool is a
        damaged entry (a miss), never loaded."""
        meta = self.meta
        def rows(name: str) -> int:  # the row count of a (rows, 3) member (-1: not 2-D)
            shape = headers[name][0]
            return shape[0] if len(shape) == 2 else -1

        n_pool = rows("pool_points_m")
        expected = {
            "mesh_vertices_m": (np.float64, (meta.get("n_vertices"), 3)),
            "mesh_faces": (np.int32, (meta.get("n_faces"), 3)),
            "piece_vertices_m": (np.float64, (rows("piece_vertices_m"), 3)),
            "piece_sizes": (np.int64, (meta.get("n_pieces"),)),
            "pool_points_m": (np.float64, (n_pool, 3)),
            "pool_normals": (np.float64, (n_pool, 3)),
            "sdf_values_m": (np.float32, tuple(meta.get("sdf_shape") or ())),
            "sdf_origin_m": (np.float64, (3,)),
            "sdf_spacing_m": (np.float64, ()),
        }
        for name, (dtype, shape) in expected.items():
            got_shape, got_dtype = headers[name]
            if got_dtype != np.dtype(dtype) or tuple(got_shape) != tuple(shape):
                raise ValueError(
                    f"{self.folder}: arrays.npz member {name} is {got_dtype} {tuple(got_shape)}, "
                    f"expected {np.dtype(dtype)} {tuple(shape)}"
                )

    def arrays(self, *names: str) -> tuple[NDArray[Any], ...]:
        """The named arrays of ``arrays.npz`` (pickles refused)."""
        with np.load(self.folder / "arrays.npz", allow_pickle=False) as data:
            return tuple(np.array(data[name]) for name in names)

    def pieces(self) -> tuple[NDArray[np.float64], ...]:
        vertices, sizes = self.arrays("piece_vertices_m", "piece_sizes")
        return tuple(np.split(vertices, np.cumsum(sizes)[:-1]))

    def sdf(self) -> SDFGrid:
        values, origin, spacing = self.arrays("sdf_values_m", "sdf_origin_m", "sdf_spacing_m")
        return SDFGrid(origin_m=origin, spacing_m=float(spacing), values_m=values)

    def surface_pool(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.arrays("pool_points_m", "pool_normals")  # type: ignore[return-value]

    def mesh(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        vertices, faces = self.arrays("mesh_vertices_m", "mesh_faces")
        return vertices, faces.astype(np.int64)


def open_entry(root: Path, key: str) -> CacheEntry | None:
    """The entry for ``key`` if it exists and is readable, else None (a miss: the caller
    rebuilds it and :func:`save` replaces the bad folder)."""
    folder = entry_dir(root, key)
    if not folder.exists():
        return None
    try:
        return CacheEntry(folder)
    except (ValueError, OSError, KeyError, zipfile.BadZipFile, EOFError) as error:
        logger.warning("rebuilding unreadable cache entry %s (%s)", folder, error)
        return None
