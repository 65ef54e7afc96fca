"""The steps every importer of a pickled ``.npy`` grasp format takes, in one place.

:mod:`~cotograsp_gym.grasp_files.dexgraspnet` and :mod:`~cotograsp_gym.grasp_files.dexgraspbench`
both: take the ``hand`` option and refuse unknown ones (:func:`hand_import_map`), read the file
with the restricted unpickler and check the array's layout (:func:`load_object_array`), check a
grasp dict's keys (:func:`check_required_keys`) and its object scale (:func:`positive_scale`),
and start each row's notes the same way (:func:`row_note`, :func:`note_ignored_keys`). The frame
and joint conventions and the limit policy are :mod:`~cotograsp_gym.grasp_files.conventions`.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from numbers import Real
from os import PathLike
from typing import Any

import numpy as np

from cotograsp_gym.grasp_files.conventions import (
    GraspImportError,
    ImportMap,
    check_limit_policy,
    load_import_map,
    reject_unknown_options,
)
from cotograsp_gym.grasp_files.safe_pickle import load_npy

# Both formats are Shadow-hand data (DexGraspNet and DexGraspBench / BODex, docs/conventions.md).
DEFAULT_HAND = "shadow"


def is_real_number(value: Any) -> bool:
    """Whether ``value`` is a Python or numpy integer or float (a bool is not a number here)."""
    return isinstance(value, (Real, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def hand_import_map(
    reader: str, format_name: str, options: dict[str, Any], accepted: tuple[str, ...], limits: str
) -> ImportMap:
    """The hand's mapping of ``format_name``, after the options are checked.

    Pops ``hand`` (default :data:`DEFAULT_HAND`) from ``options``, which must then be empty
    (the reader has popped its own), and checks the ``limits`` policy.

    Raises:
        TypeError: an option ``reader`` does not take (listing ``accepted``).
        ValueError: an unknown limits policy.
        GraspImportError: the hand has no mapping of the format.
    """
    hand_id = options.pop("hand", DEFAULT_HAND)
    reject_unknown_options(reader, options, accepted)
    check_limit_policy(limits)
    return load_import_map(hand_id, format_name)


def load_object_array(
    path: str | PathLike, *, allow_pickle: bool, what: str, layout: str, fits: Callable[[np.ndarray], bool]
) -> np.ndarray:
    """A pickled ``.npy`` file's object array, if ``fits`` accepts its shape and contents.

    Args:
        path: the file.
        allow_pickle: passed to :func:`~cotograsp_gym.grasp_files.safe_pickle.load_npy`.
        what: what the file holds, for its errors.
        layout: what the format stores, for the error when the array is not that.
        fits: the format's test of an object array (its number of dimensions, its items).

    Raises:
        GraspImportError: from :func:`load_npy`, or for an array that is not an object array
            ``fits`` accepts (naming its dtype and shape).
    """
    array = load_npy(path, allow_pickle=allow_pickle, what=what)
    if array.dtype != np.dtype(object) or not fits(array):
        raise GraspImportError(
            f"{path}: {layout}; this file holds an array of dtype {array.dtype} and shape {array.shape}"
        )
    return array


def check_required_keys(grasp: Mapping[str, Any], required: Collection[str], where: str) -> None:
    """Raise :class:`GraspImportError` naming the keys of ``required`` that ``grasp`` lacks."""
    missing = [k for k in required if k not in grasp]
    if missing:
        raise GraspImportError(f"{where}: missing key(s) {missing}; it has {sorted(grasp)}")


def positive_scale(value: Any, where: str, is_number: Callable[[Any], bool] = is_real_number) -> float:
    """An object scale as a float, if ``is_number`` accepts it and it is finite and positive.

    Raises:
        GraspImportError: ``where`` (file, grasp, key) and the value.
    """
    if not is_number(value) or not np.isfinite(float(value)) or float(value) <= 0:
        raise GraspImportError(f"{where}: value {value!r} is not a positive finite number")
    return float(value)


def row_note(format_name: str, file: str | PathLike, index: int) -> dict[str, Any]:
    """The notes every imported row starts with: ``format``, ``file`` and ``index`` in it."""
    return {"format": format_name, "file": str(file), "index": index}


def note_ignored_keys(note: dict[str, Any], grasp: Mapping[str, Any], read: Collection[str]) -> None:
    """Add ``ignored_keys`` (sorted) to ``note`` when ``grasp`` has keys besides ``read``."""
    ignored = sorted(set(grasp) - set(read))
    if ignored:
        note["ignored_keys"] = ignored
