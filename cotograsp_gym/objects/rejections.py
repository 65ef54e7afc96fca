"""Remembered rejections: a mesh that cannot be used is judged once, not on every open.

A mesh file the pipeline rejects (an :class:`~cotograsp_gym.errors.InvalidMeshError`) has no
cache entry, so without a record every open of its folder would read, repair and reject it
again (tens of seconds for a 16k-face scan). A rejection is stored beside the entries, in
``<cache root>/rejections/<key>.json``, under the same key as the entry would have had
(:func:`cotograsp_gym.objects.cache.cache_key`: the source bytes, the processing
parameters, the pipeline version and the tool versions), so a changed file, parameter,
pipeline or library is judged afresh; so is every file once the pipeline accepts more
than before (:data:`ACCEPTANCE_VERSION`). The record holds the key, the two versions and
the reason (``InvalidMeshError.problem``); it is plain JSON (nothing is executed on
reading), written to a temporary file and renamed into place (concurrent builders never
see half a record). A record that cannot be read or does not match its key is ignored
(the mesh is judged again and the record rewritten), never an error.

Only data errors are remembered; a library failure (any other exception) is not, so it is
retried.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from pathlib import Path

logger = logging.getLogger(__name__)

REJECTION_FORMAT = 1
# Bump when the pipeline comes to accept meshes it rejected before (a new repair) without a
# new PIPELINE_VERSION (the outputs of accepted meshes unchanged): every remembered rejection
# is then judged again. 1: fins, collapsed triangles and multi-part objects are repaired.
ACCEPTANCE_VERSION = 1


def rejection_path(root: str | os.PathLike[str], key: str) -> Path:
    """The record file of ``key`` under the cache root ``root``."""
    return Path(root) / "rejections" / f"{key}.json"


def remember_rejection(root: str | os.PathLike[str], key: str, reason: str) -> Path:
    """Store why the mesh of ``key`` was rejected; returns the record file.

    A failure to write (a read-only cache) is logged and ignored: the mesh is then
    judged again next time, as before.
    """
    from cotograsp_gym.objects.cache import PIPELINE_VERSION

    path = rejection_path(root, key)
    record = {
        "format": REJECTION_FORMAT,
        "key": key,
        "pipeline_version": PIPELINE_VERSION,
        "acceptance_version": ACCEPTANCE_VERSION,
        "reason": str(reason),
    }
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, staging = tempfile.mkstemp(prefix=f".{key}-", suffix=".json", dir=path.parent)
        with os.fdopen(handle, "w") as stream:
            json.dump(record, stream, sort_keys=True)
        os.replace(staging, path)
    except OSError as error:
        logger.warning("could not remember the rejection of %s in %s (%s)", key, path, error)
    return path


def recalled_rejection(root: str | os.PathLike[str], key: str) -> str | None:
    """The remembered reason ``key``'s mesh was rejected, or None (never judged, or the
    record is unreadable, of another key, format, pipeline or acceptance version)."""
    from cotograsp_gym.objects.cache import PIPELINE_VERSION

    path = rejection_path(root, key)
    try:
        record = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as error:
        logger.warning("ignoring the unreadable rejection record %s (%s)", path, error)
        return None
    if (
        not isinstance(record, dict)
        or record.get("format") != REJECTION_FORMAT
        or record.get("key") != key
        or record.get("pipeline_version") != PIPELINE_VERSION
        or record.get("acceptance_version") != ACCEPTANCE_VERSION
        or not isinstance(record.get("reason"), str)
        or not record["reason"]
    ):
        logger.warning("ignoring the rejection record %s: not a record of this key", path)
        return None
    return record["reason"]
