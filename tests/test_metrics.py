"""Metric unit tests on hand-made episode records with known answers."""

from __future__ import annotations

import math
import sys

import numpy as np
import pandas as pd
import pytest

from cotograsp_gym import metrics as M

IDS = [f"m{i}" for i in range(1, 22)]


def rec(
    topology: str | None = "m1",
    success: bool = True,
    label: str | None = None,
    *,
    planner: str = "p",
    hand: str = "shadow",
    obj: str = "o1",
    ties: list[str] | None = None,
    label_pre: str | None = None,
    status: str = "ok",
    convexity: float | None = None,
    grasp: dict | None = None,
    time_s: float | None = None,
    key: str | None = None,
    **extra,
) -> dict:
    """One episode record; the post label defaults to the requested topology."""
    label = (topology or "m21") if label is None else label
    label_pre = label if label_pre is None else label_pre
    rec.counter += 1
    ok = status == "ok"
    return {
        "episode_key": key or f"k{rec.counter:06d}",
        "planner": planner,
        "conditioned": topology is not None,
        "hand": hand,
        "n_templates": 21 if hand == "shadow" else 20,
        "object": obj,
        "object_convexity": convexity,
        "requested_topology": topology,
        "group": None,
        "attempt": 0,
        "seed": 0,
        "status": status,
        "error": None if ok else "boom",
        "is_success": bool(success and ok),
        "failure_reason": None if success else "dropped",
        "topology_label": label,
        "topology_ties": ties or [],
        "topology_label_pre": label_pre,
        "topology_match": bool(success and ok and label == topology),
        "topology_match_pre": label_pre == topology,
        "tversky": 1.0,
        "achieved_zones": [],
        "achieved_zones_pre": [],
        "displacement_m": 0.0,
        "rotation_rad": 0.0,
        "penetration_m": 0.0,
        "grasp": grasp,
        "planner_time_s": time_s,
        "sim_time_s": 0.1,
        "protocol": "paper",
        **extra,
    }


rec.counter = 0


def rot_z(angle: float) -> list[list[float]]:
    c, s = math.cos(angle), math.sin(angle)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def grasp(angle: float = 0.0, t=(0.0, 0.0, 0.0), q=(0.0, 0.0)) -> dict:
    return {"rotation": rot_z(angle), "translation_m": list(t), "joint_angles_rad": list(q)}


# --------------------------------------------------------------------------- imports


def test_pure_module_imports_no_mujoco_or_torch():
    import subprocess

    code = (
        "import sys, cotograsp_gym.metrics; print('mujoco' in sys.modules, 'torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


# --------------------------------------------------------------------------- entropy


def test_entropy_uniform_is_one_single_is_zero():
    assert M.normalized_entropy([5] * 21, 21) == pytest.approx(1.0)
    assert M.normalized_entropy([7], 21) == 0.0
    assert M.normalized_entropy([3, 0, 0], 21) == 0.0
    assert M.normalized_entropy({"a": 1, "b": 1}, 4) == pytest.approx(0.5)
    assert math.isnan(M.normalized_entropy([], 21))
    assert math.isnan(M.normalized_entropy([0, 0], 21))
    with pytest.raises(ValueError):
        M.normalized_entropy([-1, 2], 3)


def test_h_sr_and_h_tc_uniform_over_library_are_one():
    shadow = [rec(t) for t in IDS for _ in range(2)]
    assert M.h_sr(shadow) == pytest.approx(1.0)
    assert M.h_tc(shadow) == pytest.approx(1.0)
    allegro = [rec(t, hand="allegro") for t in IDS if t != "m6"]
    assert M.h_sr(allegro) == pytest.approx(1.0)  # ln 20 denominator
    assert M.h_tc(allegro) == pytest.approx(1.0)


def test_h_one_label_is_zero():
    records = [rec("m4") for _ in range(10)] + [rec("m4", success=False)]
    assert M.h_sr(records) == 0.0
    assert M.h_tc(records) == 0.0


def test_h_sr_keeps_m20_m21_no_reference_slicing_bug():
    records = [rec("m20"), rec("m21")]
    assert M.h_sr(records) == pytest.approx(math.log(2) / math.log(21))


def test_h_sr_counts_requested_topology_of_successes_only():
    records = [rec("m1"), rec("m2"), rec("m3", success=False), rec("m3", status="sim_error")]
    assert M.requested_distribution(records).to_dict() == {"m1": 1.0, "m2": 1.0}
    assert M.h_sr(records) == pytest.approx(math.log(2) / math.log(21))


def test_ties_weighted_one_over_n():
    records = [rec("m3", label="m3", ties=["m3", "m12"]), rec("m3", label="m3")]
    dist = M.effective_distribution(records)
    assert dist.to_dict() == {"m3": 1.5, "m12": 0.5}
    p = np.array([0.75, 0.25])
    assert M.h_tc(records) == pytest.approx(-(p * np.log(p)).sum() / math.log(21))
    # ties listed without the label itself are read the same way
    assert M.effective_distribution([rec("m3", label="m3", ties=["m12"])]).to_dict() == {
        "m3": 0.5,
        "m12": 0.5,
    }


def test_unknown_and_none_counted_apart():
    records = [
        rec("m1", label="m1"),
        rec("m2", label="m2"),
        rec("m1", label="unknown"),
        rec("m2", label="none"),
        rec("m2", label="unknown", success=False),
    ]
    shares = M.label_shares(records)
    assert shares == {"unknown": pytest.approx(0.25), "none": pytest.approx(0.25)}
    assert M.h_tc(records) == pytest.approx(math.log(2) / math.log(21))  # m1, m2 only
    dist = M.effective_distribution(records)
    assert list(dist.index) == ["m1", "m2", "unknown", "none"]
    only_unknown = [rec("m1", label="unknown")]
    assert math.isnan(M.h_tc(only_unknown))
    assert M.label_shares(only_unknown)["unknown"] == 1.0


def test_unconditioned_planner_distribution_and_entropy():
    records = [rec(None, label=t, planner="u") for t in ("m21", "m21", "m18", "m18", "unknown")]
    records.append(rec(None, label="m11", planner="u", success=False))
    dist = M.effective_distribution(records)
    assert dist.to_dict() == {"m18": 2.0, "m21": 2.0, "unknown": 1.0}
    assert M.h_tc(records) == pytest.approx(math.log(2) / math.log(21))
    assert M.label_shares(records)["unknown"] == pytest.approx(0.2)
    assert math.isnan(M.h_sr(records))
    assert math.isnan(M.topology_compliance(records))
    assert M.sr_per_topology(records).empty
    assert M.success_rate(records) == pytest.approx(5 / 6)
    row = M.summarise(records).iloc[0]
    assert not row["conditioned"] and row["H_TC"] == pytest.approx(math.log(2) / math.log(21))


def test_entropy_refuses_mixed_library_sizes():
    with pytest.raises(ValueError, match="split by hand"):
        M.h_tc([rec("m1"), rec("m2", hand="allegro")])


def test_paper_entropy_variants():
    # m1: 2/2 success, m2: 1/2 success -> f = (2/3, 1/3)
    records = [rec("m1"), rec("m1"), rec("m2"), rec("m2", success=False)]
    p = np.array([2 / 3, 1 / 3])
    assert M.h_sr_paper(records) == pytest.approx(-(p * np.log(p)).sum() / math.log(21))
    assert M.h_sr_paper(records) == pytest.approx(M.h_sr(records))  # equal attempts
    # a success labelled with another template adds to h_tc but not to h_tc_paper
    records = [rec("m1"), rec("m2", label="m5")]
    assert M.h_tc(records) == pytest.approx(math.log(2) / math.log(21))
    assert M.h_tc_paper(records) == 0.0


# --------------------------------------------------------------------------- TC


def test_tc_both_definitions():
    records = [
        rec("m1"),
        rec("m1", label="m12"),
        rec("m1", success=False),
        rec("m1", status="planner_error"),
    ] + [rec("m2", success=False), rec("m2", success=False)]
    tc = M.tc_per_topology(records)
    assert tc.to_dict() == {"m1": 0.25, "m2": 0.0}
    assert M.topology_compliance(records) == pytest.approx(0.125)
    tcs = M.tc_paper_per_topology(records)
    assert tcs.to_dict() == {"m1": 0.5, "m2": 0.0}  # no success counts 0, as the authors' code
    assert M.tc_paper(records) == pytest.approx(0.25)


def test_tc_core_counts_successes_touching_every_template_zone():
    from cotograsp_gym.hands import load_hand

    template = list(load_hand("shadow").template_zones("m9"))
    extra = [z for z in range(1, 23) if z not in template][:2]
    records = [
        rec("m9", label="m12", achieved_zones=template + extra, achieved_zones_pre=template),  # core, not TC
        rec("m9", achieved_zones=template, achieved_zones_pre=template[:-1]),  # both; pre misses one
        rec("m9", success=False, achieved_zones=template, achieved_zones_pre=template),  # failed
        rec("m9", label="m12", achieved_zones=template[:-1], achieved_zones_pre=[]),  # misses a zone
    ]
    assert M.tc_core_per_topology(records).to_dict() == {"m9": 0.5}
    assert M.tc_core(records, stage="pre") == pytest.approx(0.5)  # 1st and 3rd planned grasps
    assert M.topology_compliance(records) == pytest.approx(0.25)
    assert M.tc_paper(records) == pytest.approx(1 / 3)
    # records without zones are never core; a record lacking the pre zones is unknown (NaN)
    bare = rec("m9", achieved_zones=None, achieved_zones_pre=None)
    assert M.tc_core([bare]) == 0.0 and math.isnan(M.tc_core([bare], stage="pre"))


def test_intervals_bracket_the_point_values_and_are_deterministic():
    records = [rec(t, success=(i % 3 != 0), label=t if i % 2 else "m12") for t in ("m1", "m2") for i in range(30)]
    bounds = M.compliance_intervals(records)
    row = M.summarise_group(records)
    for name in ("SR", "TC", "TC_paper"):
        low, high = bounds[name]
        assert low <= row[name] <= high and high - low > 0.02, name
    assert M.compliance_intervals(records) == bounds
    assert (row["TC_lo"], row["TC_hi"]) == bounds["TC"]
    # Wilson: 20 of 60, the textbook interval
    low, high = bounds["SR"]
    assert M.success_rate(records) == pytest.approx(40 / 60)
    assert (low, high) == pytest.approx((0.5403, 0.7725), abs=1e-3)


def test_tc_pre_vs_post_physics():
    records = [
        rec("m3", label="m12", label_pre="m3"),  # pre match, post mismatch
        rec("m3", success=False, label="m3", label_pre="m3"),  # pre match, fails in physics
        rec("m3", label="m3", label_pre="m12"),  # post match only
        rec("m3", success=False, label_pre="unknown"),
    ]
    assert M.topology_compliance(records, stage="pre") == pytest.approx(0.5)
    assert M.topology_compliance(records, stage="post") == pytest.approx(0.25)
    assert M.effective_distribution(records, stage="pre").to_dict() == {
        "m3": 2.0,
        "m12": 1.0,
        "unknown": 1.0,
    }
    no_pre = [{k: v for k, v in r.items() if k != "topology_match_pre"} for r in records]
    assert math.isnan(M.topology_compliance(no_pre, stage="pre"))


def test_match_without_success_is_not_effective():
    bad = rec("m1", success=False)
    bad["topology_match"] = True  # inconsistent record: still not effective
    assert M.topology_compliance([bad]) == 0.0


# --------------------------------------------------------------------------- SR


def test_sr_errors_count_as_failed_attempts_and_apart():
    records = [
        rec("m1"),
        rec("m1", success=False),
        rec("m1", status="sim_error"),
        rec("m1", status="object_error"),
    ]
    records[2]["is_success"] = True  # an error record is never a success
    assert M.success_rate(records) == 0.25
    assert M.error_counts(records).to_dict() == {"object_error": 1, "ok": 2, "sim_error": 1}
    assert M.failure_reasons(records).to_dict() == {"dropped": 1}


def test_sr_per_topology_group_avg_topo_avg_obj():
    # Every average differs from the others here, so swapping one metric for another fails:
    # pooled SR 3/9, Avg. Topo. 5/12, Avg. Obj. 0.35, Power per-topology 2/3 vs pooled 1/2.
    records = (
        [rec("m21", obj="a"), rec("m21", obj="a", success=False), rec("m21", obj="b", success=False)]
        + [rec("m18", obj="b")]  # Power: m21 1/3, m18 1
        + [rec("m2", obj="a", success=False), rec("m2", obj="b", success=False)]  # Precision 0
        + [rec("m11", obj="a"), rec("m11", obj="b", success=False), rec("m11", obj="b", success=False)]
    )
    sr = M.sr_per_topology(records)
    assert list(sr.index) == ["m2", "m11", "m18", "m21"]
    assert sr.to_dict() == pytest.approx({"m2": 0.0, "m11": 1 / 3, "m18": 1.0, "m21": 1 / 3})
    groups = M.sr_per_group(records)
    assert groups.to_dict() == pytest.approx({"Power": 2 / 3, "Precision": 0.0, "Object-Specific": 1 / 3})
    pooled = M.sr_per_group(records, average="pooled")
    assert pooled.to_dict() == pytest.approx({"Power": 2 / 4, "Precision": 0.0, "Object-Specific": 1 / 3})
    assert M.avg_topology_sr(records) == pytest.approx(5 / 12)  # (0 + 1/3 + 1 + 1/3) / 4
    # object a: 2 of 4, object b: 1 of 5
    assert M.sr_per_object(records).to_dict() == pytest.approx({"a": 0.5, "b": 0.2})
    assert M.avg_object_sr(records) == pytest.approx(0.35)
    assert M.success_rate(records) == pytest.approx(3 / 9)


def test_group_from_record_field_wins():
    r = rec("m1")
    r["group"] = "Power"
    assert M.sr_per_group([r])["Power"] == 1.0
    assert math.isnan(M.sr_per_group([rec("m1")])["Power"])  # m1 is Object-Specific in the taxonomy


def test_top5():
    # SR of m1..m7: 1.0, 0.9, ..., 0.4 (10 attempts each)
    records = []
    for i, t in enumerate(IDS[:7]):
        n_success = 10 - i
        records += [rec(t, success=j < n_success) for j in range(10)]
    assert M.top_k_topology_sr(records) == pytest.approx(np.mean([1.0, 0.9, 0.8, 0.7, 0.6]))
    assert M.top_k_topology_sr(records, k=1) == pytest.approx(1.0)
    assert M.top_k_topology_sr(records[:20], k=5) == pytest.approx(0.95)  # fewer than k topologies
    assert math.isnan(M.top_k_topology_sr([]))


def test_coverage():
    records = [
        rec("m1", obj="a"),
        rec("m1", obj="b", success=False),
        rec("m1", obj="b", success=False),  # 1/2
        rec("m2", obj="a"),
        rec("m2", obj="b"),  # 2/2
    ]
    assert M.coverage(records) == pytest.approx(0.75)
    assert M.coverage([rec(None, obj="a"), rec(None, obj="b", success=False)]) == 0.5


def test_speed_excludes_missing_times():
    records = [rec("m1", time_s=0.1), rec("m1", time_s=0.3), rec("m1", status="planner_error")]
    assert M.speed_s(records) == pytest.approx(0.2)
    assert math.isnan(M.speed_s([rec("m1")]))


# --------------------------------------------------------------------------- compatibility


def test_compatibility_filter_all_vs_planner():
    records = [
        rec("m1", obj="a", planner="A"),
        rec("m1", obj="a", planner="A", success=False),
        rec("m1", obj="a", planner="B", success=False),
        rec("m1", obj="a", planner="B", success=False),
        rec("m1", obj="b", planner="A", success=False),
        rec("m1", obj="b", planner="B", success=False),
        rec(None, obj="b", planner="U", success=False),
    ]
    assert M.compatible_pairs(records) == {("shadow", "a", "m1")}
    assert M.compatible_pairs(records, scope="planner") == {("A", "shadow", "a", "m1")}
    kept = M.apply_compatibility_filter(records)
    assert sorted(zip(kept["planner"], kept["object"])) == [
        ("A", "a"),
        ("A", "a"),
        ("B", "a"),
        ("B", "a"),
        ("U", "b"),
    ]
    kept = M.apply_compatibility_filter(records, scope="planner")
    assert sorted(zip(kept["planner"], kept["object"])) == [("A", "a"), ("A", "a"), ("U", "b")]

    plain = M.summarise(records).set_index("planner")
    filtered = M.summarise(records, compatibility="all").set_index("planner")
    assert plain.loc["A", "SR"] == pytest.approx(1 / 3) and filtered.loc[
        "A", "SR"
    ] == pytest.approx(0.5)
    assert filtered.loc["B", "SR"] == 0.0 and filtered.loc["B", "n_episodes"] == 2
    assert filtered.loc["U", "n_episodes"] == 1  # unconditioned records are not filtered
    per_planner = M.summarise(records, compatibility="planner").set_index("planner")
    assert "B" not in per_planner.index  # B never succeeded anywhere
    with pytest.raises(ValueError):
        M.compatible_pairs(records, scope="bogus")


def test_compatibility_filter_raises_tc_and_tc_pre_by_dropping_incompatible_pairs():
    # m1: object a succeeds once (matched), object b never does -> b's attempts are dropped.
    # m2: object a fails twice -> the whole topology goes.
    records = [
        rec("m1", obj="a"),
        rec("m1", obj="a", success=False, label_pre="m1"),
        rec("m1", obj="b", success=False, label_pre="m1"),
        rec("m1", obj="b", success=False, label_pre="m4"),
        rec("m2", obj="a", success=False, label_pre="m2"),
        rec("m2", obj="a", success=False, label_pre="m3"),
    ]
    plain = M.summarise(records).iloc[0]
    filtered = M.summarise(records, compatibility="all").iloc[0]
    assert plain["TC"] == pytest.approx((1 / 4 + 0 / 2) / 2)
    assert filtered["TC"] == pytest.approx(1 / 2)  # m1 on a only: 1 effective of 2
    assert plain["TC_pre"] == pytest.approx((3 / 4 + 1 / 2) / 2)
    assert filtered["TC_pre"] == pytest.approx(2 / 2)
    assert filtered["n_episodes"] == 2 and filtered["n_topologies"] == 1
    # entropies are over successful grasps: the filter removes only failures
    assert filtered["H_TC"] == plain["H_TC"] == 0.0


def test_h_tc_pre_weighs_every_ok_record_by_its_pre_label():
    records = [
        rec("m1", label="m1", label_pre="m1"),
        rec("m1", success=False, label_pre="m1"),
        rec("m2", success=False, label_pre="m2"),
        rec("m2", success=False, label_pre="unknown"),  # apart: not in the entropy
        rec("m3", label_pre="m3", status="sim_error"),  # errors have no pre label to count
    ]
    p = np.array([2, 1]) / 3
    assert M.h_tc(records, stage="pre") == pytest.approx(-(p * np.log(p)).sum() / math.log(21))
    assert M.h_tc(records) == 0.0  # post: the one success, m1
    assert M.summarise(records).iloc[0]["H_TC_pre"] == pytest.approx(M.h_tc(records, stage="pre"))


def test_compatibility_is_per_hand():
    records = [rec("m1", obj="a", hand="shadow"), rec("m1", obj="a", hand="allegro", success=False)]
    kept = M.apply_compatibility_filter(records)
    assert list(kept["hand"]) == ["shadow"]


# --------------------------------------------------------------------------- diversity


def test_diversity_of_identical_grasps_is_zero():
    g = grasp(0.7, t=(0.1, -0.2, 0.3), q=(0.5, 0.1, 0.2))
    d = M.diversity([rec("m1", grasp=g) for _ in range(5)])
    assert d["t_m"] == pytest.approx(0.0, abs=1e-12)
    assert d["R_rad"] == pytest.approx(0.0, abs=1e-12)
    assert d["Q_rad"] == pytest.approx(0.0, abs=1e-12)


def test_diversity_known_spread():
    a = 0.3
    records = [
        rec("m1", grasp=grasp(-a, t=(0.0, 0.0, 0.0), q=(0.0, 1.0))),
        rec("m1", grasp=grasp(0.0, t=(1.0, 0.0, 0.0), q=(0.0, 1.0))),
        rec("m1", grasp=grasp(a, t=(2.0, 0.0, 0.0), q=(0.0, 1.0))),
        rec(
            "m1", success=False, grasp=grasp(3.0, t=(50.0, 0, 0), q=(9.0, 9.0))
        ),  # failures ignored
    ]
    d = M.diversity(records)
    assert d["t_m"] == pytest.approx(1.0 / 3)  # std (ddof 1) of x is 1, y and z are 0
    assert d["R_rad"] == pytest.approx(a)  # angles -a, 0, a about one axis: std = a
    assert d["Q_rad"] == 0.0
    assert math.isnan(M.diversity([records[0]])["R_rad"])  # one grasp: ddof 1 -> undefined


def test_rotation_spread_symmetric_and_frame_invariant():
    a = 0.5
    rots = np.array([rot_z(a), rot_z(-a)])
    # angles to the mean are both a: their std would be 0, the spread is not
    assert M.rotation_spread_rad(rots, ddof=0) == pytest.approx(a)
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    many = np.array([rot_z(x) for x in rng.normal(0, 0.2, size=50)])
    assert M.rotation_spread_rad(q @ many) == pytest.approx(M.rotation_spread_rad(many))
    assert M.rotation_spread_rad(many @ q) == pytest.approx(M.rotation_spread_rad(many))
    mean = M.chordal_mean_rotation(q @ many)
    assert np.linalg.det(mean) == pytest.approx(1.0)


# --------------------------------------------------------------------------- convexity


def test_convexity_classes_and_sr_retained():
    # One success per class is labelled another topology, so TC differs from SR.
    records = (
        [
            rec("m1", obj="concave", convexity=0.3),
            rec("m1", label="m2", obj="concave", convexity=0.3),
            rec("m1", obj="concave", convexity=0.3, success=False),
        ]
        + [
            rec("m1", obj="convex", convexity=0.95),
            rec("m1", obj="convex", convexity=0.95),
            rec("m1", label="m2", obj="convex", convexity=0.95),
            rec("m1", obj="convex", convexity=0.95, success=False),
        ]
        + [
            rec("m1", obj="middle", convexity=0.6, success=False),
            rec("m1", obj="nullc", convexity=None),
        ]
    )
    c = M.convexity_analysis(records)
    assert c["sr_low"] == pytest.approx(2 / 3) and c["sr_high"] == 0.75
    assert c["sr_retained"] == pytest.approx(8 / 9)
    assert c["tc_low"] == pytest.approx(1 / 3) and c["tc_high"] == 0.5
    assert c["n_objects_low"] == 1 and c["n_objects_high"] == 1 and c["n_objects_known"] == 3
    assert c["share_low"] == pytest.approx(1 / 3)
    shifted = M.convexity_analysis(records, low=0.7, high=0.99)
    assert (
        shifted["n_objects_low"] == 2
        and math.isnan(shifted["sr_high"])
        and math.isnan(shifted["sr_retained"])
    )


def test_convexity_all_null_or_zero_high_is_nan():
    c = M.convexity_analysis([rec("m1", convexity=None)])
    assert all(
        math.isnan(c[k]) for k in ("sr_low", "sr_high", "sr_retained", "tc_low", "share_low")
    )
    c = M.convexity_analysis(
        [rec("m1", obj="x", convexity=0.1), rec("m1", obj="y", convexity=0.95, success=False)]
    )
    assert c["sr_low"] == 1.0 and c["sr_high"] == 0.0 and math.isnan(c["sr_retained"])


# --------------------------------------------------------------------------- frame and summary


def test_as_frame_order_independent_and_dedup():
    records = [rec("m1", key="b"), rec("m2", key="a", success=False), rec("m2", key="a")]
    frame = M.as_frame(records)
    assert list(frame["episode_key"]) == ["a", "b"]
    assert frame["success"].all()  # the last record of key "a" wins
    # line order does not matter (only which duplicate comes last)
    pd.testing.assert_frame_equal(
        M.summarise(records), M.summarise([records[1], records[0], records[2]])
    )


def test_missing_optional_keys_are_tolerated():
    minimal = [
        {
            "planner": "p",
            "hand": "shadow",
            "object": "o",
            "requested_topology": "m1",
            "is_success": True,
            "topology_label": "m1",
            "topology_match": True,
        },
        {"planner": "p", "hand": "allegro", "object": "o", "status": "planner_error"},
    ]
    table = M.summarise(minimal)
    assert list(table["hand"]) == ["allegro", "shadow"]
    shadow = table.set_index("hand").loc["shadow"]
    assert shadow["SR"] == 1.0 and shadow["TC"] == 1.0 and shadow["n_templates"] == 21
    assert math.isnan(shadow["TC_pre"]) and math.isnan(shadow["div_t_m"])
    allegro = table.set_index("hand").loc["allegro"]
    assert allegro["SR"] == 0.0 and allegro["n_errors"] == 1


def test_summarise_rows_and_columns():
    records = [
        rec("m1", planner="b"),
        rec("m2", planner="a", success=False),
        rec(None, planner="c", hand="allegro"),
    ]
    table = M.summarise(records)
    assert list(table.columns) == list(M.SUMMARY_COLUMNS)
    assert list(zip(table["planner"], table["hand"])) == [
        ("a", "shadow"),
        ("b", "shadow"),
        ("c", "allegro"),
    ]
    assert M.summarise([]).empty
    assert list(M.summarise([]).columns) == list(M.SUMMARY_COLUMNS)
    empty = M.as_frame([])
    for fn in (
        M.success_rate,
        M.topology_compliance,
        M.tc_paper,
        M.h_sr,
        M.h_tc,
        M.coverage,
        M.avg_object_sr,
        M.avg_topology_sr,
        M.speed_s,
    ):
        assert math.isnan(fn(empty))


def test_all_failed_run():
    records = [rec(t, success=False) for t in IDS[:3]] + [rec("m4", status="planner_error")]
    row = M.summarise(records).iloc[0]
    assert row["SR"] == 0.0 and row["TC"] == 0.0 and row["TC_paper"] == 0.0
    assert math.isnan(row["H_SR"]) and math.isnan(row["H_TC"]) and math.isnan(row["div_R_rad"])
    assert math.isnan(row["share_unknown"]) and row["coverage"] == 0.0
