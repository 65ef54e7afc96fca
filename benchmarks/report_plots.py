"""The report's plots (matplotlib, Agg): attempted vs effective topologies per planner and hand
(:func:`plot_type_freq`) and per-topology SR bars per hand (:func:`plot_per_topology_sr`).
PNGs carry no date or version, so the same records give the same files.

Part of :mod:`benchmarks.report`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.report_tables import _groups
from cotograsp_gym import metrics
from cotograsp_gym.taxonomy import topology_ids

# --------------------------------------------------------------------------- plots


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
