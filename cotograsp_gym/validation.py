"""Checks of user-given arguments: each names the argument, the bad value and what is valid.

Nothing here converts silently: a count of 1.9 is an error, not 1; the string "no" is not a
flag; a complex action is an error, not its real part.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import CoToGraspError


class InvalidArgumentError(CoToGraspError, TypeError, ValueError):
    """An argument of the wrong type or out of range (both a TypeError and a ValueError, so
    that either ``except`` catches it)."""


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def whole_number(name: str, value: Any, minimum: int | None = None) -> int:
    """``value`` as an int: an integer, or a real with no fractional part (3.0), never a bool."""
    integral = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if not integral and isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        integral = bool(np.isfinite(float(value))) and float(value).is_integer()
    bound = "" if minimum is None else f" >= {minimum}"
    if not integral:
        raise InvalidArgumentError(f"{name} must be a whole number{bound}, got {_shown(value)}")
    number = int(value)
    if minimum is not None and number < minimum:
        raise InvalidArgumentError(f"{name} must be{bound}, got {_shown(value)}")
    return number


def flag(name: str, value: Any) -> bool:
    """``value`` as a bool: True or False (numpy's too), nothing else ("no" is truthy)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidArgumentError(f"{name} must be True or False, got {_shown(value)}")
    return bool(value)


def real(name: str, value: Any) -> float:
    """``value`` as a finite float: an int or a real, not a string, None, bool or complex."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InvalidArgumentError(f"{name} must be a real number, got {_shown(value)}")
    number = float(value)
    if not np.isfinite(number):
        raise InvalidArgumentError(f"{name} must be finite, got {_shown(value)}")
    return number


def mapping(name: str, value: Any, keys: str) -> Mapping[str, Any]:
    """``value`` if it is a mapping (None is an empty one); ``keys`` says what keys it takes."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise InvalidArgumentError(f"{name} must be a dict ({keys}) or None, got {_shown(value)}")
    return value


def shape_text(shape: tuple[int | str, ...]) -> str:
    """``(3,)``, ``(B, 31)``: a shape as written in error messages (a string is a free size)."""
    return "(" + ", ".join(str(s) for s in shape) + (",)" if len(shape) == 1 else ")")


def index_list(bad: NDArray[np.int64], limit: int = 10) -> str:
    """Readable list of (up to ``limit``) index tuples from ``np.argwhere``."""
    items = [str(tuple(int(i) for i in row)) if len(row) > 1 else str(int(row[0])) for row in bad]
    text = ", ".join(items[:limit])
    return f"[{text}{', ...' if len(items) > limit else ''}]"


_KIND_NAMES = {"c": "complex numbers", "b": "bools", "U": "strings", "S": "bytes", "O": "objects"}


def real_array(
    name: str, value: Any, shape: tuple[int | str, ...], *, finite: bool = False
) -> NDArray[np.float64]:
    """``value`` as a float64 array (a copy) of ``shape``: real numbers only (no complex,
    strings, None, bools or objects) and no ragged nesting, so that nothing is dropped or
    made up in the conversion. The one check of numeric arrays that users give: the env's
    action, :class:`~cotograsp_gym.grasp.Grasp`, the codec, the dm_env adapter, the refine
    env and the RL residual all call it.

    Args:
        name: the argument as the message names it.
        value: anything array-like.
        shape: the expected shape; a string entry ("B", "J") is a free size.
        finite: refuse NaN and inf too (naming their indices).

    Raises:
        InvalidArgumentError (a TypeError and a ValueError): naming ``name``, what it got
            and the expected shape.
    """
    expected = shape_text(shape)
    if isinstance(value, (str, bytes)) or value is None:
        what = "objects" if value is None else "strings"
        raise InvalidArgumentError(
            f"{name} must be an array of real numbers of shape {expected}, got {what}: {_shown(value)}"
        )
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        raise InvalidArgumentError(
            f"{name} must be an array of real numbers of shape {expected}, got ragged nesting: {_shown(value)}"
        ) from None
    if array.dtype.kind not in "iuf":
        what = _KIND_NAMES.get(array.dtype.kind, f"dtype {array.dtype}")
        raise InvalidArgumentError(
            f"{name} must be an array of real numbers of shape {expected}, got {what}: {_shown(value)}"
        )
    if array.ndim != len(shape) or any(isinstance(s, int) and n != s for n, s in zip(array.shape, shape)):
        raise InvalidArgumentError(f"{name} must have shape {expected}, got {array.shape}")
    array = array.astype(np.float64)  # a copy: the caller's array is never aliased
    if finite:
        bad = np.argwhere(~np.isfinite(array))
        if len(bad):
            raise InvalidArgumentError(
                f"{name} must be finite; NaN or inf at indices {index_list(bad)} (shape {expected})"
            )
    return array


def topology_id(
    name: str, value: Any, hand: Any, allowed: tuple[str, ...] | None = None, *, index_ok: bool = False
) -> str:
    """``value`` as the id of a template in ``hand``'s library (and in ``allowed``, the
    env's topologies, when given): the one topology check of the env's constructor,
    ``reset`` and ``score_grasps`` (the lists through :func:`topology_ids`), so that they
    cannot drift apart.

    Args:
        name: the argument as the message names it (``options['topology']``).
        value: a template id ("m4", any case); with ``index_ok`` also an int, the per-hand
            library index (the observation's ``topology_index``).
        hand: the :class:`~cotograsp_gym.hands.spec.HandSpec` (its ``library`` and
            ``topology_ids``).
        allowed: the ids the caller accepts (None: the hand's whole library).

    Raises:
        InvalidArgumentError: not a string (nor an int where ``index_ok``).
        UnknownTopologyError: an id outside the taxonomy (with a close match) or an index
            outside the library.
        TopologyNotInLibraryError: an id of the taxonomy that the hand's library, or
            ``allowed``, lacks (listing what is there).
    """
    from cotograsp_gym.errors import TopologyNotInLibraryError, UnknownTopologyError
    from cotograsp_gym.taxonomy import get_topology

    is_index = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if is_index and index_ok:
        if not 0 <= int(value) < len(hand.topology_ids):
            raise UnknownTopologyError(value, [str(i) for i in range(len(hand.topology_ids))])
        value = hand.topology_ids[int(value)]
    elif not isinstance(value, str):
        also = " or a library index" if index_ok else " (a string such as 'm4')"
        raise InvalidArgumentError(f"{name} must be a template id{also}, got {_shown(value)}")
    found = get_topology(value).id
    if found not in hand.library:
        raise TopologyNotInLibraryError(value, hand.topology_ids, f"hand {hand.id}'s library")
    if allowed is not None and found not in allowed:
        raise TopologyNotInLibraryError(value, allowed, "this env's topologies")
    return found


def topology_ids(
    name: str, values: Any, hand: Any, allowed: tuple[str, ...] | None = None, *, count: int | None = None
) -> tuple[str, ...]:
    """``values`` as a non-empty tuple of template ids, each checked by :func:`topology_id`.

    Args:
        name: the argument as the messages name it (``topologies``; entries ``topologies[i]``).
        values: a list (or array) of template ids; without ``count`` also one id (a string).
        hand: the :class:`~cotograsp_gym.hands.spec.HandSpec`.
        allowed: the ids the caller accepts (None: the hand's whole library).
        count: the number of ids required (one per grasp), None: any number but none.

    Raises:
        InvalidArgumentError: not a list (of ``count`` ids), or empty; and as
            :func:`topology_id` for each entry.
    """
    if count is None and isinstance(values, str):
        values = [values]
    is_list = not isinstance(values, (str, bytes)) and isinstance(values, (Sequence, np.ndarray))
    if count is not None and (not is_list or len(values) != count):
        raise InvalidArgumentError(f"{name} must be a list of {count} topology ids (one per grasp), got {values!r}")
    if not is_list:
        raise InvalidArgumentError(f"{name} must be a template id, a list of them or None, got {values!r}")
    if count is None and len(values) == 0:
        raise InvalidArgumentError(f"{name} is empty")
    return tuple(topology_id(f"{name}[{i}]", value, hand, allowed) for i, value in enumerate(values))
