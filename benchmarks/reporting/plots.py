"""The report's plots (matplotlib, Agg): attempted vs effective topologies per planner and hand
(:func:`plot_type_freq`) and per-topology SR bars per hand (:func:`plot_per_topology_sr`).
PNGs carry no date or version, so the same records give the same files.

Part of :mod:`cotograsp_gym.benchmarks.report`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cotograsp_gym.benchmarks.reporting.tables import _groups
from cotograsp_gym import metrics
from cotograsp_gym.taxonomy import topology_ids

# --------------------------------------------------------------------------- plots


class FigureSection:
    """A report's plots section: the PNG paths written and the Markdown lines showing them."""

    def __init__(self) -> None:
        self.lines: list[str] = ["## Plots", ""]
        self.written: list[Path] = []

    def add(self, path: Path | None, alt: str) -> None:
        """Show the PNG at ``path`` (a plot made nothing where it is None)."""
        if path is not None:
            self.written.append(path)
            self.lines.append(f"![{alt}]({path.name})")

    def done(self) -> tuple[list[str], list[Path]]:
        return [*self.lines, ""], self.written


def _plot_setup():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"figure.dpi": 100, "savefig.dpi": 100, "font.size": 8})
    return plt


def _save(fig, path: Path) -> Path:
    fig.savefig(path, format="png", metadata={"Software": None})
    return path


def plot_type_freq(group: pd.DataFrame, title: str, path: Path) -> Path:
    """Attempted (requested) vs effective (post-physics label, ties 1/n) topologies among the
    successful grasps of one planner x hand (paper Fig. type_freq), with unknown and none."""
    plt = _plot_setup()
    attempted = metrics.requested_distribution(group)
    effective = metrics.effective_distribution(group)
    labels = sorted(
        set(topology_ids()) | set(attempted.index) | set(effective.index),
        key=metrics.topology_sort_key,
    )
    labels = [t for t in labels if t not in metrics.APART] + list(metrics.APART)
    x = np.arange(len(labels))
    fig, ax = plt.subplots(figsize=(10, 3.2))
    fig.subplots_adjust(left=0.06, right=0.99, top=0.9, bottom=0.22)
    if len(attempted):
        ax.bar(
            x - 0.2,
            [attempted.get(t, 0.0) for t in labels],
            0.4,
            color="tab:red",
            label="attempted",
        )
    ax.bar(
        x + 0.2 if len(attempted) else x,
        [effective.get(t, 0.0) for t in labels],
        0.4,
        color="tab:blue",
        label="effective",
    )
    ax.set_xticks(x, [t.upper() if t not in metrics.APART else t for t in labels], rotation=60)
    ax.set_ylabel("successful grasps")
    ax.set_title(title)
    ax.legend(loc="best")
    _save(fig, path)
    plt.close(fig)
    return path


def plot_per_topology_sr(variants: dict[str, pd.DataFrame], hand: str, path: Path) -> Path | None:
    """Per-topology SR bars of every conditioned planner of ``hand``, without and with the
    compatibility filter. None (nothing written) if no planner of the hand was conditioned."""
    series: dict[str, dict[str, pd.Series]] = {}
    for name, data in variants.items():
        per = {}
        for planner, h, group in _groups(data):
            if h != hand:
                continue
            sr = metrics.sr_per_topology(group)
            if not sr.empty:
                per[planner] = sr
        series[name] = per
    if not any(series.values()):
        return None
    plt = _plot_setup()
    planners = sorted({p for per in series.values() for p in per})
    labels = sorted(
        {t for per in series.values() for sr in per.values() for t in sr.index},
        key=metrics.topology_sort_key,
    )
    fig, axes = plt.subplots(len(series), 1, figsize=(10, 2.6 * len(series)), squeeze=False)
    width = 0.8 / max(1, len(planners))
    x = np.arange(len(labels))
    for ax, (name, per) in zip(axes[:, 0], series.items()):
        for i, planner in enumerate(planners):
            if planner in per:
                values = [100.0 * float(per[planner].get(t, np.nan)) for t in labels]
                ax.bar(x - 0.4 + width * (i + 0.5), np.nan_to_num(values), width, label=planner)
        ax.set_xticks(x, [t.upper() for t in labels], rotation=60)
        ax.set_ylabel("SR (%)")
        ax.set_ylim(0, 100)
        ax.set_title(f"{hand}: per-topology SR (filter: {name})")
        if per:
            ax.legend(loc="upper right", fontsize=7)
        else:
            ax.text(0.5, 0.5, "no records", transform=ax.transAxes, ha="center", va="center")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def plot_type_freq_panels(frame: pd.DataFrame, hand: str, path: Path) -> Path | None:
    """Attempted vs effective topologies among successful grasps, one panel per planner of
    ``hand`` (the paper's Supp. Mat. I type-frequency figure, for every planner); None if
    the hand has no records."""
    groups = [(planner, group) for planner, h, group in _groups(frame) if h == hand]
    if not groups:
        return None
    plt = _plot_setup()
    labels = [t for t in topology_ids()] + list(metrics.APART)
    x = np.arange(len(labels))
    fig, axes = plt.subplots(len(groups), 1, figsize=(10, 1.9 * len(groups) + 0.6), squeeze=False)
    for ax, (planner, group) in zip(axes[:, 0], groups):
        attempted = metrics.requested_distribution(group)
        effective = metrics.effective_distribution(group)
        total = max(1.0, float(effective.sum()))
        if len(attempted):
            ax.bar(x - 0.2, [100.0 * attempted.get(t, 0.0) / total for t in labels], 0.4, color="tab:red", label="attempted")
        ax.bar(x + 0.2 if len(attempted) else x, [100.0 * effective.get(t, 0.0) / total for t in labels], 0.4,
               color="tab:blue", label="effective")
        ax.set_ylabel("% of successes")
        ax.set_title(f"{planner} / {hand}: {int(group['success'].sum())} successful grasps", fontsize=8)
        ax.set_xticks(x, [t.upper() if t not in metrics.APART else t for t in labels], rotation=60)
        ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def plot_sr_by_convexity(frame: pd.DataFrame, hand: str, path: Path) -> Path | None:
    """SR per convexity class (c < 0.4, between, c > 0.9; paper Supp. Mat. I) per planner of
    ``hand``, with Wilson 95 % intervals; None if no object of the hand has a convexity."""
    from cotograsp_gym import intervals

    part = frame[(frame["hand"] == hand) & frame["convexity"].notna()]
    if part.empty:
        return None
    low, high = metrics.CONVEXITY_LOW, metrics.CONVEXITY_HIGH
    classes = (
        (f"c < {low}", part["convexity"] < low),
        (f"{low} <= c <= {high}", (part["convexity"] >= low) & (part["convexity"] <= high)),
        (f"c > {high}", part["convexity"] > high),
    )
    planners = sorted(set(part["planner"]))
    plt = _plot_setup()
    fig, ax = plt.subplots(figsize=(7, 3.2))
    width = 0.8 / len(classes)
    x = np.arange(len(planners))
    for i, (name, mask) in enumerate(classes):
        values, errors = [], [[], []]
        for planner in planners:
            rows = part[mask & (part["planner"] == planner)]
            n, k = len(rows), int(rows["success"].sum())
            sr = k / n if n else np.nan
            lo, hi = intervals.wilson_interval(k, n)
            values.append(100.0 * sr)
            errors[0].append(max(0.0, 100.0 * (sr - lo)) if n else 0.0)  # round-off can go < 0
            errors[1].append(max(0.0, 100.0 * (hi - sr)) if n else 0.0)
        ax.bar(x - 0.4 + width * (i + 0.5), np.nan_to_num(values), width, yerr=errors, capsize=2, label=name)
    ax.set_xticks(x, planners, rotation=20)
    ax.set_ylabel("SR (%)")
    ax.set_ylim(0, 100)
    ax.set_title(f"{hand}: SR by object convexity (c = V_obj / V_hull), 95 % Wilson")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def plot_tc_per_topology(frame: pd.DataFrame, hand: str, path: Path) -> Path | None:
    """TC per requested topology (top: per attempt; bottom: the paper's matched / successful)
    of every conditioned planner of ``hand``; None if none was conditioned."""
    series = {}
    for planner, h, group in _groups(frame):
        if h != hand:
            continue
        tc = metrics.tc_per_topology(group)
        if not tc.empty:
            series[planner] = (tc, metrics.tc_paper_per_topology(group))
    if not series:
        return None
    plt = _plot_setup()
    labels = sorted({t for tc, _ in series.values() for t in tc.index}, key=metrics.topology_sort_key)
    x = np.arange(len(labels))
    width = 0.8 / len(series)
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.2), squeeze=False)
    for row, name in enumerate(("TC per attempt (%)", "TC_paper: matched / successful (%)")):
        ax = axes[row, 0]
        for i, (planner, pair) in enumerate(sorted(series.items())):
            values = [100.0 * float(pair[row].get(t, np.nan)) for t in labels]
            ax.bar(x - 0.4 + width * (i + 0.5), np.nan_to_num(values), width, label=planner)
        ax.set_xticks(x, [t.upper() for t in labels], rotation=60)
        ax.set_ylabel(name, fontsize=7)
        ax.set_ylim(0, 100)
        ax.legend(loc="upper right", fontsize=7)
    axes[0, 0].set_title(f"{hand}: topology compliance per requested topology")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path
