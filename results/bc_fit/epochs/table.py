"""Collision % per scenario (and DS overall) of evaluation JSONs side by side.

    python results/bc_fit/epochs/table.py FILE:LABEL [FILE:LABEL ...]
"""
import json
import sys

cols = []
for arg in sys.argv[1:]:
    path, label = arg.split(":", 1)
    cols.append((label, json.load(open(path))["policies"][label]))
scenarios = list(cols[0][1]["scenarios"])
print("| scenario | " + " | ".join(label for label, _ in cols) + " |")
print("| --- |" + " --- |" * len(cols))
for name in scenarios + ["overall"]:
    cells = []
    for _, pol in cols:
        r = pol["overall"] if name == "overall" else pol["scenarios"][name]
        cells.append(f"{100 * r['collision_rate']:.1f}" if name == "overall" else f"{100 * r['collision_rate']:.0f}")
    print(f"| {'**overall**' if name == 'overall' else name} | " + " | ".join(cells) + " |")
ds = [f"{pol['overall']['driving_score']:.3f}" for _, pol in cols]
print("| DS overall | " + " | ".join(ds) + " |")
