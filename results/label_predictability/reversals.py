"""Share of consecutive decisions of a dataset where the label flips FASTER <-> SLOWER, per scenario.

    python results/label_predictability/reversals.py data/all8_teacher_g100 data/smooth_s0_highway ...
"""

import json
import sys
from collections import defaultdict

from envs.dataset import load_dataset

FASTER, SLOWER = 3, 4

for path in sys.argv[1:]:
    td = load_dataset(path, val_fraction=0.0, seed=0, verify_checksums=False).train
    scenario = {e["episode"]: e["scenario"] for e in json.load(open(f"{path}/manifest.json"))["episode_index"]}
    counts = defaultdict(lambda: [0, 0])  # scenario -> [reversals, consecutive pairs]
    actions, episodes = td["action"].tolist(), td["episode"].tolist()
    for t in range(1, len(actions)):
        if episodes[t] == episodes[t - 1]:
            c = counts[scenario[episodes[t]]]
            c[0] += {actions[t - 1], actions[t]} == {FASTER, SLOWER}
            c[1] += 1
    print(path, {s: f"{r / max(n, 1):.1%}" for s, (r, n) in sorted(counts.items())})
