"""The plain records a hand folder declares, as :class:`~cotograsp_gym.hands.spec.HandSpec`
holds them: Gonzalez zones (:class:`Zone`), the half-space rules that label collision surfaces
(:class:`HalfSpaceRule`), the planning facts of ``planning.toml`` (:class:`PlanningFacts`) and
Dexonomy-style type templates (:class:`TypeTemplate`). No MuJoCo.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import (
    HandDataError,
)


@dataclass(frozen=True, eq=False)
class TypeTemplate:
    """One annotated type template (Dexonomy's grasp-type representation, see
    docs/sources.md#dexonomy-templates) of one topology on one hand.

    Attributes:
        topology: topology id ("m4").
        joints_rad: (J,) joint vector in the hand's joint order.
        contact_bodies: (C,) body name of each annotated contact (as in the handprint).
        contact_zones: (C,) zone the contact lies in (one of the topology's zones).
        contact_points_body_m: (C, 3) contact points in their body frames.
        contact_normals_body: (C, 3) unit outward hand-surface normals in their body frames.
        required_groups: body groups; within each group at least one annotated body must
            touch the object (one group per digit, one for the palm).
        object_centre_m: (3,) palm-frame centre of the virtual sphere the template was fitted
            around (the generator's stand-in object).
        object_radius_m: radius of that sphere.
    """

    topology: str
    joints_rad: NDArray[np.float64]
    contact_bodies: tuple[str, ...]
    contact_zones: NDArray[np.int64]
    contact_points_body_m: NDArray[np.float64]
    contact_normals_body: NDArray[np.float64]
    required_groups: tuple[tuple[str, ...], ...]
    object_centre_m: NDArray[np.float64]
    object_radius_m: float

    @property
    def n_contacts(self) -> int:
        return len(self.contact_bodies)


@dataclass(frozen=True)
class Zone:
    """One Gonzalez contact zone of a hand (index 1..n; 0 means no zone)."""

    index: int
    name: str
    description: str


@dataclass(frozen=True, eq=False)
class PlanningFacts:
    """What the planners need to know about a hand (``hands/<id>/planning.toml``).

    Attributes:
        palm_zones: Gonzalez's palm zones (the DFC "digits" candidates leave them out).
        palm_offset_m: how far outside the object's convex hull palm poses put the palm
            anchor point (docs/sources.md#ref-palm-pose-sampling).
        distal_centre_m: (3,) centre of the ball truncating a distal sub-workspace, palm frame
            (docs/sources.md#ref-pose-sampling).
        distal_radius_m: that ball's radius.
        distal_min_height_m: the lowest height along the finger axis a distal sub-workspace keeps.
        dfc_self_penetration_weight: DexGraspNet's w_spen for this hand.
        dfc_starting_temperature: DexGraspNet's annealing T_0 for this hand.
    """

    palm_zones: frozenset[int]
    palm_offset_m: float
    distal_centre_m: NDArray[np.float64]
    distal_radius_m: float
    distal_min_height_m: float
    dfc_self_penetration_weight: float
    dfc_starting_temperature: float


def _planning_facts(data: Mapping[str, Any], zone_indices: set[int], source: str) -> PlanningFacts:
    try:
        facts = PlanningFacts(
            palm_zones=frozenset(int(z) for z in data["palm_zones"]),
            palm_offset_m=float(data["palm_offset_m"]),
            distal_centre_m=np.asarray(data["distal_filter"]["centre_m"], dtype=np.float64),
            distal_radius_m=float(data["distal_filter"]["radius_m"]),
            distal_min_height_m=float(data["distal_filter"]["min_height_m"]),
            dfc_self_penetration_weight=float(data["dfc"]["self_penetration_weight"]),
            dfc_starting_temperature=float(data["dfc"]["starting_temperature"]),
        )
    except (KeyError, TypeError, ValueError) as error:
        raise HandDataError(f"{source}: missing or malformed entry ({error})") from error
    if facts.distal_centre_m.shape != (3,) or not facts.palm_zones <= zone_indices:
        raise HandDataError(f"{source}: distal_filter.centre_m must be 3 numbers and palm_zones defined zones")
    return facts


@dataclass(frozen=True)
class HalfSpaceRule:
    """Points of ``bodies`` where every row [a, b, c, d] of ``where`` gives a.x + d >= 0.

    Attributes:
        bodies: body names the rule applies to.
        where: (K, 4) half-space rows in body-local metres; K = 0 matches every point.
        zone: the zone a labelling rule assigns; None for a palmar-side filter.
    """

    bodies: tuple[str, ...]
    where: NDArray[np.float64]
    zone: int | None = None

    def matches(self, points_body_m: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N, 3) body-local points -> (N,) bool."""
        if len(self.where) == 0:
            return np.ones(len(points_body_m), dtype=bool)
        values = points_body_m @ self.where[:, :3].T + self.where[:, 3]
        return np.all(values >= 0.0, axis=1)


def _rules(entries: Sequence[Mapping[str, Any]], *, zoned: bool, source: str) -> tuple[HalfSpaceRule, ...]:
    rules = []
    for entry in entries:
        where = np.asarray(entry.get("where", []), dtype=np.float64).reshape(-1, 4)
        if not entry.get("bodies"):
            raise HandDataError(f"{source}: a rule without bodies: {entry}")
        rules.append(
            HalfSpaceRule(
                bodies=tuple(entry["bodies"]),
                where=where,
                zone=int(entry["zone"]) if zoned else None,
            )
        )
    return tuple(rules)
