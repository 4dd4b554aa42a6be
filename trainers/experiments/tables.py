"""table.md: the paper's table for the experiment, seed-level means with 95 % intervals, and the verdicts."""

from __future__ import annotations

import math
from typing import Any

from expertad.contract import SKILL_GROUPS
from trainers.experiments.stats import seed_level

__all__ = ["markdown_table", "METRIC_COLUMNS"]

METRIC_COLUMNS = (("driving_score", "DS ↑", False), ("success", "SR ↑", True), ("collision", "CR ↓", True),
                  ("route_completion", "RC ↑", False))


def _num(x: float | None, digits: int = 2, percent: bool = False) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{100 * x:.0f}%" if percent else f"{x:.{digits}f}"


def _cell(summary: dict[str, Any], percent: bool) -> str:
    text = _num(summary["mean"], percent=percent)
    ci = summary.get("ci")
    if ci is not None:
        lo, hi = (max(0.0, ci[0]), min(1.0, ci[1]))
        text += f" [{_num(lo, percent=percent)}, {_num(hi, percent=percent)}]".replace("%", "") if percent \
            else f" [{_num(lo)}, {_num(hi)}]"
    return text


def _p(x: float | None) -> str:
    return "—" if x is None else f"{x:.3g}"


def _metrics_table(variants: list[str], rows: dict[str, list[dict]], split: str, groups: list[str] | None,
                   costs: dict[str, dict[str, Any]] | None) -> list[str]:
    head = ["variant", "seeds", "episodes"] + [t for _, t, _ in METRIC_COLUMNS]
    if costs:
        head += ["latency [ms]", "GFLOPs", "params"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for v in variants:
        rs = [r for r in rows.get(v, []) if r["split"] == split]
        if not rs:
            continue
        cols = [v, str(len({r["seed"] for r in rs})), str(len(rs))]
        cols += [_cell(seed_level(rs, m), pct) for m, _, pct in METRIC_COLUMNS]
        if costs:
            c = costs.get(v, {})
            cols += [_num(c.get("latency_ms")), _num(c.get("gflops"), 4),
                     f"{c['params']:,}" if c.get("params") else "—"]
        lines.append("| " + " | ".join(cols) + " |")
    if groups:
        lines += ["", f"Per skill group ({split}; DS / SR / CR / RC, means over training seeds):", ""]
        head = ["variant"] + groups
        lines += ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
        for v in variants:
            rs = [r for r in rows.get(v, []) if r["split"] == split]
            if not rs:
                continue
            cols = [v]
            for g in groups:
                gr = [r for r in rs if r["skill"] == g]
                if not gr:
                    cols.append("—")
                    continue
                m = [seed_level(gr, k)["mean"] for k, _, _ in METRIC_COLUMNS]
                cols.append(f"{m[0]:.2f} / {100 * m[1]:.0f}% / {100 * m[2]:.0f}% / {m[3]:.2f}")
            lines.append("| " + " | ".join(cols) + " |")
    return lines


def _claims_table(claims: list[dict[str, Any]], compound: list[dict[str, Any]]) -> list[str]:
    if not claims:
        return []
    lines = ["## Claims", "", "| claim | A → B | metric | A | B | change | episodes: p (test) | seeds: p | verdict |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in claims:
        if c.get("verdict") == "not run":
            lines.append(f"| {c['text']} | {c['a']} → {c['b']} | {c['metric']} | | | | | | not run |")
            continue
        ep, sd = c["episode_level"], c["seed_level"]
        change = "—" if c.get("relative_change") is None else f"{100 * c['relative_change']:+.0f}%"
        if c.get("paper_effect") is not None:
            change += f" (paper {100 * c['paper_effect']:+.0f}%)"
        lines.append(f"| {c['text']} | {c['a']} → {c['b']} | {c['metric']}{' (' + c['split'] + ')' if c.get('split') else ''} "
                     f"| {_num(c['mean_a'], 3)} | {_num(c['mean_b'], 3)} | {change} | {_p(ep.get('p_value'))} "
                     f"({ep.get('pairs', 0)} pairs, {ep.get('test', '')}) | {_p(sd.get('p_value'))} ({sd.get('seeds', 0)}) "
                     f"| **{c['verdict']}** — {c['reason']} |")
    for c in compound:
        lines.append(f"| {c['text']} | | | | | | | | **{c['verdict']}** — {c['reason']} |")
    return lines + [""]


def _usage_table(usage: dict[str, dict[str, float]], mi: dict[str, dict[str, Any]]) -> list[str]:
    if not usage:
        return []
    names = list(next(iter(usage.values())))
    lines = ["## Expert usage (share of decisions selecting each expert)", "",
             "| skill group | " + " | ".join(names) + " |", "|" + " --- |" * (len(names) + 1)]
    for g, shares in usage.items():
        lines.append(f"| {g} | " + " | ".join(f"{shares.get(n, 0.0):.2f}" for n in names) + " |")
    for label, m in mi.items():
        if m.get("mi_bits") is None:
            continue
        lines += ["", f"Mutual information between expert choice and {label}: **{m['mi_bits']:.3f} bits** "
                      f"(normalised by H({label}) = {m['h_label_bits']:.2f} bits: {_num(m['normalised'], 3)}); "
                      f"permutation test over {m['episodes']} episodes, {m['permutations']} shuffles: "
                      f"p = {_p(m['p_value'])}."]
    return lines + [""]


def markdown_table(plan, rows: dict[str, list[dict]], costs: dict[str, dict[str, Any]], claims: list[dict],
                   compound: list[dict], usage: dict[str, dict[str, float]] | None = None,
                   mi: dict[str, dict[str, Any]] | None = None) -> str:
    recipe = plan.recipe
    seeds = sorted({r["seed"] for rs in rows.values() for r in rs})
    lines = [f"# {plan.title}", "",
             f"Size `{plan.size}`: training seeds {seeds}; data {', '.join(plan.data_paths)} "
             f"({', '.join(recipe['data']['collect']['scenarios'])}); BC {recipe['bc'].get('train', {}).get('epochs')} epochs, "
             f"DAgger {recipe['dagger'].get('rounds', 0)} rounds; PPO {recipe['ppo']['total_frames']} frames. "
             "Closed loop, deterministic actions; every cell on the same evaluation seeds. Cells are means over "
             "training seeds with a Student-t 95 % interval over seeds (none for one seed).", ""]
    groups = [g for g in SKILL_GROUPS if any(r["skill"] == g for rs in rows.values() for r in rs)] \
        if plan.kind == "table1" else None
    for split, s in plan.splits.items():
        over = f", overrides {s['overrides']}" if s.get("overrides") else ""
        lines += [f"## {split}: {', '.join(s['scenarios'])} ({s['episodes']} episodes per scenario, seeds "
                  f"{s['seed']}–{s['seed'] + s['episodes'] - 1}{over})", ""]
        lines += _metrics_table(list(plan.variants), rows, split, groups, costs if plan.kind == "table1" else None)
        lines.append("")
    if plan.kind != "table1" and costs:
        lines += ["Model: " + "; ".join(f"{v} {c['params']:,} params, {c['gflops']:.4f} GFLOPs, "
                                        f"{_num(c.get('latency_ms'))} ms" for v, c in costs.items()), ""]
    lines += _claims_table(claims, compound)
    lines += _usage_table(usage or {}, mi or {})
    lines += ["Latency: median of interleaved batch-1 forwards of the trained models, one thread, wall clock "
              "on a shared machine. GFLOPs: torch FlopCounterMode per decision. Verdict rule: "
              "docs/experiments.md.", ""]
    return "\n".join(lines)
