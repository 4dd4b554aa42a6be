"""The evaluation report: the markdown tables and the JSON file.

`markdown_report(results)` writes the paper's Table 1 (metrics per policy), Table 2 (driving score
per skill group), a per-scenario table, the expert usage of routed policies and the paired
comparison; `open_loop_markdown` the open-loop table of `--dataset`; `write_json` everything, with
NaN / inf written as null (strict JSON).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from envs.scenarios import get_scenario
from expertad.contract import SKILL_GROUPS

__all__ = ["markdown_report", "open_loop_markdown", "write_json"]


def _fmt(value: float | None, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.{digits}f}"


def _with_ci(summary: dict[str, Any], key: str, digits: int = 2, percent: bool = False) -> str:
    scale = 100.0 if percent else 1.0
    value = summary[key] * scale
    ci = summary.get(f"{key}_ci")
    text = f"{value:.{0 if percent else digits}f}{'%' if percent else ''}"
    if ci is not None:
        lo, hi = ci[0] * scale, ci[1] * scale
        text += f" [{lo:.{0 if percent else digits}f}, {hi:.{0 if percent else digits}f}]"
    return text


def _table_head(title: str, columns: Sequence[str]) -> list[str]:
    """Markdown lines opening a titled table: blank, title, blank, header row, separator row."""
    return ["", title, "", "| " + " | ".join(columns) + " |", "| " + " | ".join("---" for _ in columns) + " |"]


def markdown_report(results: dict[str, Any]) -> str:
    """The paper's Table 1 (metrics per policy) and Table 2 (DS per skill group), per scenario, paired tests."""
    policies = results["policies"]
    cfg = results["config"]
    lines = [
        f"Closed loop: {len(cfg['scenarios'])} scenario(s) x {cfg['episodes']} episode(s), seeds "
        f"{cfg['seeds'][0]}..{cfg['seeds'][-1]}, {'deterministic' if cfg['deterministic'] else 'sampled'} actions"
        + (f", overrides {json.dumps(cfg['overrides'])}" if cfg["overrides"] else "")
        + ". Brackets: 95% CI (Wilson for rates, Student-t for means).",
    ]
    lines += _table_head("**Table 1 — overall**", ["policy", "episodes", "DS ↑", "SR ↑", "CR ↓", "RC ↑", "speed [m/s]",
                                                   "return", "TTC<1.5s ↓", "abs jerk [m/s³]", "latency [ms]"])
    for label, res in policies.items():
        o = res["overall"]
        lines.append(
            f"| {label} | {o['episodes']} | {_with_ci(o, 'driving_score')} | {_with_ci(o, 'success_rate', percent=True)} | "
            f"{_with_ci(o, 'collision_rate', percent=True)} | {_with_ci(o, 'route_completion')} | "
            f"{_with_ci(o, 'mean_speed', 1)} | {_with_ci(o, 'mean_return', 1)} | "
            f"{100 * o['ttc_violation_rate']:.1f}% | {_fmt(o['mean_abs_jerk'])} | "
            f"{_fmt(o['latency_ms']['median'], 2)} (p90 {_fmt(o['latency_ms']['p90'], 2)}) |"
        )
    groups = [g for g in SKILL_GROUPS if any(g in res["groups"] for res in policies.values())]
    lines += _table_head("**Table 2 — driving score per skill group**", ["policy", *groups, "overall"])
    for label, res in policies.items():
        cells = [_fmt(res["groups"][g]["driving_score"]) if g in res["groups"] else "–" for g in groups]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {_fmt(res['overall']['driving_score'])} |")
    lines += _table_head("**Per scenario**", ["scenario", "skill", "policy", "DS", "SR", "CR", "RC", "speed [m/s]",
                                              "return", "TTC<1.5s"])
    for name in cfg["scenarios"]:
        for label, res in policies.items():
            s = res["scenarios"][name]
            lines.append(
                f"| {name} | {get_scenario(name).skill} | {label} | {_with_ci(s, 'driving_score')} | "
                f"{100 * s['success_rate']:.0f}% | {100 * s['collision_rate']:.0f}% | {_fmt(s['route_completion'])} | "
                f"{_fmt(s['mean_speed'], 1)} | {_fmt(s['mean_return'], 1)} | {100 * s['ttc_violation_rate']:.1f}% |"
            )
    routed = {label: res for label, res in policies.items() if res["overall"]["expert_usage"]}
    if routed:
        names = list(next(iter(routed.values()))["overall"]["expert_usage"])
        lines += _table_head("**Expert usage (share of decisions selecting each expert)**", ["policy", "scenario", *names])
        for label, res in routed.items():
            for name in [*cfg["scenarios"], "overall"]:
                usage = res["overall" if name == "overall" else "scenarios"]
                usage = usage["expert_usage"] if name == "overall" else usage[name]["expert_usage"]
                lines.append(f"| {label} | {name} | " + " | ".join(_fmt(usage.get(n), 2) for n in names) + " |")
    if results["comparisons"]:
        lines += _table_head("**Paired comparison on shared seeds (B − A; sign test, ties dropped)**",
                             ["A", "B", "pairs", "ΔDS [95% CI]", "W/L/T", "p", "Δreturn [95% CI]", "p"])
        for comp in results["comparisons"]:
            o = comp["overall"]
            ds, ret = o["driving_score"], o["return"]

            def diff(d: dict[str, Any]) -> str:
                ci = d["mean_diff_ci"]
                return f"{d['mean_diff']:+.3f}" + (f" [{ci[0]:+.3f}, {ci[1]:+.3f}]" if ci else "")

            lines.append(
                f"| {comp['a']} | {comp['b']} | {o['pairs']} | {diff(ds)} | {ds['wins']}/{ds['losses']}/{ds['ties']} | "
                f"{ds['p_value']:.3f} | {diff(ret)} | {ret['p_value']:.3f} |"
            )
    return "\n".join(lines) + "\n"


def _finite(obj: Any) -> Any:
    """NaN / inf -> None, recursively (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def write_json(results: dict[str, Any], path: str | os.PathLike) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        json.dump(_finite(results), f, indent=2, allow_nan=False)


def open_loop_markdown(report: dict[str, Any]) -> str:
    lines = [
        f"Open loop on {report['dataset']} ({report['split']}, {report['transitions']} transitions): "
        "L2 [m] and planned-trajectory collision (cumulative) at 1/2/3 s, action accuracy.",
        "",
        "| policy | L2 1s | L2 2s | L2 3s | L2 mean | Col 1s | Col 2s | Col 3s | action acc. |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, m in report["policies"].items():
        cells = [_fmt(m.get(k)) for k in ("l2_1s", "l2_2s", "l2_3s", "l2_mean")]
        cells += [f"{100 * m[k]:.2f}%" if k in m else "–" for k in ("collision_1s", "collision_2s", "collision_3s")]
        cells.append(f"{100 * m['action_accuracy']:.1f}%" if "action_accuracy" in m else "–")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
