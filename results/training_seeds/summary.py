"""Collision % per scenario of one recipe trained on several seeds, with the mean and the standard
deviation over the seeds (the spread that a single training run hides):

    python results/training_seeds/summary.py            # eb2: the labels before the exit / intersection search changes
    python results/training_seeds/summary.py v2         # v2: the same recipe on the re-collected exit / intersection sets
    python results/training_seeds/summary.py v3         # v3: + highway-dense with set speeds down to 10 m/s
"""
import json
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).parent
EB = HERE.parent / "emergency_brake_speeds"
# recipe -> stage -> [(seed, file, label)]
RUNS = {}
RUNS["eb2"] = {
    "BC": [(s, f, f"expert-ads-eb2-s{s}:bc") for s, f in ((1, EB / "eval_bc.json"), (2, HERE / "eval_s2.json"), (3, HERE / "eval_s3.json"))],
    "BC + DAgger": [(s, f, f"expert-ads-eb2-s{s}:bc+dagger") for s, f in ((1, EB / "eval_bc.json"), (2, HERE / "eval_s2.json"), (3, HERE / "eval_s3.json"))],
    # PPO with seed=S from BC seed S (seed 1: the run of results/emergency_brake_speeds with seed=1)
    "BC + DAgger + PPO": [(1, EB / "eval_ppo_seed1.json", "expert-ads-eb2-s1:bc+dagger+ppo-seed1")]
    + [(s, HERE / f"eval_ppo_s{s}.json", f"expert-ads-eb2-s{s}:bc+dagger+ppo") for s in (2, 3)],
}


def _same_recipe(tag: str, folder: Path) -> dict:
    """A later run of the recipe: eval_sS.json (BC, BC + DAgger) and eval_ppo_sS.json in `folder`, seeds 1-3."""
    def stage(file: str, suffix: str) -> list:
        return [(s, folder / file.format(s=s), f"expert-ads-{tag}-s{s}:{suffix}") for s in (1, 2, 3)]
    return {"BC": stage("eval_s{s}.json", "bc"), "BC + DAgger": stage("eval_s{s}.json", "bc+dagger"),
            "BC + DAgger + PPO": stage("eval_ppo_s{s}.json", "bc+dagger+ppo")}


RUNS["v2"] = _same_recipe("v2", HERE / "v2")
RUNS["v3"] = _same_recipe("v3", HERE / "v3")


def main(recipe: str = "eb2") -> None:
    if recipe not in RUNS:
        raise SystemExit(f"unknown recipe {recipe!r}; expected one of {', '.join(RUNS)}")
    for stage, runs in RUNS[recipe].items():
        results = []
        for seed, path, label in runs:
            if path.exists():
                results.append((seed, json.loads(path.read_text())["policies"][label]))
        if not results:
            continue
        seeds = [s for s, _ in results]
        print(f"\n**{stage}** (collision %, seeds {', '.join(map(str, seeds))})\n")
        print("| scenario | " + " | ".join(f"seed {s}" for s in seeds) + " | mean | SD |")
        print("| --- |" + " --- |" * (len(seeds) + 2))
        scenarios = list(results[0][1]["scenarios"])
        for name in scenarios + ["overall"]:
            rates = [100 * (r["overall"] if name == "overall" else r["scenarios"][name])["collision_rate"] for _, r in results]
            sd = statistics.stdev(rates) if len(rates) > 1 else float("nan")
            row = " | ".join(f"{x:.0f}" for x in rates)
            title = f"**{name}**" if name == "overall" else name
            print(f"| {title} | {row} | {statistics.mean(rates):.1f} | {sd:.1f} |")


if __name__ == "__main__":
    main(*sys.argv[1:2])
