from __future__ import annotations

import pytest

from cotograsp_gym import taxonomy
from cotograsp_gym.errors import UnknownTopologyError


def test_indices_are_stable_and_ids_match_numbers():
    table = taxonomy.topologies()
    assert list(table) == [f"m{k}" for k in range(1, 22)]
    assert [t.index for t in table.values()] == list(range(21))


def test_feix_round_trip_covers_all_33_types():
    inverse = taxonomy.feix_to_topology()
    assert sorted(inverse) == list(range(1, 34))
    for topology in taxonomy.topologies().values():
        for number in topology.feix:
            assert taxonomy.topology_of_feix(number) is topology
    for number, topology_id in inverse.items():
        assert number in taxonomy.get_topology(topology_id).feix


def test_paper_groups_and_derived_groups():
    # The paper's Table 3 names these six explicitly.
    paper = {"m13": "Power", "m18": "Power", "m21": "Power", "m2": "Precision",
             "m6": "Precision", "m11": "Object-Specific"}
    for topology in taxonomy.topologies().values():
        if topology.id in paper:
            assert topology.group == paper[topology.id]
            assert topology.group_source == "paper Table 3"
        else:
            assert topology.group_source == "Feix class"
            assert topology.group == taxonomy.derived_group(topology)
    groups = {t.group for t in taxonomy.topologies().values()}
    assert groups == set(taxonomy.FUNCTIONAL_GROUPS)


def test_names_come_from_feix_types():
    assert taxonomy.get_topology("m4").name == "Prismatic 2 Finger / Tripod"
    assert taxonomy.get_topology("M3").name == "Palmar Pinch / Tip Pinch"
    assert taxonomy.get_topology(20).id == "m21"


def test_unknown_topology_lists_choices_and_suggests():
    with pytest.raises(UnknownTopologyError) as info:
        taxonomy.get_topology("m22")
    message = str(info.value)
    assert "'m22'" in message and "m1" in message and "m21" in message
    assert "did you mean" in message
    with pytest.raises(KeyError):  # still a KeyError for generic handlers
        taxonomy.get_topology("tripod")
    with pytest.raises(taxonomy.UnknownFeixTypeError, match="34"):
        taxonomy.topology_of_feix(34)
