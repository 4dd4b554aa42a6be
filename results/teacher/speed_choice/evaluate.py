"""The teacher with another `DriverParams.speed_choice` in some scenarios, on the held-out seeds.

Patches `SCENARIO_PARAMS` in this process and runs the project's evaluation in-process (one worker,
so the patch holds), e.g. before switching the search scenarios to "sustainable":

    python results/teacher/speed_choice/evaluate.py --scenarios intersection roundabout --choice sustainable \
        --episodes 50 --seed 1000 --json results/teacher/speed_choice/search_sustainable.json
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from envs.demonstrator import params
from trainers.evaluation.report import markdown_report, write_json
from trainers.evaluation.rollout import PolicySpec
from trainers.evaluation.runner import evaluate_policies


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", nargs="+", required=True)
    ap.add_argument("--choice", required=True, choices=params.SPEED_CHOICES)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--json", required=True)
    args = ap.parse_args()
    for name in args.scenarios:
        params.SCENARIO_PARAMS[name] = dataclasses.replace(params.SCENARIO_PARAMS[name], speed_choice=args.choice)
    t0 = time.time()
    label = f"teacher(speed_choice={args.choice})"
    results = evaluate_policies([PolicySpec(label, "demonstrator", demonstrator="teacher")], args.scenarios,
                                args.episodes, args.seed, {}, workers=1, progress=False)
    results["wall_s"] = round(time.time() - t0)
    write_json(results, args.json)
    with open(args.json.removesuffix(".json") + ".md", "w") as f:
        f.write(markdown_report(results))
    print(f"wrote {args.json} in {results['wall_s']} s")


if __name__ == "__main__":
    main()
