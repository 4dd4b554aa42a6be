"""Pictures of an evaluation: the scenario x expert usage heatmap and one bar chart per scenario (PNG)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from envs.scenarios import get_scenario

__all__ = ["write_plots", "usage_heatmap"]


def usage_heatmap(fig, ax, grid, rows, columns, title: str) -> None:
    """Shares of decisions [rows x columns] in [0, 1] as an annotated heatmap with a colour bar."""
    image = ax.imshow(grid, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(columns)), columns, rotation=45, ha="right")
    ax.set_yticks(range(len(rows)), rows)
    for i, row in enumerate(grid):
        for j, v in enumerate(row):
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", color="w" if v < 0.6 else "k", fontsize=7)
    ax.set_title(title, fontsize=9)
    fig.colorbar(image, ax=ax, label="share of decisions")

def write_plots(results: dict[str, Any], out_dir: str | os.PathLike) -> list[Path]:
    """Scenario x expert and skill group x expert usage heatmaps (one panel per routed policy) and one
    bar chart per scenario (PNG)."""
    # Imported here, not at the top: matplotlib adds about 0.55 s to the ~3.5 s start-up of
    # expertad-eval-env (measured with `python -c "import matplotlib.figure"` on this project's
    # machine), and only --plots needs it. Figure (not pyplot): no global backend or figure state.
    from matplotlib.figure import Figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    policies = results["policies"]
    scenarios = results["config"]["scenarios"]
    routed = {label: res for label, res in policies.items() if res["overall"]["expert_usage"]}
    if routed:
        groups = list(next(iter(routed.values()))["groups"])
        # (file, rows, the results part the rows are keys of, title) of the two usage heatmaps
        for filename, rows, part, title in (("expert_usage_heatmap.png", scenarios, "scenarios", "expert usage"),
                                            ("expert_usage_by_skill_group.png", groups, "groups",
                                             "expert usage per skill group")):
            fig = Figure(figsize=(1.0 + 5.5 * len(routed), 1.5 + 0.5 * len(rows)))
            axes = fig.subplots(1, len(routed), squeeze=False)
            for ax, (label, res) in zip(axes[0], routed.items()):
                names = list(res["overall"]["expert_usage"])
                grid = [[res[part][r]["expert_usage"].get(n, 0.0) for n in names] for r in rows]
                usage_heatmap(fig, ax, grid, rows, names, f"{title}: {label}")
            fig.tight_layout()
            path = out / filename
            fig.savefig(path, dpi=100)
            written.append(path)
    metric_keys = [("driving_score", "DS"), ("success_rate", "SR"), ("collision_rate", "CR"), ("route_completion", "RC")]
    for name in scenarios:
        panels = 2 if routed else 1
        fig = Figure(figsize=(5.5 * panels, 3.6))
        axes = fig.subplots(1, panels, squeeze=False)
        ax = axes[0][0]
        width = 0.8 / max(len(policies), 1)
        for p, (label, res) in enumerate(policies.items()):
            s = res["scenarios"][name]
            values = [s[k] for k, _ in metric_keys]
            errors = []
            for k, _ in metric_keys:
                ci = s.get(f"{k}_ci")
                errors.append((s[k] - ci[0], ci[1] - s[k]) if ci else (0.0, 0.0))
            xs = [i + p * width for i in range(len(metric_keys))]
            ax.bar(xs, values, width, label=label, yerr=list(zip(*errors)), capsize=2)
        ax.set_xticks([i + width * (len(policies) - 1) / 2 for i in range(len(metric_keys))], [t for _, t in metric_keys])
        ax.set_ylim(0, 1.05)
        ax.set_title(f"{name} ({get_scenario(name).skill})", fontsize=9)
        ax.legend(fontsize=7)
        if routed:
            ax = axes[0][1]
            width = 0.8 / len(routed)
            for p, (label, res) in enumerate(routed.items()):
                usage = res["scenarios"][name]["expert_usage"]
                ax.bar([i + p * width for i in range(len(usage))], list(usage.values()), width, label=label)
                ax.set_xticks(range(len(usage)), list(usage), rotation=45, ha="right", fontsize=7)
            ax.set_ylim(0, 1.05)
            ax.set_title("share of decisions per expert", fontsize=9)
        fig.tight_layout()
        path = out / f"scenario_{name}.png"
        fig.savefig(path, dpi=100)
        written.append(path)
    return written
