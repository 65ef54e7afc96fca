"""The reproduction report (benchmarks/reproduction/report.py, compare_paper.py, claims.py,
bootstrap_stats.py, paper_numbers.py) on small synthetic runs of valid episode records:
determinism, verdicts that follow the data, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cotograsp_gym.benchmarks.reproduction import bootstrap_stats, claims, paper_numbers, report as reproduction
from cotograsp_gym import metrics
from cotograsp_gym.records import FIELD_NAMES, EpisodeRecord

RESAMPLES = 200  # small: the tests check the machinery, not the interval's precision
OBJECTS = {"primitives/mug": 0.35, "primitives/torus": 0.3, "primitives/box": 0.95, "primitives/can": 0.97}
TOPOLOGIES = ("m2", "m13", "m21")
CONDITIONED = ("cotograsp", "dexonomy-style", "cotograsp-no-check", "cotograsp-no-label-check", "cotograsp-no-fc")
UNCONDITIONED = ("dfc", "goag")


def make_record(planner, obj, topology, attempt, *, success, label, label_pre, protocol="paper", hand="shadow"):
    """A valid EpisodeRecord as written by the harness (no grasp: the report needs none)."""
    conditioned = planner not in UNCONDITIONED
    requested = topology if conditioned else None
    record = EpisodeRecord(
        episode_key=f"{planner}|{hand}|{obj}|{requested or '-'}|{attempt}",
        planner=planner,
        conditioned=conditioned,
        hand=hand,
        n_templates=21,
        object=obj,
        object_convexity=OBJECTS[obj],
        requested_topology=requested,
        group=None,
        attempt=attempt,
        seed=attempt,
        protocol=protocol,
        squeeze_rule="none",
        is_success=bool(success),
        failure_reason=None if success else "slipped",
        topology_label=label if success else "none",
        topology_label_pre=label_pre,
        topology_match=bool(success and conditioned and label == topology),
        topology_match_pre=bool(conditioned and label_pre == topology),
        tversky=0.8 if conditioned else None,
        achieved_zones=[1, 2],
        achieved_zones_pre=[1, 2],
        planner_time_s=0.1,
    ).to_json_dict()
    return record


def run_records(seed=0, *, quality=None, attempts=4, protocol="paper", drop=()):
    """Every planner on every object x topology. ``quality[planner]`` = (p success, p
    requested label | success, p power label otherwise); cotograsp is the best by default."""
    quality = {
        "cotograsp": (0.6, 0.7, 0.1),
        "dexonomy-style": (0.4, 0.3, 0.6),
        "cotograsp-no-check": (0.2, 0.3, 0.5),
        "cotograsp-no-label-check": (0.45, 0.5, 0.3),
        "cotograsp-no-fc": (0.5, 0.6, 0.2),
        "dfc": (0.8, 0.0, 0.95),
        "goag": (0.85, 0.0, 0.9),
        **(quality or {}),
    }
    rng = np.random.default_rng(seed)
    power, other = ["m21", "m18", "m13"], ["m2", "m3", "m6", "m9", "m12", "m16", "m20"]
    records = []
    for planner in (*CONDITIONED, *UNCONDITIONED):
        if planner in drop:
            continue
        p_success, p_match, p_power = quality[planner]
        for obj, convexity in OBJECTS.items():
            scale = 0.05 if convexity < 0.4 and planner != "cotograsp" else 1.0
            for t_index, topology in enumerate(TOPOLOGIES):
                for attempt in range(attempts):
                    if planner in UNCONDITIONED:  # one key per attempt, as the harness plans them
                        attempt += t_index * attempts
                    success = rng.random() < p_success * scale
                    if planner not in UNCONDITIONED and rng.random() < p_match:
                        label = topology
                    else:
                        label = str(rng.choice(power if rng.random() < p_power else other))
                    label_pre = topology if rng.random() < 0.8 else "m12"
                    records.append(make_record(planner, obj, topology, attempt, success=success, label=label,
                                               label_pre=label_pre, protocol=protocol))
    return records


def write_run(folder: Path, records, manifest=None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "episodes.jsonl").write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in records))
    if manifest is not None:
        (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


def verdicts(claim_list):
    return {(c.id, c.protocol, c.hand): c.verdict for c in claim_list}


def evaluate(records, protocol="paper"):
    frame = metrics.as_frame(records)
    return claims.evaluate_claims(frame, protocol, "shadow", resamples=RESAMPLES)


# --------------------------------------------------------------------------- paper numbers


def test_paper_numbers_load_with_references_and_planners():
    numbers = paper_numbers.load()
    assert len(numbers) > 40
    cotograsp_tc = paper_numbers.lookup("CoToGrasp", "TC_paper", "table3")
    assert cotograsp_tc.label == "tab:tax_aware_results" and cotograsp_tc.planner == "cotograsp"
    assert math.isclose(cotograsp_tc.fraction, 0.1718)
    assert paper_numbers.lookup("DRO-Grasp", "SR").planner == "dro-style"
    bound = paper_numbers.lookup("DFC", "speed_s")
    assert bound.value is None and bound.lower_bound == 1800 and bound.printed == ">1800"
    assert paper_numbers.lookup("DRO-Grasp", "SR").printed == "63.30"  # as printed
    from cotograsp_gym import planners

    assert {n.planner for n in numbers if n.planner} <= set(planners.available())
    assert {a for n in numbers for a in n.also_planners} <= set(planners.available())
    assert cotograsp_tc.also_planners == ("cotograsp-no-verify",)
    metric_names = set(metrics.SUMMARY_COLUMNS)
    for number in numbers:  # every metric is one we compute
        assert (
            number.metric in metric_names
            or number.metric.startswith("SR_m")
            or number.metric.split(".", 1)[1] in metrics.convexity_analysis([])
        ), number
    assert "| CoToGrasp | cotograsp | 36.94 |" in paper_numbers.tables_markdown()


def test_malformed_paper_numbers_name_the_entry():
    data = json.loads(json.dumps(paper_numbers._raw()))
    data["tables"][0]["rows"][0]["values"]["SR"] = "seventy"
    with pytest.raises(paper_numbers.PaperNumbersError, match="table2 DFC SR"):
        paper_numbers.parse(data)
    data = json.loads(json.dumps(paper_numbers._raw()))
    data["methods"]["CoToGrasp"]["also"] = "cotograsp-no-verify"
    with pytest.raises(paper_numbers.PaperNumbersError, match="methods 'CoToGrasp': 'also' must be a list"):
        paper_numbers.parse(data)


# --------------------------------------------------------------------------- statistics


def test_every_bootstrap_statistic_names_its_metric():
    assert set(bootstrap_stats.METRICS) == set(bootstrap_stats.STATISTICS)


@pytest.mark.parametrize("name", sorted(bootstrap_stats.STATISTICS))
def test_bootstrap_statistics_equal_the_metrics(name):
    frame = metrics.as_frame(run_records(seed=3))
    for planner in ("cotograsp", "dfc"):
        group = frame[frame["planner"] == planner].copy()
        group.attrs["cotograsp_normalised"] = True
        value, draws = bootstrap_stats.Sample.from_frame(planner, group).draws(name, 50)
        expected = bootstrap_stats.METRICS[name](group)
        assert (math.isnan(value) and math.isnan(expected)) or math.isclose(value, expected, abs_tol=1e-12), (planner, name)
        assert draws.shape == (50,)


# --------------------------------------------------------------------------- claims


def test_claims_hold_on_a_run_built_to_support_them():
    found = {c.id: c for c in evaluate(run_records(attempts=6))}
    assert found["a"].verdict == "holds", claims.claims_markdown(list(found.values()))
    assert found["e"].verdict == "holds"
    for claim in found.values():
        assert claim.verdict in claims.VERDICTS
        assert all(c.outcome in ("supported", "contradicted", "inconclusive", "undefined") for c in claim.comparisons)


def test_claim_verdicts_follow_the_data():
    good = verdicts(evaluate(run_records(attempts=6)))
    # the unconditioned planners now spread over topologies and cotograsp collapses to power
    flipped = run_records(
        attempts=6,
        quality={"dfc": (0.8, 0.0, 0.0), "goag": (0.85, 0.0, 0.0), "cotograsp": (0.6, 0.0, 1.0)},
    )
    bad = verdicts(evaluate(flipped))
    assert good[("a", "paper", "shadow")] == "holds"
    assert bad[("a", "paper", "shadow")] == "does not hold"


def test_a_missing_planner_makes_a_claim_not_testable():
    found = {c.id: c for c in evaluate(run_records(drop=("cotograsp-no-check", "cotograsp-no-label-check", "cotograsp-no-fc", "dexonomy-style", "goag", "dfc")))}
    assert found["c"].verdict == "not testable" and "missing planner" in found["c"].reason
    assert "cotograsp-no-check" in found["c"].reason
    assert found["a"].verdict == "not testable" and "dfc" in found["a"].reason
    assert found["d"].verdict != "not testable"  # cotograsp alone is enough for (d)
    without_dfc = {c.id: c for c in evaluate(run_records(attempts=6, drop=("dfc",)))}
    assert without_dfc["a"].verdict == "holds"  # tested on goag alone ...
    # ... saying so (the synthetic run has no learned baselines either)
    assert without_dfc["a"].missing == ["dfc", "gendexgrasp-style", "dro-style"] and without_dfc["e"].missing == ["dfc"]
    assert "dfc" in without_dfc["b"].missing
    assert "Not in the run: dfc." in claims.claims_markdown(list(without_dfc.values()))
    only_cotograsp_missing = {c.id: c for c in evaluate(run_records(drop=("cotograsp",)))}
    assert all(only_cotograsp_missing[i].verdict == "not testable" for i in "abde")
    # (c) still compares the ablations with one another, but names what it could not test
    assert "missing planner cotograsp" in only_cotograsp_missing["c"].reason
    assert only_cotograsp_missing["c"].verdict != "holds"


def test_two_planners_are_compared_on_the_objects_both_were_run_on():
    records = run_records(attempts=6)
    mug = "primitives/mug"
    partial = [r for r in records if not (r["planner"] == "dexonomy-style" and r["object"] == mug)]
    both_without = [r for r in records if not (r["planner"] in ("cotograsp", "dexonomy-style") and r["object"] == mug)]
    found = {c.id: c for c in evaluate(partial)}
    expected = {c.id: c for c in evaluate(both_without)}
    for got, want in zip(found["b"].comparisons, expected["b"].comparisons, strict=True):
        if got.b != "dexonomy-style":
            continue
        assert (got.objects_a, got.objects_b, got.shared_objects) == (4, 3, 3) and got.restricted
        assert (got.value_a, got.value_b, got.low, got.high) == (want.value_a, want.value_b, want.low, want.high)
        assert "on the 3 objects both were run on" in claims.comparison_text(got)
    complete = {c.id: c for c in evaluate(records)}["b"].comparisons[-1]
    assert not complete.restricted and "objects both" not in claims.comparison_text(complete)
    # a planner with no object in common is not compared
    disjoint = [r for r in records if not (r["planner"] == "dexonomy-style" and r["object"] != mug)
                and not (r["planner"] == "cotograsp" and r["object"] == mug)]
    last = {c.id: c for c in evaluate(disjoint)}["b"].comparisons[-1]
    assert last.outcome == "undefined" and "no object that both" in last.reason


# --------------------------------------------------------------------------- the report


def test_report_is_deterministic_and_complete(tmp_path):
    records = run_records(attempts=2)
    # a second protocol with the same episode keys (fewer planners: the test stays quick)
    other = run_records(seed=1, attempts=1, protocol="bench", drop=CONDITIONED[2:])
    run_a = write_run(tmp_path / "a", records, manifest={"args": {"object_ids": sorted(OBJECTS)}})
    run_b = write_run(tmp_path / "b", list(reversed(other)))
    out = tmp_path / "out"
    paths = reproduction.write_reproduction(out, [run_a, run_b], resamples=RESAMPLES)
    names = {p.name for p in paths}
    assert {"compare_paper.md", "compare_paper.csv", "claims.md", "claims.json", "headline.md"} <= names
    assert {"type_freq_shadow_paper.png", "sr_convexity_shadow_bench.png", "tc_per_topology_shadow_paper.png"} <= names
    first = {p.name: p.read_bytes() for p in paths}
    # the same records in another order and folder split give the same bytes
    write_run(tmp_path / "a", list(reversed(records)), manifest={"args": {"object_ids": sorted(OBJECTS)}})
    again = reproduction.write_reproduction(out, [run_b, run_a], resamples=RESAMPLES)
    assert {p.name: p.read_bytes() for p in again} == first

    table = pd.read_csv(out / "compare_paper.csv", keep_default_na=False)
    assert set(table["protocol"]) == {"bench", "paper"}
    row = table[(table["label"] == "tab:tax_aware_results") & (table["paper_method"] == "CoToGrasp")
                & (table["metric"] == "TC_paper") & (table["protocol"] == "paper")].iloc[0]
    assert row["paper"] == "17.18" and row["status"] == "ok" and row["filter"] == "compatible"
    frame = metrics.apply_compatibility_filter(metrics.as_frame(records), scope="all")
    ours = metrics.tc_paper(frame[frame["planner"] == "cotograsp"])
    assert math.isclose(float(row["ours"]), ours, abs_tol=1e-6)
    assert float(row["ours_low"]) <= ours <= float(row["ours_high"])
    assert set(table.loc[table["paper_method"] == "GenDexGrasp", "status"]) == {"not run"}  # ours exists, not in this run
    headline = (out / "headline.md").read_text()
    cotograsp_paper = next(line for line in headline.splitlines() if line.startswith("| paper | CoToGrasp |"))
    assert f"17.18 / {100 * ours:.2f} [" in cotograsp_paper and "(Table 3)" in cotograsp_paper
    assert "| 36.94 / " in cotograsp_paper and "(Table 2)" in cotograsp_paper  # SR: Table 2 prints it first
    assert "GenDexGrasp" not in headline and "| bench | CoToGrasp |" in headline
    # the last column: our share of unknown labels among the planner's successes (no filter)
    mine = metrics.as_frame(records)
    mine = mine[(mine["planner"] == "cotograsp") & (mine["hand"] == "shadow")]
    share = metrics.label_shares(mine)[metrics.UNKNOWN]
    assert "Unknown (% of successes)" in headline and cotograsp_paper.endswith(f"| {100 * share:.2f} |")
    text = (out / "compare_paper.md").read_text()
    assert "## Table 3: Taxonomy-aware grasp synthesis (`tab:tax_aware_results`)" in text
    assert "Our objects (4)" in text
    data = json.loads((out / "claims.json").read_text())
    assert {(c["id"], c["protocol"]) for c in data["claims"]} == {(i, p) for i in "abcde" for p in ("bench", "paper")}
    assert "(a) Unconditioned planners" in (out / "claims.md").read_text()


def test_report_cli_compare_paper(tmp_path):
    from cotograsp_gym.benchmarks import report

    run = write_run(tmp_path / "run", run_records(attempts=2))
    assert report.main([str(run), "--compare-paper", "--no-plots"]) == 0
    assert (run / "claims.md").exists() and (run / "summary.md").exists()


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ('{"planner": "x", "hand": "shadow", "object": "o", "episode_key": "k"', "not JSON"),
        ("[1, 2]", "not an episode record"),
        ('{"planner": "x", "hand": "shadow"}', "lacks"),
        ('{"planner": "x", "hand": "shadow", "object": "o", "episode_key": "k", "is_success": "yes"}', "is_success"),
        ('{"planner": "x", "hand": "shadow", "object": "o", "episode_key": "k", "sucess": true}', "unknown fields"),
    ],
)
def test_a_corrupt_results_file_names_file_and_line(tmp_path, line, message, capsys):
    records = run_records(attempts=1)[:3]
    run = write_run(tmp_path / "run", records)
    path = run / "episodes.jsonl"
    path.write_text(path.read_text() + line + "\n")
    with pytest.raises(reproduction.ResultsFileError, match=rf"episodes.jsonl:4: .*{message}"):
        reproduction.write_reproduction(tmp_path / "out", [run], resamples=RESAMPLES)
    assert reproduction.main([str(tmp_path / "out"), str(run)]) == 2
    assert "episodes.jsonl:4" in capsys.readouterr().err


def test_fixture_records_are_valid_episode_records():
    record = run_records(attempts=1)[0]
    assert set(record) <= set(FIELD_NAMES)
    EpisodeRecord(**record)


def test_a_run_can_give_only_some_of_its_planners(tmp_path):
    """RUN_DIR:PLANNERS reads only those planners' records, so a folder that another folder
    re-scores under the same protocol can give the rest without counting a planner twice."""
    records = run_records(attempts=1)
    rescored = [dict(r, is_success=False) for r in records if r["planner"] == "dexonomy-style"]
    both = write_run(tmp_path / "both", records)
    again = write_run(tmp_path / "again", rescored)
    frames, read, _ = reproduction.read_runs([f"{both}:cotograsp,goag", again])
    assert sorted({r["planner"] for r in read}) == ["cotograsp", "dexonomy-style", "goag"]
    assert len(read) == sum(r["planner"] in ("cotograsp", "goag") for r in records) + len(rescored)
    assert not frames["paper"].loc[frames["paper"]["planner"] == "dexonomy-style", "success"].any()
    with pytest.raises(reproduction.ResultsFileError, match=r"planner\(s\) \['dfx'\]; it has \['cotograsp', "):
        reproduction.read_runs([f"{both}:dfx"])
    with pytest.raises(reproduction.ResultsFileError, match="RUN_DIR:PLANNER"):
        reproduction.read_runs([f"{both}:"])


def test_headline_gives_the_unknown_share_of_successes(tmp_path):
    """The headline's last column is the share of `unknown` labels among the planner's
    successful grasps on the hand (failures, labelled none, not in the denominator)."""
    records = [r for r in run_records(attempts=1) if r["planner"] in ("cotograsp", "goag")]
    successes = [i for i, r in enumerate(records) if r["planner"] == "cotograsp" and r["is_success"]]
    for i in successes[::3]:  # every third success gets no template label
        r = records[i]
        records[i] = make_record("cotograsp", r["object"], r["requested_topology"], r["attempt"], success=True,
                                 label="unknown", label_pre=r["topology_label_pre"])
    expected = 100 * len(successes[::3]) / len(successes)
    assert 0 < expected < 100
    run = write_run(tmp_path / "run", records)
    reproduction.write_reproduction(tmp_path / "out", [run], plots=False, resamples=RESAMPLES)
    headline = (tmp_path / "out" / "headline.md").read_text()
    row = next(line for line in headline.splitlines() if line.startswith("| paper | CoToGrasp |"))
    assert row.endswith(f"| {expected:.2f} |")
    goag = next(line for line in headline.splitlines() if line.startswith("| paper | GOAG |"))
    assert goag.endswith("| 0.00 |")


def paper_pipeline_records(attempts=6):
    """Records of the paper's pipeline (cotograsp-no-verify), built to collapse to power
    grasps, unlike cotograsp."""
    pipeline = claims.PAPER_PIPELINE
    collapsed = run_records(seed=3, attempts=attempts, quality={"cotograsp": (0.6, 0.0, 1.0)},
                            drop=tuple(p for p in (*CONDITIONED, *UNCONDITIONED) if p != "cotograsp"))
    return [dict(r, planner=pipeline, episode_key=r["episode_key"].replace("cotograsp|", f"{pipeline}|", 1))
            for r in collapsed]


def test_claims_with_the_paper_pipeline_in_cotograsps_place(tmp_path):
    """With ``method=cotograsp-no-verify`` claims (a), (b), (d), (e) test the paper's pipeline
    against the paper's CoToGrasp numbers; (c) (ablations of cotograsp) is left out; the report
    writes claims_paper_pipeline.* only for a run that has the pipeline."""
    pipeline = claims.PAPER_PIPELINE
    records = run_records(attempts=6)
    renamed = paper_pipeline_records()
    frame = metrics.as_frame(records + renamed)
    ours = {c.id: c for c in claims.evaluate_claims(frame, "paper", "shadow", resamples=RESAMPLES)}
    theirs = {c.id: c for c in claims.evaluate_claims(frame, "paper", "shadow", method=pipeline, resamples=RESAMPLES)}
    assert sorted(ours) == list("abcde") and sorted(theirs) == list("abde")
    assert ours["a"].verdict == "holds" and theirs["a"].verdict == "does not hold"
    assert {c.method for c in ours.values()} == {"cotograsp"} and {c.method for c in theirs.values()} == {pipeline}
    assert pipeline in theirs["a"].title and "cotograsp" not in {c.b for c in theirs["b"].comparisons}
    assert all(pipeline in (c.a, c.b) for claim in "abe" for c in theirs[claim].comparisons)
    # the paper's numbers compared with are still CoToGrasp's
    h_ours = next(c for c in ours["a"].comparisons if c.statistic == "H_TC")
    h_theirs = next(c for c in theirs["a"].comparisons if c.statistic == "H_TC")
    assert h_theirs.paper_a is not None and h_theirs.paper_a == h_ours.paper_a
    assert theirs["d"].comparisons[0].paper_a == ours["d"].comparisons[0].paper_a is not None

    out = tmp_path / "out"
    paths = reproduction.write_reproduction(out, [write_run(tmp_path / "run", records + renamed)], plots=False,
                                            resamples=RESAMPLES)
    assert {"claims_paper_pipeline.md", "claims_paper_pipeline.json"} <= {p.name for p in paths}
    text = (out / "claims_paper_pipeline.md").read_text()
    assert text.startswith(f"# The paper's claims, tested with {pipeline} as CoToGrasp")
    assert "| (c) |" not in text and "| (c) |" in (out / "claims.md").read_text()
    data = json.loads((out / "claims_paper_pipeline.json").read_text())
    assert {c["id"] for c in data["claims"]} == set("abde")
    without = reproduction.write_reproduction(tmp_path / "out2", [write_run(tmp_path / "run2", records)],
                                              plots=False, resamples=RESAMPLES)
    assert not any(p.name.startswith("claims_paper_pipeline") for p in without)


def test_the_comparison_sets_the_paper_pipeline_beside_cotograsp(tmp_path):
    """CoToGrasp's paper numbers get a second row of ours, the paper's pipeline, where a run
    has it (its own value), and none where it does not."""
    pipeline = claims.PAPER_PIPELINE
    records = [r for r in run_records(attempts=2) if r["planner"] in ("cotograsp", "goag")]
    both = records + paper_pipeline_records(attempts=2)
    table = compare_paper_frame(both)
    sr = table[(table["paper_method"] == "CoToGrasp") & (table["metric"] == "SR") & (table["label"] == "tab:tax_unaware_stats")]
    assert list(sr["planner"]) == ["cotograsp", pipeline] and list(sr["paper"]) == ["36.94", "36.94"]
    frame = metrics.as_frame(both)
    for _, row in sr.iterrows():
        expected = metrics.summarise(frame[frame["planner"] == row["planner"]]).iloc[0]["SR"]
        assert math.isclose(row["ours"], expected, abs_tol=1e-9), row["planner"]
    assert sr.iloc[0]["ours"] != sr.iloc[1]["ours"]
    assert set(table.loc[table["paper_method"] == "GOAG", "planner"]) == {"goag"}  # no extra planner
    assert pipeline not in set(compare_paper_frame(records)["planner"])
    run = write_run(tmp_path / "run", both)
    reproduction.write_reproduction(tmp_path / "out", [run], plots=False, resamples=RESAMPLES)
    headline = (tmp_path / "out" / "headline.md").read_text().splitlines()
    assert [line.split(" | ")[2] for line in headline if line.startswith("| paper | CoToGrasp |")] == ["cotograsp", pipeline]
    assert f"has a row for each (CoToGrasp: `cotograsp`, `{pipeline}`)." in headline[0]
    text = (tmp_path / "out" / "compare_paper.md").read_text()
    assert f"| CoToGrasp | {pipeline} |" in text and "| CoToGrasp | cotograsp |" in text


def compare_paper_frame(records):
    from cotograsp_gym.benchmarks.reproduction import compare_paper

    return compare_paper.comparison_frame({"paper": metrics.as_frame(records)}, resamples=RESAMPLES)


def test_a_planner_the_paper_lacks_does_not_move_the_filtered_numbers():
    """The compatibility filter of the comparison and the claims is decided by our planners
    for the paper's methods: adding a planner the paper has no method for (here one that
    succeeds everywhere) leaves every other planner's filtered numbers as they were."""
    records = run_records(attempts=2)
    extra = [dict(r, planner="template", is_success=True, failure_reason=None,
                  episode_key=r["episode_key"].replace("cotograsp|", "template|", 1))
             for r in records if r["planner"] == "cotograsp"]
    assert paper_numbers.judging_planners({"cotograsp", "template", "goag"}) == ("cotograsp", "goag")
    assert paper_numbers.judging_planners({"template", "random"}) == ("random", "template")  # none: all
    before, after = compare_paper_frame(records), compare_paper_frame(records + extra)
    after = after[after["planner"] != "template"].reset_index(drop=True)
    pd.testing.assert_frame_equal(before, after)
    # pooled over every planner, the extra one would have moved them (the test can fail)
    pooled = metrics.apply_compatibility_filter(metrics.as_frame(records + extra), scope="all")
    judged = metrics.apply_compatibility_filter(metrics.as_frame(records + extra), scope="all",
                                                judged_by=paper_numbers.judging_planners({"cotograsp", "template"}))
    assert len(pooled[pooled["planner"] == "cotograsp"]) > len(judged[judged["planner"] == "cotograsp"])
    with pytest.raises(ValueError, match="judged_by needs scope 'all'"):
        metrics.compatible_pairs(records, scope="planner", judged_by=("cotograsp",))
    claims_before = evaluate(records)
    claims_after = evaluate(records + extra)
    for got, want in zip(claims_after, claims_before, strict=True):
        counted = [(c.a, c.b, c.value_a, c.value_b) for c in got.comparisons if "template" not in (c.a, c.b)]
        assert counted == [(c.a, c.b, c.value_a, c.value_b) for c in want.comparisons], got.id


def test_one_comparison_outside_the_claims_matches_the_claims_own():
    records = run_records(attempts=2)
    frame = metrics.as_frame(records)
    b = {c.id: c for c in evaluate(records)}["b"]
    want = next(c for c in b.comparisons if c.statistic == "TC_paper")
    got = claims.compare(frame, "TC_paper", "cotograsp", "dexonomy-style", resamples=RESAMPLES)
    assert (got.value_a, got.value_b, got.low, got.high, got.outcome) == (
        want.value_a, want.value_b, want.low, want.high, want.outcome)
    with pytest.raises(ValueError, match="filter_ must be 'none' or 'compatible', got 'all'"):
        claims.compare(frame, "SR", "cotograsp", "goag", filter_="all")
