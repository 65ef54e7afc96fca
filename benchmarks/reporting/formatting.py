"""How the report prints numbers and tables: percentages, decimals, intervals, integers and
Markdown tables; an undefined value prints as :data:`NA` (empty in the CSVs).

Part of :mod:`cotograsp_gym.benchmarks.report`, which re-exports these helpers.
"""

from __future__ import annotations

import math
import re
from typing import Any

import pandas as pd

NA = "n/a"  # how an undefined value prints in summary.md (empty in the CSVs)


# --------------------------------------------------------------------------- formatting


def _finite(x: Any) -> bool:
    try:
        return x is not None and math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def pct(x: Any) -> str:
    """A fraction as a percentage with 2 decimals (paper style), "" if undefined."""
    return f"{100.0 * float(x):.2f}" if _finite(x) else ""


def dec(x: Any, digits: int = 4) -> str:
    """A number with fixed decimals, "" if undefined."""
    return f"{float(x):.{digits}f}" if _finite(x) else ""


def pct_interval(x: Any, low: Any, high: Any) -> str:
    """A percentage with its 95 % interval, e.g. "6.90 [4.52, 9.38]"; "" if undefined."""
    if not _finite(x):
        return ""
    if not (_finite(low) and _finite(high)):
        return pct(x)
    return f"{pct(x)} [{pct(low)}, {pct(high)}]"


def integer(x: Any) -> str:
    return str(int(x)) if _finite(x) else ""


def markdown_table(frame: pd.DataFrame) -> str:
    """A frame of strings as a GitHub Markdown table (empty cells print as n/a)."""
    if frame.empty:
        return "_(no rows)_\n"

    def cell(value: Any) -> str:
        text = "" if value is None else str(value)
        return (text or NA).replace("|", "\\|").replace("\n", " ")

    lines = [
        "| " + " | ".join(cell(c) for c in frame.columns) + " |",
        "| " + " | ".join("---" for _ in frame.columns) + " |",
    ]
    lines += [
        "| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)
    ]
    return "\n".join(lines) + "\n"


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"
