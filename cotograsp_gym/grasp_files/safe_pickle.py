"""Reading ``.npy`` files that hold pickled Python objects, without executing code.

DexGraspNet and DexGraspBench / BODex store grasps as numpy object arrays of dicts, which numpy
writes as a pickle after the ``.npy`` header. ``numpy.load(..., allow_pickle=True)`` would run
whatever callable a pickle names (a ``__reduce__`` to ``os.system`` included). Here:

* without ``allow_pickle=True`` a pickled ``.npy`` is refused, with an error naming the flag;
* with it, :class:`RestrictedUnpickler` rebuilds only what plain numeric data needs: numpy's
  array and scalar reconstructors, ``numpy.dtype`` and, for protocol-2 pickles, latin1
  ``_codecs.encode`` (bytes); no other global can be named, so no other code can run; dicts, lists, tuples, strings, numbers, booleans and None are pickle opcodes and
  need no global;
* the result is then walked (:func:`check_plain`): every array inside must be numeric (bool,
  integer or float) and every dict key a string.

The callers (``dexgraspnet.py``, ``dexgraspbench.py``) then check the documented structure
strictly: keys, types, shapes, finite values.
"""

from __future__ import annotations

import io
import pickle
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from cotograsp_gym.grasp_files.conventions import GraspImportError

try:  # numpy >= 2
    from numpy._core import multiarray as _multiarray
except ImportError:  # pragma: no cover - numpy 1.26
    from numpy.core import multiarray as _multiarray

# (module, name) a pickle may name -> the object it gets. Files written by numpy 1.x name
# numpy.core.multiarray, numpy 2.x numpy._core.multiarray; both get the same two functions.
_ALLOWED_GLOBALS: dict[tuple[str, str], Any] = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
}


def _latin1_bytes(text: str, encoding: str = "latin1", errors: str = "strict") -> bytes:
    """What pickle protocol 2 (no bytes opcode) calls as ``_codecs.encode(text, "latin1")`` to
    rebuild a bytes object (an array's raw data); any other codec is refused."""
    if not isinstance(text, str) or encoding != "latin1" or errors != "strict":
        raise pickle.UnpicklingError(f"the pickle calls _codecs.encode with {encoding!r}; only latin1 rebuilds bytes")
    return text.encode("latin1")


_ALLOWED_GLOBALS[("_codecs", "encode")] = _latin1_bytes
for _module in ("numpy.core.multiarray", "numpy._core.multiarray"):
    _ALLOWED_GLOBALS[(_module, "_reconstruct")] = _multiarray._reconstruct
    _ALLOWED_GLOBALS[(_module, "scalar")] = _multiarray.scalar

_PLAIN_SCALARS = (str, int, float, bool, type(None), np.bool_, np.integer, np.floating)


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that can rebuild numeric numpy arrays and scalars and nothing else.

    :meth:`find_class` is the only way a pickle reaches a Python object by name; it answers
    only the entries of the allow-list (numpy's ``_reconstruct`` and ``scalar``, ``ndarray``,
    ``dtype``) and raises :class:`pickle.UnpicklingError` for every other name, before anything
    is called.
    """

    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(
                f"the pickle names {module}.{name}, which is not plain numeric data (a pickle "
                "that names it can execute code)"
            ) from None

    def persistent_load(self, pid: Any) -> Any:
        raise pickle.UnpicklingError("the pickle uses persistent ids, which plain data never does")


def check_plain(value: Any, where: str) -> None:
    """Raise :class:`GraspImportError` unless ``value`` is plain data.

    Plain: str / int / float / bool / None, numpy bool / integer / float scalars, lists and
    tuples of plain values, dicts with str keys and plain values, and numpy arrays of dtype bool,
    integer or float (an object array only at the top level, which :func:`load_npy` unwraps).
    """
    if isinstance(value, _PLAIN_SCALARS):
        return
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise GraspImportError(f"{where}: array of dtype {value.dtype} inside the data; only numeric arrays are accepted")
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            check_plain(item, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise GraspImportError(f"{where}: dict key {key!r} is a {type(key).__name__}; keys must be strings")
            check_plain(item, f"{where}[{key!r}]")
        return
    raise GraspImportError(f"{where}: value of type {type(value).__name__} is not plain data")


def _read_header(handle: io.BufferedReader, path: Path) -> tuple[tuple[int, ...], bool, np.dtype]:
    try:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            return np.lib.format.read_array_header_1_0(handle)
        if version == (2, 0):
            return np.lib.format.read_array_header_2_0(handle)
    except ValueError as error:
        raise GraspImportError(f"{path}: not a valid .npy file ({error})") from error
    raise GraspImportError(f"{path}: .npy format version {version} is not supported (1.0 and 2.0 are)")


def load_npy(path: str | PathLike, *, allow_pickle: bool, what: str) -> np.ndarray:
    """Read one ``.npy`` file without executing code.

    Args:
        path: the file.
        allow_pickle: whether a file of pickled objects (an object array) may be read, through
            :class:`RestrictedUnpickler`.
        what: what the file should hold, for the error messages (e.g. "DexGraspNet grasps").

    Returns:
        The array: numeric arrays as ``numpy.load`` gives them; object arrays with their
        elements checked by :func:`check_plain`.

    Raises:
        GraspImportError: for a pickled file without ``allow_pickle=True``, for a pickle that
            names anything but numpy's array reconstruction (code), or for damaged data.
        FileNotFoundError: if ``path`` does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what}: no file {path}")
    with open(path, "rb") as handle:
        shape, _fortran_order, dtype = _read_header(handle, path)
        if not dtype.hasobject:
            return np.load(path, allow_pickle=False)
        if not allow_pickle:
            raise GraspImportError(
                f"{path} stores {what} as pickled Python objects (a numpy object array). Reading "
                "it needs allow_pickle=True (--allow-pickle on the command line): unpickling can "
                "execute code, so it is never done unless asked for. With the flag, only plain "
                "numbers, strings, lists, dicts and numeric arrays are accepted; anything that "
                "names other code is refused."
            )
        try:
            array = RestrictedUnpickler(handle).load()
        except pickle.UnpicklingError as error:
            raise GraspImportError(f"{path}: refused: {error}") from error
        except (EOFError, AttributeError, TypeError, ValueError, IndexError, KeyError, MemoryError) as error:
            raise GraspImportError(f"{path}: damaged pickle ({type(error).__name__}: {error})") from error
    if not isinstance(array, np.ndarray) or array.dtype != np.dtype(object) or array.shape != shape:
        raise GraspImportError(
            f"{path}: the pickle holds {type(array).__name__} "
            f"{getattr(array, 'dtype', '')} {getattr(array, 'shape', '')}, not the object array "
            f"of shape {shape} its header announces"
        )
    for index, item in np.ndenumerate(array):
        check_plain(item, f"{path}: element {index if array.ndim != 1 else index[0]}")
    return array
