"""Per-scenario collision % [95 % Wilson] / success % of the given policies, from eval JSON files."""
import json, sys
files = sys.argv[1].split(","); labels = sys.argv[2].split(",")
pol = {}
for f in files:
    pol.update(json.load(open(f))["policies"])
scen = list(pol[labels[0]]["scenarios"])
print("| scenario | " + " | ".join(labels) + " |")
print("| --- |" + " --- |" * len(labels))
for s in scen + ["overall"]:
    cells = []
    for l in labels:
        r = pol[l]["overall"] if s == "overall" else pol[l]["scenarios"][s]
        lo, hi = r["collision_rate_ci"]
        cells.append(f"{100*r['collision_rate']:.0f} [{100*lo:.0f}, {100*hi:.0f}] / {100*r['success_rate']:.0f}")
    print(f"| {'**overall**' if s == 'overall' else s} | " + " | ".join(cells) + " |")
print("DS: " + ", ".join(f"{l} {pol[l]['overall']['driving_score']:.3f}" for l in labels))
