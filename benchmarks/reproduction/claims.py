"""The paper's claims (a)-(e) tested on a run's records, each with a statistic, a 95 %
interval and a verdict computed from the data.

Each claim is a list of *comparisons*: a statistic (:mod:`cotograsp_gym.benchmarks.reproduction.bootstrap_stats`) of
planner A minus that of planner B (or, for claim (d), of one planner at two stages), with
the sign the paper claims. A difference gets a percentile bootstrap interval: the records
of each planner are redrawn within every stratum (requested topology x convexity class),
each planner with its own deterministic seed, and the difference is taken per resample; in
claim (d) both statistics come from the same resamples (paired). Records of one object are
not independent, so these intervals are, if anything, narrow. Two planners are compared on
the objects both were run on (a campaign under way may have run one on fewer).

A comparison is ``supported`` when its interval lies on the claimed side of 0,
``contradicted`` when it lies on the other side, ``inconclusive`` when it contains 0, and
``undefined`` when a planner is missing or a statistic is undefined (no success, no object
of a convexity class). The verdict of a claim over its counted comparisons:

- ``holds``: every one supported;
- ``does not hold``: none supported (and at least one defined);
- ``partly``: some supported, some not;
- ``not testable``: none defined (the reason names the missing planner or data).

Every comparison is also checked on the paper's own numbers where the paper prints both
(``paper_direction``: whether the paper's point values go the claimed way).

Claims are tested per (protocol, hand) on the filter of the paper's table they come from
(``compatible``: object-topology pairs with no success in any of our planners for the paper's
methods left out, paper Supp. Mat. H, :func:`cotograsp_gym.benchmarks.reproduction.paper_numbers.judging_planners`;
``none``: all records).

The planner that stands for the paper's CoToGrasp is ``cotograsp`` by default: the paper's
pipeline plus our verification of the optimised grasp. ``evaluate_claims(..., method=
"cotograsp-no-verify")`` tests (a), (b), (d) and (e) with the paper's own pipeline in its
place (the paper's CoToGrasp numbers are still the ones compared with); (c) is then left out,
because the ablations remove a check from ``cotograsp``, verification kept.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from cotograsp_gym.benchmarks.reproduction import bootstrap_stats, paper_numbers
from cotograsp_gym import intervals

COTOGRASP = "cotograsp"
PAPER_PIPELINE = "cotograsp-no-verify"  # the paper's pipeline: cotograsp without our verification
UNCONDITIONED = ("dfc", "gendexgrasp-style", "dro-style", "goag")  # claim (a): the paper's four unconditioned baselines (Table 2)
DEXONOMY = "dexonomy-style"
ABLATIONS = ("cotograsp-no-check", "cotograsp-no-label-check", "cotograsp-no-fc")
CONVEXITY_BASELINES = ("dexonomy-style", "goag", "dfc")  # claim (e): Supp. Mat. I + prose
VERDICTS = ("holds", "does not hold", "partly", "not testable")
# How each statistic prints (percentages or 4-decimal fractions).
PERCENT = {"SR", "SR_avg_topo", "TC", "TC_paper", "TC_pre", "power_share", "sr_low", "sr_high", "sr_retained"}


@dataclass
class Comparison:
    """One tested difference ``statistic(a) - statistic(b)`` (claimed > 0).

    Attributes:
        statistic: a name of :data:`cotograsp_gym.benchmarks.reproduction.bootstrap_stats.STATISTICS`.
        a, b: planner names (``a_stage`` / ``b_stage`` name the statistics where they differ).
        value_a, value_b: the statistics at the records (NaN if undefined).
        difference, low, high: a - b and its 95 % interval.
        outcome: supported / contradicted / inconclusive / undefined.
        counted: whether the verdict counts it (else it is reported only).
        paper_a, paper_b: the paper's numbers for a and b (as fractions), where it has both.
        paper_direction: "yes" / "no" (the paper's point values go the claimed way), "" if
            the paper lacks one of them.
        reason: why a comparison is undefined.
        objects_a, objects_b: how many objects each planner has records of.
        shared_objects: how many both have; where the two differ (a campaign still under
            way), both statistics are computed on the shared objects only, so that the two
            planners face the same objects.
    """

    statistic: str
    a: str
    b: str
    a_statistic: str = ""
    b_statistic: str = ""
    value_a: float = math.nan
    value_b: float = math.nan
    difference: float = math.nan
    low: float = math.nan
    high: float = math.nan
    outcome: str = "undefined"
    counted: bool = True
    paper_a: float | None = None
    paper_b: float | None = None
    paper_direction: str = ""
    reason: str = ""
    objects_a: int = 0
    objects_b: int = 0
    shared_objects: int = 0

    @property
    def restricted(self) -> bool:
        """Whether the statistics were computed on the shared objects only."""
        return self.shared_objects < max(self.objects_a, self.objects_b)


@dataclass
class Claim:
    """A claim's comparisons and verdict for one (protocol, hand)."""

    id: str
    title: str
    protocol: str
    hand: str
    filter: str
    method: str = COTOGRASP  # the planner that stands for the paper's CoToGrasp
    verdict: str = "not testable"
    reason: str = ""
    missing: list[str] = field(default_factory=list)
    comparisons: list[Comparison] = field(default_factory=list)
    absent: list[str] = field(default_factory=list)  # planners the claim names that the run lacks


def _outcome(low: float, high: float) -> str:
    if not (np.isfinite(low) and np.isfinite(high)):
        return "undefined"
    if low > 0:
        return "supported"
    if high < 0:
        return "contradicted"
    return "inconclusive"


def _paper_value(planner: str, statistic: str, table: str | None) -> float | None:
    """The paper's number of our ``planner`` for ``statistic`` in ``table`` (a fraction)."""
    metric = {"sr_retained": "convexity.sr_retained", "sr_low": "convexity.sr_low"}.get(statistic, statistic)
    for number in paper_numbers.load():
        if number.planner == planner and number.metric == metric and (table is None or number.table == table):
            return number.fraction
    return None


class _Tester:
    """Samples of one (protocol, hand) per filter, and the comparisons between them."""

    def __init__(self, frame: pd.DataFrame, resamples: int, method: str = COTOGRASP):
        self.resamples = resamples
        self.method = method
        self.frames = {
            "none": frame,
            "compatible": paper_numbers.compatible_frame(frame),
        }
        self.planners = sorted(set(frame["planner"]))
        # The objects each planner was run on (before any filter): a comparison of two
        # planners is made on the objects both have.
        self.objects = {p: frozenset(frame.loc[frame["planner"] == p, "object"]) for p in self.planners}
        self._samples: dict[tuple[str, str, frozenset | None], bootstrap_stats.Sample] = {}
        self._draws: dict[tuple[str, str, str, frozenset | None], tuple[float, np.ndarray]] = {}

    def draws(
        self, filter_: str, planner: str, statistic: str, objects: frozenset | None = None
    ) -> tuple[float, np.ndarray]:
        """The statistic at the records and its bootstrap draws, shape (resamples,), on the
        records of ``objects`` only where given (None: all the planner's records)."""
        key = (filter_, planner, statistic, objects)
        if key not in self._draws:
            if (filter_, planner, objects) not in self._samples:
                frame = self.frames[filter_]
                group = frame[frame["planner"] == planner]
                if objects is not None:
                    group = group[group["object"].isin(objects)]
                group = group.copy()
                group.attrs["cotograsp_normalised"] = True
                self._samples[(filter_, planner, objects)] = bootstrap_stats.Sample.from_frame(planner, group)
            self._draws[key] = self._samples[(filter_, planner, objects)].draws(statistic, self.resamples)
        return self._draws[key]

    def compare(
        self,
        filter_: str,
        statistic: str,
        a: str,
        b: str,
        *,
        b_statistic: str | None = None,
        counted: bool = True,
        paper_table: str | None = None,
        paper_table_b: str | None = None,
    ) -> Comparison:
        """``statistic(a) - b_statistic(b)`` (b_statistic defaults to statistic; with a == b
        the two come from the same resamples: a paired difference). The paper's numbers come
        from ``paper_table`` (``paper_table_b`` for b where it differs)."""
        b_statistic = b_statistic or statistic
        out = Comparison(statistic, a, b, statistic, b_statistic, counted=counted)
        paper_name = {self.method: COTOGRASP}  # the method is compared with the paper's CoToGrasp
        paper_a = _paper_value(paper_name.get(a, a), statistic, paper_table)
        paper_b = _paper_value(paper_name.get(b, b), b_statistic, paper_table_b or paper_table)
        if paper_a is not None and paper_b is not None:
            out.paper_a, out.paper_b = paper_a, paper_b
            out.paper_direction = "yes" if paper_a > paper_b else "no"
        missing = [p for p in dict.fromkeys((a, b)) if p not in self.planners]
        if missing:
            out.reason = f"missing planner {', '.join(missing)}"
            return out
        objects_a, objects_b = self.objects[a], self.objects[b]
        shared = objects_a & objects_b
        out.objects_a, out.objects_b, out.shared_objects = len(objects_a), len(objects_b), len(shared)
        if not shared:
            out.reason = f"no object that both {a} and {b} were run on"
            return out
        restriction = None if objects_a == objects_b else shared
        value_a, draws_a = self.draws(filter_, a, statistic, restriction)
        value_b, draws_b = self.draws(filter_, b, b_statistic, restriction)
        out.value_a, out.value_b = value_a, value_b
        if not (np.isfinite(value_a) and np.isfinite(value_b)):
            which = [n for n, v in ((f"{statistic} of {a}", value_a), (f"{b_statistic} of {b}", value_b)) if not np.isfinite(v)]
            out.reason = f"undefined: {', '.join(which)}"
            return out
        out.difference = value_a - value_b
        out.low, out.high = intervals.percentile_interval(draws_a - draws_b)
        out.outcome = _outcome(out.low, out.high)
        if out.outcome == "undefined":
            out.reason = "no resample defines both statistics"
        return out


def compare(
    frame: pd.DataFrame,
    statistic: str,
    a: str,
    b: str,
    *,
    filter_: str = "compatible",
    resamples: int = intervals.BOOTSTRAP_RESAMPLES,
) -> Comparison:
    """One comparison outside the claims, e.g. what an addition of ours buys:
    ``statistic(a) - statistic(b)`` on the records of one (protocol, hand) (a metrics frame),
    with the claims' filter (``"compatible"`` or ``"none"``), bootstrap and outcome (the
    claimed side is a > b)."""
    if filter_ not in ("none", "compatible"):
        raise ValueError(f"filter_ must be 'none' or 'compatible', got {filter_!r}")
    return _Tester(frame, resamples).compare(filter_, statistic, a, b)


def _verdict(claim: Claim, planners: Sequence[str]) -> None:
    claim.missing = list(dict.fromkeys([
        *claim.absent, *(p for c in claim.comparisons for p in (c.a, c.b) if p not in planners)
    ]))
    counted = [c for c in claim.comparisons if c.counted]
    defined = [c for c in counted if c.outcome != "undefined"]
    supported = [c for c in defined if c.outcome == "supported"]
    if not defined:
        claim.verdict = "not testable"
        reasons = [c.reason for c in counted if c.reason and not c.reason.startswith("missing planner")]
        if claim.missing:
            reasons.insert(0, f"missing planner {', '.join(claim.missing)}")
        claim.reason = "; ".join(dict.fromkeys(reasons)) or "no comparison"
    elif len(supported) == len(counted):
        claim.verdict = "holds"
    elif not supported:
        claim.verdict = "does not hold"
    else:
        claim.verdict = "partly"
    if claim.verdict != "not testable":
        undefined = [c.reason for c in counted if c.outcome == "undefined"]
        if undefined:
            claim.reason = "not tested: " + "; ".join(dict.fromkeys(undefined))


def _present(pool: Sequence[str], planners: Sequence[str]) -> list[str]:
    """The planners of ``pool`` that are among ``planners``, in pool order."""
    return [p for p in pool if p in planners]


def evaluate_claims(
    frame: pd.DataFrame,
    protocol: str,
    hand: str,
    *,
    method: str = COTOGRASP,
    resamples: int = intervals.BOOTSTRAP_RESAMPLES,
) -> list[Claim]:
    """Claims (a)-(e) on the records of one (protocol, hand) (a metrics frame), with
    ``method`` as the paper's CoToGrasp (any other than ``cotograsp``: (c) is left out, see
    the module docstring)."""
    tester = _Tester(frame, resamples, method)
    where = (protocol, hand)
    claims = [_claim_a(tester, method, where), _claim_b(tester, method, where)]
    if method == COTOGRASP:  # the ablations remove a check from cotograsp: (c) is cotograsp's only
        claims.append(_claim_c(tester, method, where))
    claims += [_claim_d(tester, method, where), _claim_e(tester, method, where)]
    for claim in claims:
        _verdict(claim, tester.planners)
    return claims


def _claim_a(tester: _Tester, method: str, where: tuple[str, str]) -> Claim:
    """(a) paper Table 2 (no filter): unconditioned planners collapse to power grasps."""
    planners = tester.planners
    a = Claim("a", f"Unconditioned planners ({', '.join(UNCONDITIONED)}) collapse to power grasps: lower H_TC "
              f"and a higher Power share than {method}", *where, "none", method)
    present = _present(UNCONDITIONED, planners)
    a.absent = [p for p in UNCONDITIONED if p not in planners]
    for planner in present or list(UNCONDITIONED):
        a.comparisons.append(tester.compare("none", "H_TC", method, planner, paper_table="table2"))
        a.comparisons.append(tester.compare("none", "power_share", planner, method))
    return a


def _claim_b(tester: _Tester, method: str, where: tuple[str, str]) -> Claim:
    """(b) paper Tables 2 and 3: cotograsp has the highest H_TC, and a TC above Dexonomy's."""
    planners = tester.planners
    b = Claim("b", f"{method} has the highest H_TC and a TC (the paper's, TC_paper) above "
              "dexonomy-style", *where, "compatible", method)
    rivals = [m["planner"] for m in paper_numbers.methods().values() if m["planner"] and m["planner"] not in (COTOGRASP, method)]
    present = _present(rivals, planners)
    b.absent = list(dict.fromkeys(p for p in rivals if p not in planners))
    for planner in present:
        table = "table2" if planner in UNCONDITIONED else "table3"
        b.comparisons.append(tester.compare("compatible", "H_TC", method, planner, paper_table=table))
    b.comparisons.append(tester.compare("compatible", "TC_paper", method, DEXONOMY, paper_table="table3"))
    b.comparisons.append(tester.compare("compatible", "TC", method, DEXONOMY, counted=False))
    return b


def _claim_c(tester: _Tester, method: str, where: tuple[str, str]) -> Claim:
    """(c) paper Table 3: the label-consistency check is the most valuable filter."""
    c = Claim("c", "The label-consistency check is the most valuable filter: cotograsp-no-check "
              "drops SR and TC the most (vs cotograsp-no-label-check, cotograsp-no-fc)",
              *where, "compatible")
    no_check, *other_ablations = ABLATIONS
    for statistic in ("SR_avg_topo", "TC_paper"):
        c.comparisons.append(tester.compare("compatible", statistic, method, no_check, paper_table="table3"))
        for ablation in other_ablations:
            c.comparisons.append(tester.compare("compatible", statistic, ablation, no_check, paper_table="table3"))
        c.comparisons.append(
            tester.compare("compatible", statistic, "cotograsp-no-fc", "cotograsp-no-label-check",
                           counted=False, paper_table="table3")
        )
    return c


def _claim_d(tester: _Tester, method: str, where: tuple[str, str]) -> Claim:
    """(d) paper Supp. Mat. I table: post-physics TC below pre-physics TC while H_TC rises."""
    d = Claim("d", f"{method}'s post-physics TC is below its pre-physics TC while H_TC rises",
              *where, "compatible", method)
    d.comparisons.append(tester.compare("compatible", "TC_pre", method, method, b_statistic="TC"))
    d.comparisons.append(tester.compare("compatible", "H_TC", method, method, b_statistic="H_TC_pre"))
    paper_pre, paper_post = _paper_value(COTOGRASP, "TC_pre", "supp_tc"), _paper_value(COTOGRASP, "TC_paper", "supp_tc")
    if paper_pre is not None and paper_post is not None:  # the paper's post TC is TC_paper
        d.comparisons[0].paper_a, d.comparisons[0].paper_b = paper_pre, paper_post
        d.comparisons[0].paper_direction = "yes" if paper_pre > paper_post else "no"
    h_post, h_pre = _paper_value(COTOGRASP, "H_TC", "supp_tc"), _paper_value(COTOGRASP, "H_TC_pre", "supp_tc")
    if h_post is not None and h_pre is not None:
        d.comparisons[1].paper_a, d.comparisons[1].paper_b = h_post, h_pre
        d.comparisons[1].paper_direction = "yes" if h_post > h_pre else "no"
    for planner in tester.planners:  # the other conditioned planners, for the record
        conditioned = np.isfinite(tester.draws("compatible", planner, "TC")[0])
        if planner != method and conditioned:
            d.comparisons.append(tester.compare("compatible", "TC_pre", planner, planner, b_statistic="TC", counted=False))
    return d


def _claim_e(tester: _Tester, method: str, where: tuple[str, str]) -> Claim:
    """(e) paper Supp. Mat. I object-level table: SR retained on non-convex objects."""
    planners = tester.planners
    e = Claim("e", f"{method} keeps its SR better than the baselines on non-convex objects: "
              "SR retained = SR(c < 0.4) / SR(c > 0.9) above theirs", *where, "none", method)
    present = _present(CONVEXITY_BASELINES, planners)
    e.absent = [p for p in CONVEXITY_BASELINES if p not in planners]
    for planner in present or [DEXONOMY]:
        table = "text" if planner == "goag" else "supp_convexity"  # GOAG's is in the prose only
        e.comparisons.append(
            tester.compare("none", "sr_retained", method, planner, paper_table="supp_convexity", paper_table_b=table)
        )
    e.comparisons.append(tester.compare("none", "sr_low", method, DEXONOMY, counted=False, paper_table="supp_convexity"))
    return e


# --------------------------------------------------------------------------- output


def _fmt(statistic: str, value: float | None) -> str:
    if value is None or not np.isfinite(value):
        return "n/a"
    return f"{100.0 * value:.2f} %" if statistic in PERCENT else f"{value:.4f}"


def _side(statistic: str, planner: str) -> str:
    return f"{statistic}({planner})"


def comparison_text(c: Comparison) -> str:
    """One comparison in words, with its numbers."""
    left, right = _side(c.a_statistic, c.a), _side(c.b_statistic, c.b)
    unit_stat = c.a_statistic
    if c.outcome == "undefined":
        text = f"{left} - {right}: not tested ({c.reason})"
    else:
        diff = f"{100.0 * c.difference:+.2f} points" if unit_stat in PERCENT else f"{c.difference:+.4f}"
        interval = (
            f"[{100.0 * c.low:+.2f}, {100.0 * c.high:+.2f}]" if unit_stat in PERCENT else f"[{c.low:+.4f}, {c.high:+.4f}]"
        )
        text = (
            f"{left} = {_fmt(c.a_statistic, c.value_a)} vs {right} = {_fmt(c.b_statistic, c.value_b)}: "
            f"difference {diff}, 95 % CI {interval}, {c.outcome}"
        )
    if c.paper_direction:
        text += (
            f"; paper: {_fmt(c.a_statistic, c.paper_a)} vs {_fmt(c.b_statistic, c.paper_b)} "
            f"({'goes' if c.paper_direction == 'yes' else 'does not go'} the claimed way)"
        )
    if c.restricted and c.shared_objects:
        text += (
            f" (on the {c.shared_objects} objects both were run on: {c.a} has {c.objects_a}, "
            f"{c.b} {c.objects_b})"
        )
    if not c.counted:
        text += " (reported, not counted in the verdict)"
    return text


def claims_markdown(claims: Sequence[Claim], *, title: str = "The paper's claims, tested", preface: str = "") -> str:
    """``claims.md``: a verdict table, then one paragraph per claim and (protocol, hand);
    ``preface`` (a paragraph) goes under the title, before the method's description."""
    lines = [f"# {title}", ""] + ([preface, ""] if preface else [])
    lines += [__doc__.split("\n\n")[1].replace("\n", " "), ""]
    keys = list(dict.fromkeys((c.protocol, c.hand) for c in claims))
    ids = list(dict.fromkeys(c.id for c in claims))
    header = ["Claim", *(f"{p} / {h}" for p, h in keys)]
    lines += ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    for claim_id in ids:
        cells = [f"({claim_id})"]
        for key in keys:
            match = [c for c in claims if c.id == claim_id and (c.protocol, c.hand) == key]
            cells.append(match[0].verdict if match else "")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for protocol, hand in keys:
        lines += [f"## Protocol {protocol}, hand {hand}", ""]
        for claim in (c for c in claims if (c.protocol, c.hand) == (protocol, hand)):
            head = f"**({claim.id}) {claim.title}.** Verdict: **{claim.verdict}**"
            if claim.reason:
                head += f" ({claim.reason})"
            head += f". Filter: {claim.filter}."
            if claim.missing and claim.verdict != "not testable":
                head += f" Not in the run: {', '.join(claim.missing)}."
            lines += [head, ""]
            lines += [f"- {comparison_text(c)}" for c in claim.comparisons]
            lines.append("")
    return "\n".join(lines)


def _clean(value: Any) -> Any:
    if isinstance(value, float):
        return None if not math.isfinite(value) else round(value, 10)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def claims_json(claims: Sequence[Claim]) -> dict[str, Any]:
    """``claims.json``: every claim with its comparisons (NaN as null)."""
    return {"verdicts": list(VERDICTS), "claims": [_clean(asdict(c)) for c in claims]}
