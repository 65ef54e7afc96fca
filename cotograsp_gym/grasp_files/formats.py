"""The grasp-file formats ``score`` and :func:`read_grasps` read, by name.

- ``cotograsp``: ours (:mod:`cotograsp_gym.grasp_files.format`, ``docs/grasp_format.md``);
  never unpickles.
- ``dexgraspnet``: DexGraspNet's ``.npy`` object arrays (Shadow);
- ``dexgraspbench``: DexGraspBench / BODex per-grasp ``.npy`` dicts (Shadow).

The two importers need ``allow_pickle=True`` to read their files (numpy object arrays are
pickles); they are named here by import string and loaded only when used. ``format="auto"``
decides from the path without reading any pickle: an ``.npz`` archive is ours, a folder is
DexGraspBench's, and an ``.npy`` file's header (read without unpickling) tells a 0-d array
(one DexGraspBench grasp dict) from a 1-D one (DexGraspNet's list of grasps).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
from pathlib import Path
from typing import Any

import numpy as np

from cotograsp_gym.errors import CoToGraspError
from cotograsp_gym.grasp_files.format import GraspFileError
from cotograsp_gym.grasp_files.table import GraspTable

# format name -> "module:function" of its reader; the importers take
# (path, *, allow_pickle: bool = False, limits: str = "keep", **options).
READERS = {
    "cotograsp": "cotograsp_gym.grasp_files.format:read_grasp_file",
    "dexgraspnet": "cotograsp_gym.grasp_files.dexgraspnet:read_dexgraspnet",
    "dexgraspbench": "cotograsp_gym.grasp_files.dexgraspbench:read_dexgraspbench",
}
FORMATS = ("auto", *READERS)


class UnknownFormatError(CoToGraspError, ValueError):
    """A grasp-file format name that is not one of :data:`FORMATS`."""


def _reader(name: str):
    module_name, _, attribute = READERS[name].partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        if error.name != module_name:
            raise
        raise CoToGraspError(
            f"grasp format {name!r}: its importer {READERS[name]} is not installed in this copy of "
            f"cotograsp-gym (module {module_name} is missing); formats readable here: "
            f"{', '.join(n for n in READERS if _available(n))}"
        ) from None
    return getattr(module, attribute)


def _available(name: str) -> bool:
    return importlib.util.find_spec(READERS[name].partition(":")[0]) is not None


def detect_format(path: str | os.PathLike) -> str:
    """The format of ``path`` from its kind and, for ``.npy``, its header (never unpickled).

    Raises:
        GraspFileError: the path does not exist or is of no known format.
    """
    path = Path(path)
    if path.is_dir():
        return "dexgraspbench"
    if not path.is_file():
        raise GraspFileError(path, "no such grasp file or folder")
    with open(path, "rb") as handle:
        magic = handle.read(6)
        if magic[:4] == b"PK\x03\x04":
            return "cotograsp"
        if magic == b"\x93NUMPY":
            handle.seek(0)
            try:
                version = np.lib.format.read_magic(handle)
                read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                               else np.lib.format.read_array_header_2_0)
                shape, _, _ = read_header(handle)  # the header only: no data, no pickle
            except ValueError as error:
                raise GraspFileError(path, f"damaged .npy header ({error})") from None
            if len(shape) == 0:
                return "dexgraspbench"
            if len(shape) == 1:
                return "dexgraspnet"
            raise GraspFileError(path, f"an .npy array of shape {shape} is of no known grasp format; give "
                                 f"--format, one of {', '.join(READERS)}")
    raise GraspFileError(path, f"not an .npz or .npy file; give the format, one of {', '.join(READERS)}")


def read_grasps(path: str | os.PathLike, format: str = "auto", **options: Any) -> GraspTable:
    """Read grasps of any known format into a :class:`GraspTable` (our conventions).

    Args:
        path: a grasp file (or a DexGraspBench folder).
        format: one of :data:`FORMATS`; "auto" detects it (:func:`detect_format`).
        options: passed to the importer (``allow_pickle``, ``limits``, ...); our own format
            takes none (it never needs a pickle).

    Raises:
        UnknownFormatError: naming the valid formats.
        GraspFileError: what the reader found wrong.
    """
    if format not in FORMATS:
        raise UnknownFormatError(f"unknown grasp format {format!r}; valid: {', '.join(FORMATS)}")
    name = detect_format(path) if format == "auto" else format
    if name == "cotograsp":
        extra = {k: v for k, v in options.items() if not (k == "allow_pickle" and v is False)}
        if extra:
            raise GraspFileError(path, f"options {sorted(extra)} do not apply to the cotograsp format (it "
                                 "has only plain arrays and never needs a pickle)")
        return _reader(name)(path)
    return _reader(name)(path, **options)
