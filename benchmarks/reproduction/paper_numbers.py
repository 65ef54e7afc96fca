"""The paper's numbers as data: ``benchmarks/reproduction/paper_numbers.json``, read and checked.

    python -m cotograsp_gym.benchmarks.reproduction.paper_numbers            # the paper's tables as Markdown

Each number is typed once, in the JSON file, with its table (LaTeX label, name, caption),
the paper's column, our metric name (a column of :func:`cotograsp_gym.metrics.summarise`,
``SR_<topology>`` for a per-topology SR, ``convexity.<key>`` for
:func:`cotograsp_gym.metrics.convexity_analysis`), the method and our planner for it (None
where the project has no such planner), the hand, the paper's object set and the
compatibility filter the paper applied. The comparison (:mod:`cotograsp_gym.benchmarks.reproduction.compare_paper`),
the claims (:mod:`cotograsp_gym.benchmarks.reproduction.claims`) and the README render from here; nothing else types a
paper number.

The file is found through the installed package (``importlib.resources``) and read as JSON:
loading it never executes code.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

import pandas as pd

from cotograsp_gym import metrics
from cotograsp_gym.errors import CoToGraspError

FILE = "paper_numbers.json"
UNITS = ("%", "", "s", "m", "rad")
FILTERS = ("none", "compatible")


class PaperNumbersError(CoToGraspError):
    """``paper_numbers.json`` is malformed (names the entry)."""


@dataclass(frozen=True)
class PaperNumber:
    """One number of the paper.

    Attributes:
        table: the table's id in the file (``table2``, ``table3``, ...).
        label: its LaTeX label (``tab:tax_unaware_stats``).
        table_name: how the paper names it ("Table 2").
        caption: its caption's short name.
        method: the paper's method name ("CoToGrasp").
        planner: our planner for it (``planners`` registry name), None if we have none.
        also_planners: other planners of ours that the comparison also sets beside the
            paper's number (the method's ``"also"`` list; CoToGrasp: the paper's own pipeline,
            ``cotograsp-no-verify``, beside ``cotograsp``).
        paper_column: the paper's column ("SR Power").
        metric: our metric name (see the module docstring).
        unit: "%" (the value is a percentage as printed), "" (a fraction / entropy), "s",
            "m" or "rad".
        value: the printed value, None where the paper prints only a bound.
        printed: the text as printed ("63.30"; ">1800" for a bound).
        lower_bound: the bound where the paper prints ">x" (else None).
        flag: the paper's own mark on the number (its dagger), else "".
        hand: the paper's hand for the table.
        object_set: key of ``object_sets`` (the paper's object set), None if unsaid.
        filter: "none" or "compatible" (the paper's compatibility filter, Supp. Mat. H).
        note: how the paper's column maps to ours, where it needs saying.
    """

    table: str
    label: str
    table_name: str
    caption: str
    method: str
    planner: str | None
    paper_column: str
    metric: str
    unit: str
    value: float | None
    printed: str
    lower_bound: float | None
    flag: str
    hand: str
    object_set: str | None
    filter: str | None
    note: str
    also_planners: tuple[str, ...] = ()

    @property
    def fraction(self) -> float | None:
        """The value on our scale (percentages as fractions), None for a bound."""
        if self.value is None:
            return None
        return self.value / 100.0 if self.unit == "%" else self.value


def _fail(where: str, what: str) -> PaperNumbersError:
    return PaperNumbersError(f"{FILE}: {where}: {what}")


def _printed(where: str, raw: Any) -> tuple[float, str]:
    """A number typed as the paper prints it ("63.30": a string keeps the trailing zero)."""
    if isinstance(raw, str):
        try:
            return float(raw), raw
        except ValueError:
            raise _fail(where, f"not a number: {raw!r}") from None
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        return float(raw), f"{raw}"
    raise _fail(where, f"a number (as printed, e.g. \"63.30\") or an object, got {raw!r}")


def _number(where: str, raw: Any) -> tuple[float | None, str, float | None, str]:
    """(value, printed, lower bound, flag) of one cell."""
    if isinstance(raw, dict):
        if "lower_bound" in raw:
            bound, _ = _printed(where, raw["lower_bound"])
            return None, str(raw.get("printed", f">{raw['lower_bound']}")), bound, str(raw.get("flag", ""))
        if "value" not in raw:
            raise _fail(where, f"a cell object needs a 'value' or a 'lower_bound', got {raw!r}")
        value, printed = _printed(where, raw["value"])
        return value, printed, None, str(raw.get("flag", ""))
    value, printed = _printed(where, raw)
    return value, printed, None, ""


def parse(data: Any) -> tuple[PaperNumber, ...]:
    """The numbers of a parsed ``paper_numbers.json`` (checked; see :class:`PaperNumber`).

    Raises:
        PaperNumbersError: naming the table, row and column of a malformed entry.
    """
    if not isinstance(data, dict):
        raise _fail("top level", "must be a JSON object")
    methods = data.get("methods")
    sets = data.get("object_sets")
    tables = data.get("tables")
    if not isinstance(methods, dict) or not isinstance(sets, dict) or not isinstance(tables, list):
        raise _fail("top level", "needs 'methods' and 'object_sets' objects and a 'tables' list")
    for name, method in methods.items():
        also = method.get("also", []) if isinstance(method, dict) else None
        if not isinstance(also, list) or not all(isinstance(a, str) and a for a in also):
            raise _fail(f"methods {name!r}", f"'also' must be a list of planner names, got {also!r}")
    out: list[PaperNumber] = []
    for t, table in enumerate(tables):
        where = f"tables[{t}]"
        if not isinstance(table, dict):
            raise _fail(where, "must be an object")
        for key in ("id", "label", "name", "caption", "hand", "columns", "rows"):
            if key not in table:
                raise _fail(where, f"lacks {key!r}")
        columns = {}
        for column in table["columns"]:
            if not isinstance(column, dict) or not {"paper", "metric", "unit"} <= set(column):
                raise _fail(f"{where} ({table['id']}) columns", f"each needs paper, metric, unit: {column!r}")
            if column["unit"] not in UNITS:
                raise _fail(f"{table['id']} column {column['paper']}", f"unit must be one of {UNITS}")
            columns[column["metric"]] = column
        for row in table["rows"]:
            method = row.get("method") if isinstance(row, dict) else None
            if method not in methods:
                raise _fail(f"{table['id']} row {row!r}", f"method must be one of {sorted(methods)}")
            for metric, raw in row.get("values", {}).items():
                if metric not in columns:
                    raise _fail(f"{table['id']} row {method}", f"{metric!r} is not a column of the table")
                column = columns[metric]
                value, printed, bound, flag = _number(f"{table['id']} {method} {metric}", raw)
                object_set = column.get("object_set", table.get("object_set"))
                filter_ = column.get("filter", table.get("filter"))
                if object_set is not None and object_set not in sets:
                    raise _fail(f"{table['id']} {metric}", f"object set {object_set!r} not in object_sets")
                if filter_ is not None and filter_ not in FILTERS:
                    raise _fail(f"{table['id']} {metric}", f"filter must be one of {FILTERS}")
                out.append(
                    PaperNumber(
                        table=str(table["id"]),
                        label=str(table["label"]),
                        table_name=str(table["name"]),
                        caption=str(table["caption"]),
                        method=str(method),
                        planner=methods[method].get("planner"),
                        paper_column=str(column["paper"]),
                        metric=str(metric),
                        unit=str(column["unit"]),
                        value=value,
                        printed=printed,
                        lower_bound=bound,
                        flag=flag,
                        hand=str(table["hand"]),
                        object_set=object_set,
                        filter=filter_,
                        note=str(column.get("note", "")),
                        also_planners=tuple(methods[method].get("also", [])),
                    )
                )
    return tuple(out)


@lru_cache(maxsize=1)
def _raw() -> dict[str, Any]:
    text = resources.files("cotograsp_gym.benchmarks.reproduction").joinpath(FILE).read_text(encoding="utf-8")
    return json.loads(text)


def load() -> tuple[PaperNumber, ...]:
    """Every number of the shipped ``paper_numbers.json``, in file order."""
    return parse(_raw())


def object_sets() -> dict[str, str]:
    """The paper's object sets: key -> description."""
    return dict(_raw()["object_sets"])


def methods() -> dict[str, dict[str, Any]]:
    """The paper's methods: name -> ``{"planner": ours or None, "also": [more of ours], "note": ...}``."""
    return {k: dict(v) for k, v in _raw()["methods"].items()}


def judging_planners(planners: Collection[str]) -> tuple[str, ...]:
    """The planners of ``planners`` whose successes decide the compatibility filter in our
    comparison with the paper: our planner for each of the paper's methods (not an ``also``
    planner, nor one the paper has no method for, such as ``template`` or ``cotograsp-rl``),
    so that running one more planner does not move the others' filtered numbers. None of
    them among ``planners``: all of ``planners`` (sorted)."""
    primary = {m["planner"] for m in methods().values() if m.get("planner")}
    judges = tuple(sorted(p for p in set(planners) if p in primary))
    return judges or tuple(sorted(set(planners)))


def compatible_frame(frame: pd.DataFrame) -> pd.DataFrame:
    """The paper's compatibility filter as our comparison with the paper applies it: a
    metrics frame without the (hand, object, topology) pairs on which none of
    :func:`judging_planners` succeeded (:func:`cotograsp_gym.metrics.apply_compatibility_filter`)."""
    return metrics.apply_compatibility_filter(frame, scope="all", judged_by=judging_planners(set(frame["planner"])))


def lookup(method: str, metric: str, table: str | None = None) -> PaperNumber:
    """The paper's number of ``method`` for ``metric`` (in ``table`` if given; else the first
    table that has it).

    Raises:
        KeyError: if the paper has no such number.
    """
    for number in load():
        if number.method == method and number.metric == metric and (table is None or number.table == table):
            return number
    raise KeyError(f"the paper has no {metric} for {method}" + (f" in {table}" if table else ""))


def tables_markdown(numbers: Sequence[PaperNumber] | None = None) -> str:
    """The paper's tables as Markdown, one section per table, rows = methods."""
    numbers = load() if numbers is None else numbers
    lines: list[str] = []
    order = list(dict.fromkeys(n.table for n in numbers))
    sets = object_sets()
    for table in order:
        part = [n for n in numbers if n.table == table]
        first = part[0]
        metrics = list(dict.fromkeys(n.metric for n in part))
        columns = {n.metric: n for n in part}
        lines += [f"### {first.table_name}: {first.caption} (`{first.label}`)", ""]
        scope = {n.object_set for n in part}
        sets_text = " / ".join(sets[s] for s in sorted(s for s in scope if s)) or "not stated"
        lines += [f"Hand: {first.hand}. The paper's object set: {sets_text} (not shipped here).", ""]
        header = ["Method", "Our planner", *(f"{columns[m].paper_column} ({columns[m].unit or '-'})" for m in metrics)]
        lines += ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
        for method in dict.fromkeys(n.method for n in part):
            cells = {n.metric: n.printed + (" (†)" if n.flag else "") for n in part if n.method == method}
            planner = next(n.planner for n in part if n.method == method) or "none"
            lines.append("| " + " | ".join([method, planner, *(cells.get(m, "") for m in metrics)]) + " |")
        notes = [f"{columns[m].paper_column}: {columns[m].note}" for m in metrics if columns[m].note]
        flags = sorted({n.flag for n in part if n.flag})
        lines += [""] + [f"- {text}" for text in notes + [f"(†) {f}" for f in flags]]
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    del argv
    sys.stdout.write(tables_markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
