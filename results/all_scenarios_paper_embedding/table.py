"""Per-scenario collision % [95 % Wilson] / success % of the given policies, side by side, from
`expertad-eval-env --json` files (the README's tables):

    python results/all_scenarios_paper_embedding/table.py A.json,B.json "label 1,label 2"
"""
import json
import sys


def cell(result: dict) -> str:
    lo, hi = result["collision_rate_ci"]
    return f"{100 * result['collision_rate']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}] / {100 * result['success_rate']:.0f}"


def main(files: list[str], labels: list[str]) -> None:
    policies = {}
    for path in files:
        with open(path) as f:
            policies.update(json.load(f)["policies"])
    print("| scenario | " + " | ".join(labels) + " |")
    print("| --- |" + " --- |" * len(labels))
    for scenario in policies[labels[0]]["scenarios"]:
        print(f"| {scenario} | " + " | ".join(cell(policies[l]["scenarios"][scenario]) for l in labels) + " |")
    print("| **overall** | " + " | ".join(cell(policies[l]["overall"]) for l in labels) + " |")
    print("DS: " + ", ".join(f"{l} {policies[l]['overall']['driving_score']:.3f}" for l in labels))


if __name__ == "__main__":
    main(sys.argv[1].split(","), sys.argv[2].split(","))
