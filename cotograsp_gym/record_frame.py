"""Episode records as one normalised pandas frame (:func:`as_frame`), and the helpers every
metric shares (pure: numpy + pandas; no MuJoCo, no torch).

The reader side of :mod:`cotograsp_gym.records`: a key a record lacks takes the schema's reader
default; labels ``"unknown"`` and ``"none"`` (:mod:`cotograsp_gym.topology`) are counted apart.
The metrics themselves and their conventions are :mod:`cotograsp_gym.metrics`.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Iterable, Mapping
from typing import Any, Literal

import numpy as np
import pandas as pd

from cotograsp_gym.errors import UnknownHandError, UnknownNameError, UnknownTopologyError
from cotograsp_gym.records import reader_defaults
from cotograsp_gym.taxonomy import get_topology
from cotograsp_gym.topology import NONE, UNKNOWN  # the labels' one home

APART = (UNKNOWN, NONE)  # labels counted apart from the entropies


def library_size(hand_id: str) -> float:
    """The library size M of an installed hand (``HandSpec.library``), for records that lack
    ``n_templates``; NaN for a hand that is not installed. Imports :mod:`cotograsp_gym.hands.spec`
    (MuJoCo) only when called."""
    from cotograsp_gym.hands.spec import load_hand

    try:
        return len(load_hand(str(hand_id)).library)
    except UnknownHandError:
        return np.nan


Stage = Literal["post", "pre"]
Records = pd.DataFrame | Iterable[Mapping[str, Any]]  # episode records or as_frame()'s frame

# column -> default for a record that lacks the key (the record schema's reader defaults)
_COLUMNS: dict[str, Any] = reader_defaults()


# --------------------------------------------------------------------------- records


def topology_sort_key(label: Any) -> tuple[int, float, str]:
    """Sort key: "m1" < "m2" < ... < "m21" < other strings < "unknown" < "none"."""
    text = str(label)
    match = re.fullmatch(r"[mM](\d+)", text)
    if match:
        return (0, float(match.group(1)), text)
    if text == UNKNOWN:
        return (2, 0.0, text)
    if text == NONE:
        return (3, 0.0, text)
    return (1, 0.0, text)


def _sorted_topologies(labels: Iterable[Any]) -> list[str]:
    return sorted({str(x) for x in labels}, key=topology_sort_key)


def _is_missing(value: Any) -> bool:
    if value is None or value is pd.NA or value is pd.NaT:
        return True
    return isinstance(value, (float, np.floating)) and math.isnan(value)


def _truthy(value: Any) -> bool:
    return False if _is_missing(value) else bool(value)


def _group_of(topology: Any) -> str | None:
    if _is_missing(topology):
        return None
    try:
        return get_topology(str(topology)).group
    except UnknownTopologyError:  # an id outside the taxonomy: no group
        return None


def as_frame(records: Records) -> pd.DataFrame:
    """Episode records as a normalised frame (a frame already normalised is returned as is).

    Missing keys get defaults (``status`` "ok", ``is_success`` False, labels "none",
    numbers NaN, ``n_templates`` from :func:`library_size`, ``group`` from the taxonomy,
    ``conditioned`` = a topology was requested). Added columns:

    - ``ok``: ``status == "ok"``;
    - ``success``: ``ok and is_success`` (a failed status is never a success);
    - ``effective``: ``success and topology_match`` (the paper's Effective_m);
    - ``match_pre``: ``topology_match_pre`` as 1.0 / 0.0, NaN where the record lacks it;
    - ``core``: ``success`` and every zone of the requested template in ``achieved_zones``;
    - ``core_pre``: every template zone in ``achieved_zones_pre`` (1.0 / 0.0; NaN if absent);
    - ``convexity``: ``object_convexity`` as float (NaN when null).

    Rows are sorted by ``episode_key`` (made up from the other keys where missing) and a key
    seen twice keeps its last record, so the result does not depend on line order: a resumed
    run gives the same frame as an uninterrupted one.
    """
    if isinstance(records, pd.DataFrame) and records.attrs.get("cotograsp_normalised"):
        return records
    frame = _unique_sorted_frame(_rows_with_defaults(records))
    _normalise_labels(frame)
    _add_outcome_columns(frame)
    frame.attrs["cotograsp_normalised"] = True
    return frame


def _rows_with_defaults(records: Records) -> list[dict[str, Any]]:
    """The records as dicts (copies), each key they lack or hold as missing set to its reader
    default, and an ``episode_key`` (a string) made up from the other keys and the position
    where missing."""
    rows = (
        [dict(r) for r in records.to_dict("records")]
        if isinstance(records, pd.DataFrame)
        else [dict(r) for r in records]
    )
    defaults = list(_COLUMNS.items())
    for i, row in enumerate(rows):
        for key, default in defaults:
            value = row.get(key)
            if value is None or (default is not None and _is_missing(value)):
                row[key] = default
        if _is_missing(row["episode_key"]):
            parts = (
                row["planner"],
                row["hand"],
                row["object"],
                row["requested_topology"],
                row["attempt"],
                row["seed"],
                i,
            )
            row["episode_key"] = "|".join(str(p) for p in parts)
        row["episode_key"] = str(row["episode_key"])
    return rows


def _unique_sorted_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """The rows as a frame (schema columns first, then any others in order of appearance),
    the last row of each ``episode_key`` kept, sorted by that key."""
    frame = pd.DataFrame(
        rows, columns=list(dict.fromkeys([*_COLUMNS, *(k for r in rows for k in r)]))
    )
    if len(frame):
        frame = frame.drop_duplicates("episode_key", keep="last")
        frame = frame.sort_values("episode_key", kind="mergesort").reset_index(drop=True)
    return frame


def _normalise_labels(frame: pd.DataFrame) -> None:
    """In place: names as strings, the requested topology as a string or None, its ``group``
    and ``conditioned`` filled in, ``n_templates`` from the hand's library where missing, the
    achieved label ("none" where missing) and its ties as lists of strings."""
    for key in ("planner", "hand", "object", "status"):
        frame[key] = frame[key].astype(str) if len(frame) else frame[key].astype(object)
    frame["requested_topology"] = [
        None if _is_missing(x) else str(x) for x in frame["requested_topology"]
    ]
    frame["group"] = [
        g if not _is_missing(g) else _group_of(t)
        for g, t in zip(frame["group"], frame["requested_topology"])
    ]
    frame["conditioned"] = [
        (not _is_missing(t)) if _is_missing(c) else bool(c)
        for c, t in zip(frame["conditioned"], frame["requested_topology"])
    ]
    frame["n_templates"] = [
        library_size(h) if _is_missing(n) else int(n)
        for n, h in zip(frame["n_templates"], frame["hand"])
    ]
    frame["topology_label"] = [NONE if _is_missing(x) else str(x) for x in frame["topology_label"]]
    frame["topology_ties"] = [
        [] if _is_missing(x) or not isinstance(x, (list, tuple)) else [str(t) for t in x]
        for x in frame["topology_ties"]
    ]


def _add_outcome_columns(frame: pd.DataFrame) -> None:
    """In place: the columns :func:`as_frame` adds (``ok``, ``success``, ``effective``,
    ``match_pre``, ``core``, ``core_pre``, ``convexity``) and ``planner_time_s`` as float."""
    frame["ok"] = np.asarray([s == "ok" for s in frame["status"]], dtype=bool)
    frame["success"] = frame["ok"] & np.asarray(
        [_truthy(x) for x in frame["is_success"]], dtype=bool
    )
    frame["effective"] = frame["success"] & np.asarray(
        [_truthy(x) for x in frame["topology_match"]], dtype=bool
    )
    frame["match_pre"] = [
        np.nan if _is_missing(x) else float(bool(x)) for x in frame["topology_match_pre"]
    ]
    frame["core"] = frame["success"] & np.asarray(
        [_covers(z, h, t) for z, h, t in zip(frame["achieved_zones"], frame["hand"], frame["requested_topology"])],
        dtype=bool,
    )
    frame["core_pre"] = [
        float(_covers(z, h, t)) if isinstance(z, (list, tuple)) else np.nan
        for z, h, t in zip(frame["achieved_zones_pre"], frame["hand"], frame["requested_topology"])
    ]
    frame["convexity"] = pd.to_numeric(frame["object_convexity"], errors="coerce").astype(float)
    frame["planner_time_s"] = pd.to_numeric(frame["planner_time_s"], errors="coerce").astype(float)


@functools.lru_cache(maxsize=None)
def _template_zones(hand: str, topology: str) -> frozenset[int] | None:
    """The requested template's zones on ``hand`` (None: unknown hand or topology)."""
    from cotograsp_gym.hands.spec import load_hand

    try:
        return frozenset(load_hand(hand).template_zones(topology))
    except (UnknownNameError, KeyError):
        return None


def _covers(zones: Any, hand: str, topology: Any) -> bool:
    """Whether ``zones`` touch every zone of the requested template (False without one)."""
    if _is_missing(topology) or not isinstance(zones, (list, tuple)):
        return False
    template = _template_zones(hand, str(topology))
    return bool(template) and template <= {int(z) for z in zones}


def _conditioned_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows that requested a topology (unconditioned planners' rows have none)."""
    return frame[frame["requested_topology"].notna()]


def _library_size(frame: pd.DataFrame, n_templates: int | None) -> float:
    if n_templates is not None:
        return float(n_templates)
    sizes = {int(n) for n in frame["n_templates"] if not _is_missing(n)}
    if len(sizes) > 1:
        raise ValueError(f"records mix library sizes {sorted(sizes)}: split by hand first")
    return float(sizes.pop()) if sizes else math.nan


def _rate(numerator: float, denominator: float) -> float:
    return float(numerator) / float(denominator) if denominator > 0 else math.nan


def _mean(values: Iterable[float]) -> float:
    arr = np.asarray([v for v in values if not _is_missing(v)], dtype=float)
    return float(arr.mean()) if arr.size else math.nan
