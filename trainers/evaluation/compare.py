"""Paired comparisons between any two policies of a saved evaluation (`expertad-eval-env --json`).

    python -m trainers.evaluation.compare eval.json --pair bc bc+ppo --pair demonstrator(rule) bc+ppo \
        --markdown pairs.md

`expertad-eval-env` compares every policy with the first one; this compares the pairs you name, on
the (scenario, seed) episodes both ran, overall and per scenario: driving score, return and
collisions as B - A with 95 % intervals and the exact sign test (ties dropped), as
`metrics.paired_comparison`.

Several files are joined into one set of policies first, so that a slow baseline (the search
teacher) evaluated once can be paired with policies evaluated later on the same seeds:

    python -m trainers.evaluation.compare teacher.json students.json --pair "demonstrator(teacher)" bc \
        --merged-json all.json --merged-markdown all.md

Joined files must agree on the scenarios, seeds, overrides and action mode, and their policy labels
must differ; otherwise the error names the file and the field. `--exclude-scenario NAME` leaves a
scenario out of every file first (e.g. one whose definition changed between the evaluations).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Sequence

from expertad.errors import EXIT_BAD_INPUT, InputError
from envs.scenarios import get_scenario
from trainers.evaluation.metrics import EpisodeRecord, aggregate_policy, paired_comparison
from trainers.evaluation.report import markdown_report, write_json

__all__ = ["compare_pairs", "merge_results", "pairs_markdown", "without_scenarios", "main"]

#: what two evaluations must share for their episodes to be paired
SHARED_CONFIG = ("seeds", "overrides", "deterministic")


def _records(results: dict[str, Any], label: str) -> list[EpisodeRecord]:
    policies = results["policies"]
    if label not in policies:
        raise InputError(f"policy {label!r} is not in the results; expected one of {sorted(policies)}")
    return [EpisodeRecord.from_dict(r) for r in policies[label]["episode_records"]]


def without_scenarios(results: dict[str, Any], names: Sequence[str], source: str = "results") -> dict[str, Any]:
    """`results` without the episodes of scenarios `names`, every summary recomputed from the
    remaining episode records (no comparisons: pair them again). InputError for a name the
    evaluation does not hold."""
    drop = set(names)
    held = list(results["config"]["scenarios"])
    unknown = sorted(drop - set(held))
    if unknown:
        raise InputError(f"{source}: --exclude-scenario {', '.join(unknown)}: not in its scenarios {held}")
    config = {**results["config"], "scenarios": [n for n in held if n not in drop]}
    if "scenario_definitions" in config:
        config["scenario_definitions"] = {n: d for n, d in config["scenario_definitions"].items() if n not in drop}
    skill_of = {n: get_scenario(n).skill for n in config["scenarios"]}
    policies = {}
    for label, policy in results["policies"].items():
        records = [EpisodeRecord.from_dict(r) for r in policy["episode_records"] if r["scenario"] not in drop]
        policies[label] = {**policy, **aggregate_policy(records, skill_of),
                           "episode_records": [r.to_dict() for r in records]}
    return {"config": config, "policies": policies, "comparisons": []}


def merge_results(results: Sequence[dict[str, Any]], names: Sequence[str] | None = None) -> dict[str, Any]:
    """One evaluation holding every policy of `results` (saved `expertad-eval-env --json` dicts).

    The first file's config is kept (its scenario order too); every other file must have the same
    scenarios (as a set), seeds, overrides and action mode, and no label already seen. The joined
    results carry no `comparisons` (pair them with `compare_pairs`). `names` label the files in errors.
    """
    names = list(names) if names is not None else [f"results #{i}" for i in range(len(results))]
    if not results:
        raise InputError("no evaluation results to join")
    first = results[0]
    merged = {"config": dict(first["config"]), "policies": dict(first["policies"]), "comparisons": []}
    for name, other in zip(names[1:], results[1:]):
        cfg = other["config"]
        if set(cfg["scenarios"]) != set(first["config"]["scenarios"]):
            raise InputError(f"{name}: scenarios {sorted(cfg['scenarios'])} differ from {names[0]}'s "
                             f"{sorted(first['config']['scenarios'])}; joined evaluations must share them")
        for key in SHARED_CONFIG:
            if cfg.get(key) != first["config"].get(key):
                raise InputError(f"{name}: config {key}={cfg.get(key)!r} differs from {names[0]}'s "
                                 f"{first['config'].get(key)!r}; joined evaluations must share it")
        ours, theirs = first["config"].get("scenario_definitions"), cfg.get("scenario_definitions")
        if ours is not None and theirs is not None:  # files written before 2026-12-20 do not record them
            changed = sorted(n for n in set(ours) & set(theirs) if ours[n] != theirs[n])
            if changed:
                raise InputError(f"{name}: scenario(s) {', '.join(changed)} were defined otherwise than in "
                                 f"{names[0]} (config.scenario_definitions); their episodes cannot be paired")
        for label, policy in other["policies"].items():
            if label in merged["policies"]:
                raise InputError(f"{name}: policy label {label!r} is already in an earlier file; relabel one "
                                 f"(expertad-eval-env --labels)")
            merged["policies"][label] = policy
    return merged


def compare_pairs(results: dict[str, Any], pairs: Sequence[tuple[str, str]]) -> list[dict[str, Any]]:
    """[{"a", "b", "overall", "scenarios": {name: comparison}}] for each (A, B) label pair."""
    out = []
    for a_label, b_label in pairs:
        a, b = _records(results, a_label), _records(results, b_label)
        scenarios = list(results["config"]["scenarios"])
        out.append({"a": a_label, "b": b_label, "overall": paired_comparison(a, b),
                    "scenarios": {name: paired_comparison([r for r in a if r.scenario == name],
                                                          [r for r in b if r.scenario == name]) for name in scenarios}})
    return out


def _diff(d: dict[str, Any], digits: int = 3) -> str:
    ci = d["mean_diff_ci"]
    return f"{d['mean_diff']:+.{digits}f}" + (f" [{ci[0]:+.{digits}f}, {ci[1]:+.{digits}f}]" if ci else "")


def pairs_markdown(comparisons: list[dict[str, Any]]) -> str:
    """One table: a row per pair and scope (overall, then each scenario)."""
    lines = ["| A | B | scope | pairs | Δcollision [95% CI] | p | ΔDS [95% CI] | W/L/T | p | Δreturn [95% CI] | p |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for comp in comparisons:
        for scope, c in [("overall", comp["overall"]), *comp["scenarios"].items()]:
            if not c["pairs"]:
                continue
            col, ds, ret = c["collision"], c["driving_score"], c["return"]
            lines.append(f"| {comp['a']} | {comp['b']} | {scope} | {c['pairs']} | {_diff(col)} | {col['p_value']:.3f} | "
                         f"{_diff(ds)} | {ds['wins']}/{ds['losses']}/{ds['ties']} | {ds['p_value']:.3f} | "
                         f"{_diff(ret, 2)} | {ret['p_value']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m trainers.evaluation.compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", nargs="+", help="expertad-eval-env --json file(s); several are joined (same seeds)")
    ap.add_argument("--pair", nargs=2, action="append", required=True, metavar=("A", "B"),
                    help="policy labels; B - A is reported (repeat for more pairs)")
    ap.add_argument("--exclude-scenario", action="append", default=[], metavar="NAME",
                    help="leave this scenario out of every file before joining and pairing (repeatable)")
    ap.add_argument("--markdown", default=None, help="write the table here (also printed)")
    ap.add_argument("--json", default=None, help="write the comparisons as JSON")
    ap.add_argument("--merged-json", default=None, help="write the joined evaluation (every policy) as JSON")
    ap.add_argument("--merged-markdown", default=None,
                    help="write the joined evaluation's tables (as expertad-eval-env --markdown)")
    ap.add_argument("--merged-plots", default=None, metavar="DIR",
                    help="the joined evaluation's expert-usage heatmaps and bar charts (as expertad-eval-env --plots)")
    args = ap.parse_args(argv)
    try:
        loaded = []
        for path in args.results:
            try:
                with open(path, encoding="utf-8") as f:
                    loaded.append(json.load(f))
            except (OSError, ValueError) as err:
                raise InputError(f"{path}: cannot read an evaluation JSON ({err})") from None
            if not isinstance(loaded[-1], dict) or not {"config", "policies"} <= set(loaded[-1]):
                raise InputError(f"{path}: not an expertad-eval-env --json file (no config / policies)")
            if args.exclude_scenario:
                loaded[-1] = without_scenarios(loaded[-1], args.exclude_scenario, path)
        results = loaded[0] if len(loaded) == 1 else merge_results(loaded, args.results)
        comparisons = compare_pairs(results, [tuple(p) for p in args.pair])
    except InputError as err:
        print(f"compare: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    text = pairs_markdown(comparisons)
    print(text, end="")
    if args.markdown:
        with open(args.markdown, "w", encoding="utf-8") as f:
            f.write(text)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(comparisons, f, indent=1)
    if args.merged_json:
        write_json({**results, "comparisons": comparisons}, args.merged_json)
    if args.merged_markdown:
        with open(args.merged_markdown, "w", encoding="utf-8") as f:
            f.write(markdown_report({**results, "comparisons": comparisons}))
    if args.merged_plots:
        from trainers.evaluation.plots import write_plots  # matplotlib only when asked (see plots.py)

        for path in write_plots(results, args.merged_plots):
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
