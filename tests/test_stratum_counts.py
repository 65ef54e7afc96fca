"""The per-stratum counts the metrics and their bootstrap share (cotograsp_gym.stratum_counts),
on hand-made records with answers worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cotograsp_gym import metrics as M
from cotograsp_gym import stratum_counts as C
from tests.test_metrics import rec


def counts_of(records) -> C.StratumCounts:
    return C.StratumCounts.from_frame(M.as_frame(records))


def four_records():
    """m1: a success in type and a failure; m4: a success labelled m1/m4 (tied); one
    unconditioned success labelled unknown. Convexities 0.3 (low), 0.95 (high), NaN."""
    return [
        rec("m1", True, "m1", convexity=0.3),
        rec("m1", False, convexity=0.95),
        rec("m4", True, "m1", ties=["m4"], convexity=0.95),
        rec(None, True, "unknown", convexity=None),
    ]


def test_strata_are_topology_by_convexity_class_in_topology_order():
    counts = counts_of(four_records())
    assert list(zip(counts.topology, counts.klass)) == [
        ("m1", "low"), ("m1", "high"), ("m4", "high"), (C.NO_TOPOLOGY, "unknown")]
    assert counts.topologies == ["m1", "m4"]
    assert [len(s) for s in counts.strata] == [1, 1, 1, 1]


def test_statistics_at_the_records_have_the_hand_worked_values():
    counts = counts_of(four_records())
    sums = counts.sums()
    value = {name: float(f(counts, sums)[0]) for name, f in C.STATISTICS.items()}
    assert value["SR"] == pytest.approx(3 / 4)
    assert value["SR_avg_topo"] == pytest.approx((1 / 2 + 1) / 2)
    assert value["TC"] == pytest.approx((1 / 2 + 0) / 2)  # the m4 success is labelled m1
    assert value["TC_paper"] == pytest.approx((1 + 0) / 2)
    # post label weights: m1 1 + 1/2 (the tie), m4 1/2; unknown is left out of the entropy
    p = np.array([0.75, 0.25])
    assert value["H_TC"] == pytest.approx(float(-(p * np.log(p)).sum() / math.log(21)))
    assert value["power_share"] == pytest.approx(0.0)  # m1 and m4 are not Power topologies
    assert value["sr_low"] == pytest.approx(1.0)
    assert value["sr_high"] == pytest.approx(1 / 2)
    assert value["sr_retained"] == pytest.approx(2.0)


def test_a_batch_of_sums_gives_each_draw_its_own_value():
    """The same function serves B = 1 (the metric) and B resamples (the bootstrap)."""
    records = four_records()
    counts = counts_of(records)
    doubled = counts.sums() * np.array([1.0, 2.0])[:, None, None]  # a second draw: each record twice
    for name, function in C.STATISTICS.items():
        values = function(counts, doubled)
        single = function(counts, counts.sums())[0]
        assert values.shape == (2,)
        assert (math.isnan(single) and np.isnan(values).all()) or np.allclose(values, single), name


def test_metrics_are_computed_through_the_counts():
    records = four_records()
    counts = counts_of(records)
    assert M.success_rate(records) == float(C.success_rate(counts, counts.sums())[0])
    assert M.h_tc(records) == float(C.h_tc(counts, counts.sums())[0])
    assert M.effective_distribution(records).to_dict() == {"m1": 1.5, "m4": 0.5, "unknown": 1.0}


def test_mixed_library_sizes_fail_only_where_an_entropy_needs_them():
    records = [rec("m1", True, hand="shadow"), rec("m1", True, hand="allegro")]
    counts = counts_of(records)
    assert float(C.success_rate(counts, counts.sums())[0]) == 1.0
    with pytest.raises(ValueError, match="mix library sizes"):
        C.h_tc(counts, counts.sums())


def test_no_records_give_nan_not_an_error():
    counts = counts_of([])
    for name, function in C.STATISTICS.items():
        assert np.isnan(function(counts, counts.sums())).all(), name
