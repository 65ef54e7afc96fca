"""Contact-topology classification: the asymmetric Tversky score and the nearest template.

A grasp touches a set A of hand zones (1..n_zones; 0 means "no zone" and is ignored). Each
template T of the hand's library (:attr:`cotograsp_gym.hands.spec.HandSpec.library`) lists the
zones its topology requires. The score of A against T is the Tversky index

    s(A, T) = |A & T| / (|A & T| + alpha |A - T| + beta |T - A|)

with alpha = 2.0 on zones touched but not required ("extra") and beta = 0.5 on zones
required but not touched ("missing"): a grasp that collapses into a clumsier, larger contact
set is punished more than one that misses a required zone (paper Supp. Mat. F; the
authors' code's ``retrieve_grasp_type_from_labels``, docs/sources.md#ref-tc). With
alpha = beta = 1 it is the Jaccard index, with alpha = beta = 0.5 the Dice coefficient.

:func:`classify` returns the best template, or :data:`UNKNOWN` when even the best scores
below 0.5, or :data:`NONE` when fewer than 2 zones touch the object. Ties (every template
sharing the best score within 1e-12) are all reported, so that metrics can weigh them 1/n as
the authors' code does; the label is the first of them in library order.

Differences from the authors' code (docs/sources.md#ref-tc), on purpose:

- the label for too few zones is ``"none"`` (lower case, like ``"unknown"``), not ``'None'``;
- there is no rate threshold on the share of contacted points per zone (the authors' code's is
  0 %, i.e. off, and its loop removes list items while iterating, which would be wrong for
  any other value); zone extraction belongs to :mod:`cotograsp_gym.sim.contacts`;
- batches are classified completely (the authors' code never evaluates its last partial batch).

Pure numpy; no MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

UNKNOWN = "unknown"
"""Label of a grasp whose best template scores below ``TopologyConfig.unknown_below``."""

NONE = "none"
"""Label of a grasp touching fewer than ``TopologyConfig.min_zones`` distinct zones."""

DEFAULT_ALPHA = 2.0  # weight on extra zones: paper Supp. Mat. F (w_1 = 2.0); docs/sources.md#ref-tc
DEFAULT_BETA = 0.5  # weight on missing zones: paper Supp. Mat. F (w_2 = 0.5); docs/sources.md#ref-tc
DEFAULT_UNKNOWN_BELOW = 0.5  # paper Sec. 4 and Supp. Mat. F (s_m < 0.5 -> unknown); ref. 8.1
DEFAULT_MIN_ZONES = 2  # docs/sources.md#ref-tc: fewer than 2 distinct zones in contact -> 'None'
TIE_TOLERANCE = 1e-12  # ours: scores of zone counts <= 22 that differ, differ by > 1e-5

ZoneSet = Iterable[int]


def _check_weight(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return value


def _zone_set(zones: ZoneSet, what: str) -> frozenset[int]:
    """Distinct zone indices of ``zones`` (ints >= 0, numpy arrays allowed), 0 included."""
    if isinstance(zones, (str, bytes)):
        raise ValueError(f"{what} must be an iterable of zone indices, got {zones!r}")
    if isinstance(zones, np.ndarray):
        zones = zones.ravel().tolist()
    result = set()
    for zone in zones:
        if isinstance(zone, bool):
            raise ValueError(f"{what}: zone indices are integers >= 0, got {zone!r}")
        try:
            index = int(zone)
        except (TypeError, ValueError):
            raise ValueError(f"{what}: zone indices are integers >= 0, got {zone!r}") from None
        if index != zone or index < 0:
            raise ValueError(f"{what}: zone indices are integers >= 0, got {zone!r}")
        result.add(index)
    return frozenset(result)


def tversky(
    achieved: ZoneSet,
    template: ZoneSet,
    alpha: float = DEFAULT_ALPHA,
    beta: float = DEFAULT_BETA,
) -> float:
    """Asymmetric Tversky similarity of an achieved zone set to a template.

    s = |A & T| / (|A & T| + alpha |A - T| + beta |T - A|). Both sets are taken as given
    (zone 0 is not special here; :func:`classify` drops it). The score is 0.0 whenever the
    intersection is empty, which includes the case A | T empty (0 / 0 is defined as 0.0: an
    empty grasp matches nothing) and alpha = beta = 0 with disjoint sets.

    Args:
        achieved: zones A the grasp touches.
        template: zones T the topology requires.
        alpha: weight on extra zones |A - T| (>= 0).
        beta: weight on missing zones |T - A| (>= 0).

    Returns:
        The score in [0, 1]; 1.0 iff A == T (for alpha, beta > 0) and A is not empty.

    Raises:
        ValueError: for negative or non-finite weights, or zones that are not integers >= 0.
    """
    alpha = _check_weight("alpha", alpha)
    beta = _check_weight("beta", beta)
    a = _zone_set(achieved, "achieved")
    t = _zone_set(template, "template")
    return _score(float(len(a & t)), float(len(a - t)), float(len(t - a)), alpha, beta)


def _score(inter, extra, missing, alpha: float, beta: float):
    """Elementwise Tversky score from counts (floats or float arrays); 0 where inter == 0.

    The single formula shared by :func:`tversky` and :func:`classify_batch`, so that both
    give bit-identical scores.
    """
    inter = np.asarray(inter, dtype=np.float64)
    extra = np.asarray(extra, dtype=np.float64)
    missing = np.asarray(missing, dtype=np.float64)
    denominator = inter + alpha * extra + beta * missing
    safe = np.where(inter > 0.0, denominator, 1.0)
    scores = np.where(inter > 0.0, inter / safe, 0.0)
    return float(scores) if scores.ndim == 0 else scores


@dataclass(frozen=True)
class TopologyConfig:
    """Parameters of :func:`classify`.

    Attributes:
        alpha: weight on extra zones (touched, not required); finite, >= 0.
        beta: weight on missing zones (required, not touched); finite, >= 0.
        unknown_below: a best score strictly below it gives :data:`UNKNOWN`; in [0, 1].
        min_zones: fewer distinct touched zones (zone 0 not counted) give :data:`NONE`;
            an integer >= 1.
    """

    alpha: float = DEFAULT_ALPHA
    beta: float = DEFAULT_BETA
    unknown_below: float = DEFAULT_UNKNOWN_BELOW
    min_zones: int = DEFAULT_MIN_ZONES

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", _check_weight("alpha", self.alpha))
        object.__setattr__(self, "beta", _check_weight("beta", self.beta))
        threshold = self.unknown_below
        if (
            isinstance(threshold, bool)
            or not isinstance(threshold, (int, float, np.integer, np.floating))
            or not 0.0 <= float(threshold) <= 1.0
        ):
            raise ValueError(f"unknown_below must be a number in [0, 1], got {threshold!r}")
        object.__setattr__(self, "unknown_below", float(threshold))
        min_zones = self.min_zones
        if (
            isinstance(min_zones, bool)
            or not isinstance(min_zones, (int, np.integer))
            or int(min_zones) < 1
        ):
            raise ValueError(f"min_zones must be an integer >= 1, got {min_zones!r}")
        object.__setattr__(self, "min_zones", int(min_zones))


@dataclass(frozen=True)
class TopologyResult:
    """The classification of one achieved zone set.

    Attributes:
        label: a template id of the library, :data:`UNKNOWN` or :data:`NONE`.
        score: the best template score (reported whatever the label; 0.0 for an empty set).
        ties: when ``label`` is a template, every template sharing the best score (within
            1e-12) in library order, ``label`` first; empty for :data:`UNKNOWN` and
            :data:`NONE` (the nearest templates are then readable from ``scores``), so that a
            metric weighing each tie 1/len(ties) never credits a rejected grasp.
        scores: template id -> score, in library order (read-only).
        n_zones: number of distinct touched zones, zone 0 not counted.
    """

    label: str
    score: float
    ties: tuple[str, ...]
    scores: Mapping[str, float]
    n_zones: int

    @property
    def matched(self) -> bool:
        """Whether the label is a template (neither :data:`UNKNOWN` nor :data:`NONE`)."""
        return self.label not in (UNKNOWN, NONE)


def _library_matrix(
    library: Mapping[str, ZoneSet],
) -> tuple[tuple[str, ...], list[frozenset[int]]]:
    if not isinstance(library, Mapping) or len(library) == 0:
        raise ValueError(
            "library must be a non-empty mapping topology id -> zones (e.g. hand.library), "
            f"got {library!r}"
        )
    ids = tuple(str(k) for k in library)
    for reserved in (UNKNOWN, NONE):
        if reserved in ids:
            raise ValueError(f"library uses the reserved label {reserved!r} as a template id")
    templates = [_zone_set(zones, f"library[{k!r}]") - {0} for k, zones in library.items()]
    return ids, templates


def _classify_many(
    zone_sets: Sequence[frozenset[int]],
    ids: tuple[str, ...],
    templates: list[frozenset[int]],
    config: TopologyConfig,
) -> list[TopologyResult]:
    n_columns = 1 + max([0, *(max(t, default=0) for t in templates),
                         *(max(a, default=0) for a in zone_sets)])
    template_mask = np.zeros((len(templates), n_columns), dtype=np.float64)  # (M, Z)
    for m, zones in enumerate(templates):
        template_mask[m, list(zones)] = 1.0
    achieved_mask = np.zeros((len(zone_sets), n_columns), dtype=np.float64)  # (N, Z)
    for n, zones in enumerate(zone_sets):
        achieved_mask[n, list(zones)] = 1.0
    inter = achieved_mask @ template_mask.T  # (N, M), exact small integers
    extra = achieved_mask.sum(axis=1, keepdims=True) - inter
    missing = template_mask.sum(axis=1)[None, :] - inter
    scores = np.atleast_2d(_score(inter, extra, missing, config.alpha, config.beta))

    results = []
    for n, zones in enumerate(zone_sets):
        row = scores[n]
        best = float(row.max())
        score_map = MappingProxyType({k: float(s) for k, s in zip(ids, row)})
        n_zones = len(zones)
        if n_zones < config.min_zones:
            label, ties = NONE, ()
        elif best < config.unknown_below:
            label, ties = UNKNOWN, ()
        else:
            ties = tuple(k for k, s in zip(ids, row) if best - s <= TIE_TOLERANCE)
            label = ties[0]
        results.append(TopologyResult(label, best, ties, score_map, n_zones))
    return results


def classify(
    achieved_zones: ZoneSet,
    library: Mapping[str, ZoneSet],
    config: TopologyConfig = TopologyConfig(),
) -> TopologyResult:
    """The template an achieved zone set matches best.

    Args:
        achieved_zones: zone indices the grasp touches, any iterable of ints or an int array
            of any shape (e.g. per-contact zones); repeats are merged and 0 (no zone) ignored.
        library: topology id -> zones of its template, e.g. ``hand.library``; its iteration
            order breaks ties.
        config: weights and thresholds.

    Returns:
        A :class:`TopologyResult`: label :data:`NONE` if fewer than ``config.min_zones``
        zones touch, else :data:`UNKNOWN` if the best score is below
        ``config.unknown_below``, else the first best-scoring template.

    Raises:
        ValueError: for an empty library, a template id "unknown"/"none", or zones that are
            not integers >= 0.
    """
    return classify_batch([achieved_zones], library, config)[0]


def classify_batch(
    achieved_zone_sets: Sequence[ZoneSet],
    library: Mapping[str, ZoneSet],
    config: TopologyConfig = TopologyConfig(),
) -> list[TopologyResult]:
    """:func:`classify` for many grasps at once (one (N, M) score matrix).

    Args:
        achieved_zone_sets: N zone iterables (or int arrays), as in :func:`classify`.
        library: topology id -> template zones.
        config: weights and thresholds.

    Returns:
        N results, in input order; identical to classifying each set alone.
    """
    if isinstance(achieved_zone_sets, (str, bytes)) or not isinstance(
        achieved_zone_sets, (Sequence, np.ndarray)
    ):
        raise ValueError(
            "achieved_zone_sets must be a sequence of zone iterables, "
            f"got {type(achieved_zone_sets).__name__}"
        )
    if not isinstance(config, TopologyConfig):
        raise ValueError(f"config must be a TopologyConfig, got {config!r}")
    ids, templates = _library_matrix(library)
    zone_sets = [
        _zone_set(zones, f"achieved_zone_sets[{i}]") - {0}
        for i, zones in enumerate(achieved_zone_sets)
    ]
    if not zone_sets:
        return []
    return _classify_many(zone_sets, ids, templates, config)

