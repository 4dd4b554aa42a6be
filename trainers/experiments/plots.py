"""The PNGs of an experiment (matplotlib's Agg canvas through `Figure`, no pyplot state).

- `metrics.png`: DS / SR / CR / RC per variant (means over training seeds, 95 % seed-level
  intervals as error bars), one panel per evaluation split.
- `specialisation.png`: expert choice x skill group heatmap (shares of decisions).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from trainers.evaluation.plots import usage_heatmap as draw_heatmap
from trainers.experiments.stats import seed_level
from trainers.experiments.tables import METRIC_COLUMNS

__all__ = ["metrics_plot", "usage_heatmap"]


def metrics_plot(variants: list[str], rows: dict[str, list[dict]], splits: list[str], path: Path) -> Path:
    fig = Figure(figsize=(1.5 + 4.5 * len(splits), 3.8))
    axes = fig.subplots(1, len(splits), squeeze=False)[0]
    width = 0.8 / max(1, len(variants))
    for ax, split in zip(axes, splits):
        for i, v in enumerate(variants):
            rs = [r for r in rows.get(v, []) if r["split"] == split]
            if not rs:
                continue
            means, errs = [], [[], []]
            for metric, _, _ in METRIC_COLUMNS:
                s = seed_level(rs, metric)
                means.append(s["mean"])
                lo, hi = s["ci"] if s["ci"] else (s["mean"], s["mean"])
                errs[0].append(max(0.0, s["mean"] - max(lo, 0.0)))
                errs[1].append(max(0.0, min(hi, 1.0) - s["mean"]))
            ax.bar([j + i * width for j in range(len(METRIC_COLUMNS))], means, width, yerr=errs, capsize=2, label=v)
        ax.set_xticks([j + width * (len(variants) - 1) / 2 for j in range(len(METRIC_COLUMNS))],
                      [t for _, t, _ in METRIC_COLUMNS])
        ax.set_ylim(0, 1.05)
        ax.set_title(split, fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def usage_heatmap(usage: dict[str, dict[str, float]], title: str, path: Path) -> Path | None:
    if not usage:
        return None
    groups = list(usage)
    names = list(next(iter(usage.values())))
    grid = [[usage[g].get(n, 0.0) for n in names] for g in groups]
    fig = Figure(figsize=(2.0 + 0.8 * len(names), 1.5 + 0.5 * len(groups)))
    ax = fig.subplots()
    draw_heatmap(fig, ax, grid, groups, names, title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def usage_by(rows: list[dict[str, Any]], label: str, names: list[str]) -> dict[str, dict[str, float]]:
    """Share of decisions selecting each expert, per value of `label` (skill, scenario)."""
    out: dict[str, dict[str, float]] = {}
    for value in sorted({r[label] for r in rows if r.get("expert_counts")}):
        rs = [r for r in rows if r[label] == value and r.get("expert_counts")]
        decisions = sum(r["steps"] for r in rs)
        totals = [sum(r["expert_counts"][i] for r in rs) for i in range(len(names))]
        out[value] = {n: (t / decisions if decisions else 0.0) for n, t in zip(names, totals)}
    return out
