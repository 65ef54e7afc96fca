"""The episode record: one scored grasp attempt, as a line of ``episodes.jsonl.gz``.

(The files, their two layouts and re-scorings stored as differences:
:mod:`cotograsp_gym.record_files`.)

One schema for every writer and reader of records: the benchmark harness
(``benchmarks/run.py``) writes :class:`EpisodeRecord` dicts, :func:`score_fields` turns the
env's score ``info`` into the record's score fields by the field list of
:class:`cotograsp_gym.outcome.GraspOutcome` (the harness and the RL evaluations,
``planners/rl/cases.py``, both use it), and :mod:`cotograsp_gym.metrics` fills a key that an
older record lacks with :func:`reader_defaults`. Adding a field is one line here (and, for
a score field, its :class:`~cotograsp_gym.outcome.GraspOutcome` field with the rule that
fills it): its type, the value a fresh record starts with (``default``) and, through :func:`read_as`, the
value a reader assumes when an older file lacks it.

The JSON form (:meth:`EpisodeRecord.to_json_dict`) has exactly the field names below; the
schema's version (:data:`SCHEMA_VERSION`) is written to the run's ``manifest.json``, not to
each line. Units are in the names (``_m`` metres, ``_rad`` radians, ``_s`` seconds).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from cotograsp_gym.outcome import RECORDED
from cotograsp_gym.topology import NONE

# version 1: the harness's first fields; 2: adds squeeze_rule, squeeze_source,
# pregrasp_source
SCHEMA_VERSION = 2

_NO_DEFAULT = object()  # read_as: a reader adds no column for this field
_UNSET = object()  # read_as: the reader's default is the field's own default


def read_as(default: Any = None, *, when_missing: Any = _UNSET, factory=None, optional: bool = False):
    """A schema field.

    Args:
        default: a fresh record's value (``factory`` instead for a list).
        when_missing: what a reader assumes when a record lacks the key (default: ``default``;
            :data:`_NO_DEFAULT`: the reader leaves it out).
        optional: the writer adds the key only once it has a value (not in a fresh record).
    """
    metadata = {"when_missing": when_missing, "optional": optional}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


@dataclasses.dataclass(kw_only=True)
class EpisodeRecord:
    """One grasp attempt of one planner on one object (see the module docstring).

    A fresh record (before planning) has ``status`` "ok", no grasp and no score; the harness
    then sets ``grasp``, the timings and the score fields, or an error ``status``.
    """

    # --- what was asked (the episode)
    episode_key: str | None = None  # "planner|hand|object|topology or -|attempt"
    planner: str = read_as("?")
    conditioned: bool | None = None  # None when missing: inferred from requested_topology
    hand: str = read_as("?")
    n_templates: int | None = None  # the hand's library size M (entropies)
    object: str = read_as("?")
    object_convexity: float | None = None  # V_obj / V_hull
    requested_topology: str | None = None  # None for unconditioned planners
    group: str | None = None  # the requested topology's functional group
    attempt: int | None = None
    seed: int | None = None
    protocol: str | None = None  # the shake-test protocol name
    squeeze_rule: str | None = None  # the protocol's squeeze rule in effect (cotograsp_gym.sim.squeeze)
    # --- how it went
    status: str = "ok"  # "ok" or the stage that failed: object_error, planner_error, sim_error
    error: str | None = None
    is_success: bool = False  # the shake test held the object
    failure_reason: str | None = None
    topology_label: str = NONE  # post-physics label (cotograsp_gym.topology.classify)
    topology_ties: list[str] = read_as(factory=list, when_missing=None)
    topology_label_pre: str = read_as(NONE, when_missing=None)  # label before the shake
    topology_match: bool = False
    topology_match_pre: bool = read_as(False, when_missing=None)
    tversky: float | None = read_as(0.0, when_missing=None)  # None for unconditioned planners
    achieved_zones: list[int] = read_as(factory=list, when_missing=None)
    achieved_zones_pre: list[int] = read_as(factory=list, when_missing=None)
    displacement_m: float | None = None
    rotation_rad: float | None = None
    penetration_m: float | None = None
    squeeze_source: str | None = None  # "planner" (the grasp's own targets) or the rule's name
    pregrasp_source: str | None = None  # "planner" or "rule"
    grasp: dict[str, Any] | None = None  # cotograsp_gym.grasp.Grasp.to_record()
    # grasp field (joint_angles_rad, squeeze_joints_rad, pregrasp_joints_rad) -> names of its
    # joints beyond the limits (clipped by the simulation); only in records that have one
    clipped_joints: dict[str, list[str]] | None = read_as(None, when_missing=_NO_DEFAULT, optional=True)
    planner_time_s: float | None = None  # wall clock: the unit's planning seconds per episode
    sim_time_s: float | None = None  # wall clock: the unit's scoring seconds per scored grasp
    planner_batch_size: int | None = read_as(None, when_missing=_NO_DEFAULT, optional=True)
    traceback: str | None = read_as(None, when_missing=_NO_DEFAULT, optional=True)

    def to_json_dict(self) -> dict[str, Any]:
        """The record as written: every field, except optional ones still unset."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.metadata.get("optional") and value is None:
                continue
            out[f.name] = list(value) if isinstance(value, list) else value
        return out


FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(EpisodeRecord))
WALL_CLOCK_FIELDS = ("planner_time_s", "sim_time_s")  # differ between identical runs


def reader_defaults() -> dict[str, Any]:
    """Field -> the value a reader assumes when a record lacks it (schema order)."""
    out = {}
    for f in dataclasses.fields(EpisodeRecord):
        missing = f.metadata.get("when_missing", _UNSET)
        if missing is _NO_DEFAULT:
            continue
        if missing is _UNSET:
            missing = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        out[f.name] = missing
    return out


def finite_or_none(value: Any) -> float | None:
    """``value`` as a float, None for None, NaN or an infinity (JSON has neither)."""
    return float(value) if value is not None and math.isfinite(value) else None


def _recorded_value(rule: str, value: Any, requested: str | None) -> Any:
    """An info value as the record holds it, by its :class:`~cotograsp_gym.outcome.Recorded`
    rule (``requested``: the record's requested topology, None for unconditioned planners)."""
    if rule == "flag":
        return bool(value)
    if rule == "finite":
        return finite_or_none(value)
    if rule == "if_requested":
        return bool(requested is not None and value)
    if rule == "score_if_requested":
        return float(value) if requested is not None else None
    if rule == "matches_request":
        return bool(requested is not None and value == requested)
    return list(value) if isinstance(value, (list, tuple)) else value  # "value" and "entry"


def score_fields(info: Mapping[str, Any], requested_topology: str | None) -> dict[str, Any]:
    """The score fields of a record from the env's score ``info`` (``score_grasps``), in
    schema order: each field that :class:`~cotograsp_gym.outcome.GraspOutcome` marks as
    recorded, by its rule.

    Without a requested topology the match fields are False and ``tversky`` None;
    ``clipped_joints`` is there only when a joint vector of the grasp went beyond a limit
    (an info without the clipped-joint keys has none).
    """
    fields: dict[str, Any] = {}
    for info_key, recorded in RECORDED:
        if recorded.rule == "entry":
            value = info.get(info_key)
            if value:  # records of grasps within the limits stay as they were
                fields.setdefault(recorded.key, {})[recorded.entry] = _recorded_value("entry", value, None)
        else:
            fields[recorded.key] = _recorded_value(recorded.rule, info[info_key], requested_topology)
    return {name: fields[name] for name in FIELD_NAMES if name in fields}
