"""The 21 contact topologies M1..M21 (Gonzalez haptic taxonomy) and their Feix mapping.

Data lives in ``cotograsp_gym/data/topologies.toml`` and ``feix.toml``. Indices are explicit
fields of the data, never derived from file or dict order; the Feix -> topology map is the
computed inverse of the topology -> Feix map. Which zones a topology touches depends on the
hand: that per-hand library lives in ``hands/<hand>/topologies.toml`` (see
:mod:`cotograsp_gym.hands.spec`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from types import MappingProxyType
from typing import Literal

from cotograsp_gym._toml import load_toml
from cotograsp_gym.errors import HandDataError, UnknownFeixTypeError, UnknownTopologyError
from cotograsp_gym.paths import data_dir

FunctionalGroup = Literal["Power", "Precision", "Object-Specific"]
FUNCTIONAL_GROUPS: tuple[FunctionalGroup, ...] = ("Power", "Precision", "Object-Specific")
FEIX_CLASS_TO_GROUP: dict[str, FunctionalGroup] = {
    "power": "Power",
    "precision": "Precision",
    "intermediate": "Object-Specific",
}
N_TOPOLOGIES = 21  # Gonzalez et al. 2014: 21 contact topologies


@dataclass(frozen=True)
class FeixType:
    """One grasp type of the Feix GRASP taxonomy."""

    number: int
    name: str
    feix_class: str  # "power" | "intermediate" | "precision"
    opposition: str  # "palm" | "pad" | "side"
    thumb: str  # "abducted" | "adducted"


@dataclass(frozen=True)
class Topology:
    """One contact topology M1..M21.

    Attributes:
        id: "m1".."m21", as in the paper.
        index: stable integer index 0..20 over the full taxonomy.
        name: readable name, the names of its Feix types joined by " / ".
        feix: numbers of the Feix types it stands for.
        group: functional group (Power, Precision or Object-Specific).
        group_source: "paper Table 3" or "Feix class" (how the group was chosen).
        palm: whether the template involves a palm zone.
    """

    id: str
    index: int
    name: str
    feix: tuple[int, ...]
    group: FunctionalGroup
    group_source: str
    palm: bool


@lru_cache(maxsize=1)
def feix_types() -> MappingProxyType[int, FeixType]:
    """The 33 Feix types by number."""
    raw = load_toml(data_dir() / "feix.toml")["feix"]
    types = {
        int(number): FeixType(
            number=int(number),
            name=entry["name"],
            feix_class=entry["class"],
            opposition=entry["opposition"],
            thumb=entry["thumb"],
        )
        for number, entry in raw.items()
    }
    return MappingProxyType(dict(sorted(types.items())))


@lru_cache(maxsize=1)
def topologies() -> MappingProxyType[str, Topology]:
    """All 21 topologies by id, ordered by index."""
    raw = load_toml(data_dir() / "topologies.toml")["topology"]
    feix = feix_types()
    result: dict[str, Topology] = {}
    for topology_id, entry in raw.items():
        numbers = tuple(int(n) for n in entry["feix"])
        unknown = [n for n in numbers if n not in feix]
        if unknown:
            raise HandDataError(f"topology {topology_id} maps to unknown Feix types {unknown}")
        group = entry["group"]
        if group not in FUNCTIONAL_GROUPS:
            raise HandDataError(f"topology {topology_id}: group {group!r} not in {FUNCTIONAL_GROUPS}")
        result[topology_id] = Topology(
            id=topology_id,
            index=int(entry["index"]),
            name=" / ".join(feix[n].name for n in numbers),
            feix=numbers,
            group=group,
            group_source=entry["group_source"],
            palm=bool(entry["palm"]),
        )
    ordered = sorted(result.values(), key=lambda t: t.index)
    if [t.index for t in ordered] != list(range(N_TOPOLOGIES)):
        raise HandDataError("topology indices must be exactly 0..20")
    return MappingProxyType({t.id: t for t in ordered})


def topology_ids() -> tuple[str, ...]:
    """("m1", ..., "m21") in index order."""
    return tuple(topologies())


def get_topology(topology: str | int) -> Topology:
    """A topology by id ("m4", case-insensitive) or by index (3).

    Raises:
        UnknownTopologyError: listing the valid ids, with a close match.
    """
    table = topologies()
    if isinstance(topology, (int,)) and not isinstance(topology, bool):
        for t in table.values():
            if t.index == topology:
                return t
        raise UnknownTopologyError(topology, [str(t.index) for t in table.values()])
    key = str(topology).strip().lower()
    if key not in table:
        raise UnknownTopologyError(topology, table)
    return table[key]


@lru_cache(maxsize=1)
def feix_to_topology() -> MappingProxyType[int, str]:
    """Feix type number -> topology id: the computed inverse of ``Topology.feix``.

    Raises:
        HandDataError: if a Feix type is claimed by two topologies or by none.
    """
    inverse: dict[int, str] = {}
    for t in topologies().values():
        for number in t.feix:
            if number in inverse:
                raise HandDataError(f"Feix type {number} maps to both {inverse[number]} and {t.id}")
            inverse[number] = t.id
    missing = sorted(set(feix_types()) - set(inverse))
    if missing:
        raise HandDataError(f"Feix types {missing} map to no topology")
    return MappingProxyType(dict(sorted(inverse.items())))


def topology_of_feix(number: int) -> Topology:
    """The topology a Feix grasp type maps to (e.g. 14 Tripod -> m4)."""
    inverse = feix_to_topology()
    if number not in inverse:
        raise UnknownFeixTypeError(number, [str(n) for n in inverse])
    return topologies()[inverse[number]]


def derived_group(topology: Topology) -> FunctionalGroup | None:
    """The group implied by the Feix classes of the topology's types (None if they disagree)."""
    groups = {FEIX_CLASS_TO_GROUP[feix_types()[n].feix_class] for n in topology.feix}
    return groups.pop() if len(groups) == 1 else None
