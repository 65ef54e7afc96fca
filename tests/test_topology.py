from __future__ import annotations

import numpy as np
import pytest

from cotograsp_gym import topology
from cotograsp_gym.hands import load_hand
from cotograsp_gym.topology import (
    NONE,
    UNKNOWN,
    TopologyConfig,
    TopologyResult,
    classify,
    classify_batch,
    tversky,
)


def _random_sets(rng: np.random.Generator, n_zones: int = 22):
    a = set(rng.choice(np.arange(1, n_zones + 1), size=rng.integers(0, 10), replace=False).tolist())
    b = set(rng.choice(np.arange(1, n_zones + 1), size=rng.integers(0, 10), replace=False).tolist())
    return a, b


def test_alpha_beta_one_is_jaccard_and_half_is_dice():
    rng = np.random.default_rng(0)
    for _ in range(500):
        a, b = _random_sets(rng)
        union = a | b
        jaccard = len(a & b) / len(union) if union else 0.0
        dice = 2 * len(a & b) / (len(a) + len(b)) if union else 0.0
        assert tversky(a, b, alpha=1.0, beta=1.0) == pytest.approx(jaccard, abs=1e-12)
        assert tversky(a, b, alpha=0.5, beta=0.5) == pytest.approx(dice, abs=1e-12)


def test_default_weights_are_the_papers_and_asymmetric():
    assert (topology.DEFAULT_ALPHA, topology.DEFAULT_BETA) == (2.0, 0.5)
    template = {10, 11, 22}
    # one extra zone costs 2.0, one missing zone costs 0.5
    assert tversky({10, 11, 22, 14}, template) == pytest.approx(3 / (3 + 2.0))
    assert tversky({10, 11}, template) == pytest.approx(2 / (2 + 0.5))
    # alpha weighs achieved-but-not-required zones: swapping the arguments changes the score
    assert tversky({10, 11, 22, 14}, template) < tversky(template, {10, 11, 22, 14})


def test_identical_disjoint_and_empty():
    rng = np.random.default_rng(1)
    for _ in range(100):
        a, _ = _random_sets(rng)
        if a:
            assert tversky(a, a) == 1.0
    assert tversky({1, 2}, {3, 4}) == 0.0
    assert tversky(set(), {3, 4}) == 0.0
    assert tversky({1, 2}, set()) == 0.0
    assert tversky(set(), set()) == 0.0  # empty union: defined as 0.0
    assert tversky({1, 2}, {3}, alpha=0.0, beta=0.0) == 0.0  # 0 / 0 with disjoint sets
    assert tversky(np.array([1, 2, 2]), (2, 1)) == 1.0  # arrays and repeats


def test_tversky_rejects_bad_input():
    with pytest.raises(ValueError, match="alpha"):
        tversky({1}, {1}, alpha=-1.0)
    with pytest.raises(ValueError, match="beta"):
        tversky({1}, {1}, beta=float("nan"))
    with pytest.raises(ValueError, match="integers >= 0"):
        tversky({1.5}, {1})
    with pytest.raises(ValueError, match="integers >= 0"):
        tversky({-1}, {1})


LIBRARY = {"a": (1, 2, 3), "b": (3, 4, 5), "c": (1, 2, 3, 4)}


def test_classify_best_unknown_and_none():
    result = classify({1, 2, 3}, LIBRARY)
    assert isinstance(result, TopologyResult)
    assert result.label == "a" and result.score == 1.0 and result.ties == ("a",)
    assert result.matched and result.n_zones == 3
    assert list(result.scores) == ["a", "b", "c"]
    assert result.scores["c"] == pytest.approx(3 / 3.5)

    unknown = classify({1, 6, 7, 8}, LIBRARY)  # best: a and c at 1 / (1 + 6 + 1) or less
    assert unknown.label == UNKNOWN and unknown.score < 0.5
    assert unknown.ties == () and not unknown.matched

    none = classify({3}, LIBRARY)
    assert none.label == NONE and none.n_zones == 1 and none.ties == ()
    assert classify([], LIBRARY).label == NONE
    assert classify([], LIBRARY).score == 0.0


def test_zone_zero_is_ignored():
    # zone 0 (no zone) neither counts towards min_zones nor as an extra zone
    assert classify([0, 3], LIBRARY).label == NONE
    result = classify(np.array([[0, 1], [2, 3]]), LIBRARY)
    assert result.label == "a" and result.score == 1.0 and result.n_zones == 3


def test_threshold_is_inclusive():
    # score exactly 0.5 is kept, just below is unknown
    assert classify({1, 2}, {"t": (1, 2, 3, 4, 5, 6)}, TopologyConfig(beta=0.5)).score == 0.5
    assert classify({1, 2}, {"t": (1, 2, 3, 4, 5, 6)}).label == "t"
    assert classify({1, 2}, {"t": (1, 2, 3, 4, 5, 6, 7)}).label == UNKNOWN


def test_ties_are_reported_in_library_order():
    library = {"x": (1, 2, 3), "y": (1, 2, 4), "z": (1, 5, 6)}
    result = classify({1, 2}, library)
    assert result.ties == ("x", "y") and result.label == "x"
    reordered = classify({1, 2}, {"y": (1, 2, 4), "x": (1, 2, 3), "z": (1, 5, 6)})
    assert reordered.ties == ("y", "x") and reordered.label == "y"


def test_real_shadow_tie():
    # m4 and m8 differ in one zone each (14 vs 13); touching both gives each one extra zone
    hand = load_hand("shadow")
    result = classify({10, 11, 13, 14, 15, 22}, hand.library)
    assert result.ties == ("m4", "m8") and result.label == "m4"
    assert result.score == pytest.approx(5 / 7)


@pytest.mark.parametrize("hand_id", ["shadow", "allegro"])
def test_every_template_is_classified_as_itself(hand_id):
    """Achieving a template exactly recovers it, alone (no tie), on the real library.

    Finding: this holds for every template of both hands. A score of 1.0 needs zero extra
    and zero missing zones, i.e. the same set, and no two templates of a library are equal;
    the closest runner-ups are supersets of the template (Shadow m14 -> m16 0.968, m20 ->
    m21 0.927, m5 -> m6 0.923, m4 -> m5 0.909, m18 -> m19 0.909), each missing zone costing
    only beta = 0.5.
    """
    hand = load_hand(hand_id)  # a broken hand folder fails here, it is not skipped
    for topology_id in hand.topology_ids:
        result = classify(hand.template_zones(topology_id), hand.library)
        assert result.label == topology_id
        assert result.ties == (topology_id,)
        assert result.score == 1.0
        runner_up = max(s for k, s in result.scores.items() if k != topology_id)
        assert runner_up < 1.0 - 1e-3


def _reference_classify(zones, library, config: TopologyConfig | None = None) -> tuple[str, tuple[str, ...], dict]:
    """The classification rule written out from its definition, one template at a time with
    the scalar :func:`tversky` (no score matrix), to check :func:`classify_batch` against."""
    config = config or TopologyConfig()
    achieved = set(zones) - {0}
    scores = {k: tversky(achieved, t, config.alpha, config.beta) for k, t in library.items()}
    best = max(scores.values())
    if len(achieved) < config.min_zones:
        return NONE, (), scores
    if best < config.unknown_below:
        return UNKNOWN, (), scores
    ties = tuple(k for k, score in scores.items() if best - score <= 1e-12)
    return ties[0], ties, scores


def test_batch_matches_the_rule_and_each_set_alone():
    hand = load_hand("shadow")
    rng = np.random.default_rng(2)
    sets = [rng.choice(np.arange(0, 23), size=rng.integers(0, 12)).tolist() for _ in range(200)]
    sets += [list(hand.template_zones(t)) for t in hand.topology_ids]
    batch = classify_batch(sets, hand.library)
    assert len(batch) == len(sets)
    kinds = set()
    for zones, result in zip(sets, batch):
        label, ties, scores = _reference_classify(zones, hand.library)
        assert (result.label, result.ties) == (label, ties), zones
        assert dict(result.scores) == scores  # bit-identical to the scalar score
        assert result.score == max(scores.values())
        assert result.n_zones == len(set(zones) - {0})
        kinds.add(label if label in (NONE, UNKNOWN) else "template")
        # a set's result does not depend on the other sets of its batch (the zone columns)
        assert classify_batch([zones, [22]], hand.library)[0] == result
    assert kinds == {NONE, UNKNOWN, "template"}  # the random sets reach every branch
    assert classify_batch([], hand.library) == []


def test_config_weights_change_the_result():
    # a lower alpha forgives extra zones: {1, 2, 3, 6, 7} matches "a" only with alpha = 0.5
    assert classify({1, 2, 3, 6, 7}, LIBRARY).label == UNKNOWN
    assert classify({1, 2, 3, 6, 7}, LIBRARY, TopologyConfig(alpha=0.5)).label == "a"
    assert classify({3, 4}, LIBRARY, TopologyConfig(min_zones=3)).label == NONE
    assert classify({1, 7}, LIBRARY, TopologyConfig(unknown_below=0.0)).label == "a"


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"alpha": -0.1}, "alpha"),
        ({"alpha": float("inf")}, "alpha"),
        ({"beta": -1}, "beta"),
        ({"beta": "0.5"}, "beta"),
        ({"unknown_below": 1.5}, "unknown_below"),
        ({"unknown_below": -0.1}, "unknown_below"),
        ({"unknown_below": float("nan")}, "unknown_below"),
        ({"min_zones": 0}, "min_zones"),
        ({"min_zones": 2.5}, "min_zones"),
        ({"min_zones": True}, "min_zones"),
    ],
)
def test_config_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        TopologyConfig(**kwargs)


def test_config_defaults_and_frozen():
    config = TopologyConfig()
    assert (config.alpha, config.beta, config.unknown_below, config.min_zones) == (2.0, 0.5, 0.5, 2)
    with pytest.raises(AttributeError):
        config.alpha = 1.0  # type: ignore[misc]


def test_bad_library_and_zones():
    with pytest.raises(ValueError, match="library"):
        classify({1, 2}, {})
    with pytest.raises(ValueError, match="reserved"):
        classify({1, 2}, {"unknown": (1, 2)})
    with pytest.raises(ValueError, match="achieved_zone_sets\\[1\\]"):
        classify_batch([{1, 2}, {"x"}], LIBRARY)
    with pytest.raises(ValueError, match="sequence"):
        classify_batch({1, 2}, LIBRARY)
