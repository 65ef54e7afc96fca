"""The build step: every object of a set into the cache ahead of time (:func:`build_object_set`).

Used by ``python -m cotograsp_gym objects build-cache SET`` and by
:func:`cotograsp_gym.objects.sets.open_object_set` with ``workers``: one process per object
(spawned, not forked), cached entries skipped, a tqdm bar where asked.
"""

from __future__ import annotations

import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cotograsp_gym.errors import UnknownObjectError
from cotograsp_gym.objects.folders import folder_meshes, scan_folder
from cotograsp_gym.objects.sources import (
    _FOLDERS,
    _SETS,
    GENERATED_SET_FILES,
    _analytic_set,
    _generated_catalogue,
    _generated_key,
    _generated_object,
    _generated_subsets,
    _is_path,
    _mesh_key,
    _mesh_object,
    _pybullet_set,
    _register_folder,
    available_object_sets,
)
from cotograsp_gym.paths import cache_root

logger = logging.getLogger(__name__)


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


# A build job: (object id, cache root, folder of a folder set or None, units, decomposition).
_Job = tuple[str, str, str | None, str, str]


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
        ValueError: ``workers`` is not a positive integer, or unknown ``units``.
        UnknownObjectError / AssetNotFoundError: unknown set, missing folder.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, not {workers!r}")
    from cotograsp_gym.objects.meshes import check_units

    check_units(units)  # once, up front: not one failure per mesh
    root = str(cache_root(cache_dir))
    if isinstance(set_name, os.PathLike) or (isinstance(set_name, str) and _is_path(set_name)):
        set_name = _register_folder(Path(set_name))
    folder = str(_FOLDERS[set_name]) if set_name in _FOLDERS else None
    if set_name in _SETS:
        return [BuildRecord(o.id, 0.0, True) for o in _analytic_set(set_name)]
    if set_name == "pybullet":
        return _pybullet_records(root)
    ids, unloaded = _set_ids(set_name, folder)
    jobs = [(object_id, root, folder, units, decomposition) for object_id in ids]
    records, jobs = _records_without_building(jobs)
    show = sys.stderr.isatty() if progress is None else progress
    bar = _progress_bar(len(jobs), f"building {set_name}", show)
    try:
        _build_jobs(jobs, workers, records, bar)
    finally:
        bar.close()
    return [records[object_id] for object_id in ids] + unloaded


def _pybullet_records(root: str) -> list[BuildRecord]:
    """Build the pybullet set (one call for the whole set): its objects, each given an equal
    share of the time, then its skipped files."""
    import time

    started = time.perf_counter()
    opened = _pybullet_set(Path(root), True)
    seconds = time.perf_counter() - started
    return [
        BuildRecord(o.id, seconds / max(1, len(opened.objects)), False) for o in opened.objects
    ] + [BuildRecord(s.id, 0.0, False, s.reason) for s in opened.skipped]


def _set_ids(set_name: str, folder: str | None) -> tuple[list[str], list[BuildRecord]]:
    """The object ids of a folder or generated set, and (folder sets) a record for each file
    the folder scan skips."""
    if folder is None:
        return list(_subset_ids(set_name)), []
    scan = scan_folder(folder)
    ids = [f"{set_name}/{n}" for n in scan.meshes]
    return ids, [BuildRecord(f"{set_name}/{n}", 0.0, False, r) for n, _f, r in scan.skipped]


def _records_without_building(jobs: list[_Job]) -> tuple[dict[str, BuildRecord], list[_Job]]:
    """The records of the jobs whose object is in the cache or was rejected before (no
    process is started for them), and the jobs left to build."""
    records: dict[str, BuildRecord] = {}
    left = []
    for job in jobs:
        object_id = job[0]
        meta = _cached_meta(job)
        reason = None if meta is not None else _remembered_rejection(job)
        if meta is not None:  # no process is started for what is built
            warning = meta.get("units_warning", "")
            records[object_id] = BuildRecord(object_id, 0.0, True, warning=warning)
        elif reason is not None:  # ... nor for what was rejected before
            records[object_id] = BuildRecord(object_id, 0.0, False, reason)
        else:
            left.append(job)
    return records, left


def _build_jobs(jobs: list[_Job], workers: int, records: dict[str, BuildRecord], bar) -> None:
    """Build each job here (one worker or one job) or in ``workers`` spawned processes, its
    record into ``records`` and a tick of ``bar`` as each finishes."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            records[job[0]] = _build_one(job)
            bar.update(1)
        return
    # spawn, not fork: the parent may hold torch / OpenMP threads that fork breaks.
    with ProcessPoolExecutor(
        max_workers=min(workers, len(jobs)), mp_context=get_context("spawn")
    ) as pool:
        futures = {pool.submit(_build_one, job): job[0] for job in jobs}
        for future in as_completed(futures):
            records[futures[future]] = future.result()
            bar.update(1)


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


def _job_key(job: _Job) -> str | None:
    """The cache key of a build job's object (None: unreadable, the build records why)."""
    from cotograsp_gym.objects.meshes import InvalidMeshError

    object_id, _root, folder, units, decomposition = job
    set_name, _, name = object_id.rpartition("/")
    try:
        if folder is None:
            return _generated_key(set_name, name)
        return _mesh_key(folder_meshes(folder)[name], units, decomposition, 24, None)
    except InvalidMeshError:
        return None


def _cached_meta(job: _Job) -> dict[str, Any] | None:
    """The metadata of a build job's entry if it is readable in the cache, else None."""
    from cotograsp_gym.objects import cache as object_cache

    key = _job_key(job)
    entry = None if key is None else object_cache.open_entry(Path(job[1]), key)
    return None if entry is None else entry.meta


def _remembered_rejection(job: _Job) -> str | None:
    """Why a build job's mesh was rejected before (:mod:`.rejections`), else None."""
    from cotograsp_gym.objects.rejections import recalled_rejection

    key = _job_key(job) if job[2] is not None else None  # only mesh files are rejected
    return None if key is None else recalled_rejection(job[1], key)


def _build_one(job: _Job) -> BuildRecord:
    import time

    from cotograsp_gym.objects import cache as object_cache
    from cotograsp_gym.objects.meshes import InvalidMeshError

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
