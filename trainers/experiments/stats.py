"""Seed-level intervals, paired tests and plain verdicts for the paper's claims (scipy.stats).

- `seed_level(rows, metric)`: per training seed the mean over its episodes, then the mean over seeds
  with a Student-t 95 % interval over seeds (the seed is the unit that was replicated).
- `episode_test(a, b, metric)`: episodes paired on (training seed, split, scenario, evaluation seed);
  binary outcomes (collision, success) get the exact sign test on the discordant pairs (McNemar's
  exact test), continuous ones the Wilcoxon signed-rank test; two-sided p-values.
- `seed_test(a, b)`: paired t-test over the training seeds' means (needs >= 2 seeds).
- `verdict(...)`: "holds" when the episode-level test is significant (p < alpha) in the claimed
  direction and the mean over seeds moves the same way; "does not hold" when either test is
  significant in the opposite direction (or the episode-level interval rules out `margin`);
  otherwise, or with fewer than 2 training seeds, "undecided at this sample size".
- `mutual_information(rows)`: MI [bits] between expert choice and scenario from the expert counts,
  with a permutation test (scenario labels shuffled over episodes).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from scipy import stats as sps

from trainers.evaluation.stats import mean_interval, sign_test

__all__ = ["BINARY", "HOLDS", "FAILS", "UNDECIDED", "metric_value", "seed_level", "episode_test", "seed_test",
           "paired_calls_test", "verdict", "evaluate_claim", "combine", "mutual_information"]

BINARY = ("collision", "success")
HOLDS, FAILS, UNDECIDED = "holds", "does not hold", "undecided at this sample size"


def metric_value(row: dict[str, Any], metric: str) -> float:
    value = row[metric]
    return float(bool(value)) if metric in BINARY else float(value)


def seed_level(rows: Iterable[dict[str, Any]], metric: str) -> dict[str, Any]:
    """{"per_seed": {seed: mean}, "mean", "ci", "seeds"} over the training seeds of `rows`."""
    by_seed: dict[int, list[float]] = defaultdict(list)
    for r in rows:
        by_seed[int(r["seed"])].append(metric_value(r, metric))
    per_seed = {s: sum(v) / len(v) for s, v in sorted(by_seed.items()) if v}
    mean, ci = mean_interval(list(per_seed.values()))
    return {"per_seed": per_seed, "mean": mean, "ci": None if ci is None else list(ci), "seeds": len(per_seed)}


def _key(r: dict[str, Any]) -> tuple:
    return (int(r["seed"]), r["split"], r["scenario"], int(r["eval_seed"]))


def _paired_differences(diffs: Sequence[float], binary: bool) -> dict[str, Any]:
    mean, ci = mean_interval(list(diffs))
    out: dict[str, Any] = {"pairs": len(diffs), "mean_diff": mean, "mean_diff_ci": None if ci is None else list(ci)}
    if binary:
        s = sign_test(diffs)
        out.update(test="exact sign test (discordant pairs)", p_value=s["p_value"], b_higher=s["wins"],
                   b_lower=s["losses"], ties=s["ties"])
    else:
        nonzero = [d for d in diffs if d != 0]
        if len(nonzero) == 0:
            p = 1.0
        else:
            p = float(sps.wilcoxon(nonzero, zero_method="wilcox", alternative="two-sided").pvalue)
        out.update(test="Wilcoxon signed-rank", p_value=p, b_higher=sum(d > 0 for d in diffs),
                   b_lower=sum(d < 0 for d in diffs), ties=len(diffs) - len(nonzero))
    return out


def episode_test(rows_a: Sequence[dict], rows_b: Sequence[dict], metric: str) -> dict[str, Any]:
    """B minus A on the episodes both ran (same training seed, split, scenario and evaluation seed)."""
    index = {_key(r): r for r in rows_a}
    diffs = [metric_value(r, metric) - metric_value(index[_key(r)], metric) for r in rows_b if _key(r) in index]
    return _paired_differences(diffs, metric in BINARY)


def seed_test(per_seed_a: dict[int, float], per_seed_b: dict[int, float]) -> dict[str, Any]:
    """Paired t-test of B minus A over the training seeds both have."""
    seeds = sorted(set(per_seed_a) & set(per_seed_b))
    diffs = [per_seed_b[s] - per_seed_a[s] for s in seeds]
    mean, ci = mean_interval(diffs)
    out: dict[str, Any] = {"seeds": len(seeds), "mean_diff": mean, "mean_diff_ci": None if ci is None else list(ci),
                           "test": "paired t-test over training seeds", "p_value": None}
    if len(seeds) >= 2:
        if all(d == diffs[0] for d in diffs):
            out["p_value"] = 1.0 if diffs[0] == 0 else 0.0
        else:
            out["p_value"] = float(sps.ttest_rel([per_seed_b[s] for s in seeds], [per_seed_a[s] for s in seeds]).pvalue)
    return out


def paired_calls_test(calls_a: dict[int, list[float]], calls_b: dict[int, list[float]]) -> tuple[dict, dict]:
    """Latency: per-call timings paired by interleaving round (episode level) and per-seed medians (seed level)."""
    diffs, med_a, med_b = [], {}, {}
    for seed in sorted(set(calls_a) & set(calls_b)):
        a, b = calls_a[seed], calls_b[seed]
        diffs += [y - x for x, y in zip(a, b)]
        med_a[seed], med_b[seed] = float(np.median(a)), float(np.median(b))
    call_level = _paired_differences(diffs, binary=False)
    call_level["test"] = "Wilcoxon signed-rank on interleaved calls"
    return call_level, seed_test(med_a, med_b)


def verdict(better: str, ep: dict[str, Any], seed: dict[str, Any], alpha: float,
            margin: float | None = None) -> tuple[str, str]:
    """(verdict, reason) for a claim that B is `better` ('lower' / 'higher') than A."""
    sign = 1.0 if better == "higher" else -1.0
    n_seeds = int(seed.get("seeds", 0))
    good_ep = sign * (ep.get("mean_diff") if ep.get("pairs") else math.nan)
    good_seed = sign * seed["mean_diff"] if seed.get("mean_diff") is not None else math.nan
    p_ep, p_seed = ep.get("p_value"), seed.get("p_value")
    if not ep.get("pairs"):
        return UNDECIDED, "no paired episodes"
    if n_seeds < 2:
        return UNDECIDED, "fewer than 2 training seeds"
    if p_ep is not None and p_ep < alpha and good_ep < 0:
        return FAILS, f"significant in the opposite direction (p = {p_ep:.3g})"
    if p_seed is not None and p_seed < alpha and good_seed < 0:
        return FAILS, f"significant over training seeds in the opposite direction (p = {p_seed:.3g})"
    if p_ep is not None and p_ep < alpha and good_ep > 0:
        if good_seed > 0:
            return HOLDS, f"p = {p_ep:.3g} over paired episodes; the mean over {n_seeds} seeds agrees"
        return UNDECIDED, "significant over episodes, but the mean over training seeds disagrees"
    ci = ep.get("mean_diff_ci")
    if margin is not None and ci is not None:
        best_case = max(sign * ci[0], sign * ci[1])
        if best_case < margin:
            return FAILS, f"the 95 % interval rules out an improvement of {margin}"
    return UNDECIDED, f"p = {p_ep:.3g} over paired episodes" if p_ep is not None else "no test"


def evaluate_claim(claim: dict[str, Any], rows_by_variant: dict[str, list[dict]], alpha: float,
                   latency_calls: dict[str, dict[int, list[float]]] | None = None) -> dict[str, Any]:
    """Everything about one claim: seed-level means, both tests, the relative change and the verdict."""
    a, b, metric = claim["a"], claim["b"], claim["metric"]
    out: dict[str, Any] = {k: claim.get(k) for k in ("id", "text", "a", "b", "metric", "better", "split",
                                                    "paper_effect", "margin")}
    if a not in rows_by_variant or b not in rows_by_variant:
        out.update(verdict="not run", reason="a variant of this claim is not in this size")
        return out
    if metric == "latency":
        calls = latency_calls or {}
        ep, seed = paired_calls_test(calls.get(a, {}), calls.get(b, {}))
        mean_a = float(np.mean([np.median(v) for v in calls.get(a, {}).values()])) if calls.get(a) else math.nan
        mean_b = float(np.mean([np.median(v) for v in calls.get(b, {}).values()])) if calls.get(b) else math.nan
    else:
        split = claim.get("split")
        ra = [r for r in rows_by_variant[a] if split is None or r["split"] == split]
        rb = [r for r in rows_by_variant[b] if split is None or r["split"] == split]
        la, lb = seed_level(ra, metric), seed_level(rb, metric)
        ep, seed = episode_test(ra, rb, metric), seed_test(la["per_seed"], lb["per_seed"])
        mean_a, mean_b = la["mean"], lb["mean"]
    out.update(mean_a=mean_a, mean_b=mean_b, episode_level=ep, seed_level=seed,
               relative_change=(mean_b - mean_a) / abs(mean_a) if mean_a and math.isfinite(mean_a) else None)
    out["verdict"], out["reason"] = verdict(claim["better"], ep, seed, alpha, claim.get("margin"))
    return out


def combine(compound: dict[str, Any], results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """A claim made of several: holds if all hold, does not hold if any does not, else undecided."""
    parts = [results[i]["verdict"] for i in compound["all_of"]]
    if all(p == HOLDS for p in parts):
        v = HOLDS
    elif any(p == FAILS for p in parts):
        v = FAILS
    elif any(p == "not run" for p in parts):
        v = "not run"
    else:
        v = UNDECIDED
    return {"id": compound["id"], "text": compound.get("text"), "all_of": list(compound["all_of"]), "verdict": v,
            "reason": ", ".join(f"{i}: {results[i]['verdict']}" for i in compound["all_of"])}


def _mi_bits(joint: np.ndarray) -> float:
    total = joint.sum()
    if total <= 0:
        return 0.0
    p = joint / total
    ps, pe = p.sum(1, keepdims=True), p.sum(0, keepdims=True)
    nz = p > 0
    return float((p[nz] * np.log2(p[nz] / (ps @ pe)[nz])).sum())


def mutual_information(rows: Sequence[dict[str, Any]], label: str = "scenario", permutations: int = 2000,
                       seed: int = 0) -> dict[str, Any]:
    """MI [bits] between the expert a decision selects and the episode's `label`, with a permutation p-value.

    Every expert selection of every decision counts once (a top-k decision selects k experts);
    the permutation test shuffles the labels over episodes, keeping each episode's counts together."""
    rows = [r for r in rows if r.get("expert_counts")]
    if not rows:
        return {"mi_bits": None, "reason": "no routed episodes"}
    labels = sorted({r[label] for r in rows})
    counts = np.array([r["expert_counts"] for r in rows], dtype=float)
    lab = np.array([labels.index(r[label]) for r in rows])

    def joint_of(assign: np.ndarray) -> np.ndarray:
        joint = np.zeros((len(labels), counts.shape[1]))
        np.add.at(joint, assign, counts)
        return joint

    joint = joint_of(lab)
    mi = _mi_bits(joint)
    p_label = joint.sum(1) / joint.sum()
    h_label = max(0.0, float(-(p_label[p_label > 0] * np.log2(p_label[p_label > 0])).sum())) + 0.0
    rng = np.random.default_rng(seed)
    exceed = sum(_mi_bits(joint_of(rng.permutation(lab))) >= mi - 1e-12 for _ in range(permutations))
    return {"mi_bits": mi, "label": label, "labels": labels, "h_label_bits": h_label,
            "normalised": mi / h_label if h_label > 0 else None, "episodes": len(rows),
            "permutations": permutations,
            "p_value": (1 + exceed) / (1 + permutations) if permutations else None}
