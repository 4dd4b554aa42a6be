"""Action accuracy of a BC checkpoint on its own training episodes and on the held-out ones, per scenario.

    python results/bc_fit/fit.py SEED CKPT [CKPT ...] -- DATASET [DATASET ...]

Each dataset folder is split by episode exactly as trainers/bc.py splits it (envs.dataset.load_dataset,
val_fraction 0.15, seed SEED, the run's seed); stale scenarios are dropped as with data.drop_stale_scenarios.
A high training accuracy with a low held-out one means the policy overfits (more data should help); both
low means it underfits (capacity / optimisation).
"""
import sys
from collections import defaultdict

import torch

from envs.collect import stale_scenarios
from envs.dataset import load_dataset
from policies import load_policy, model_of, obs_shapes_of_config
from policies.models import model_config

seed = int(sys.argv[1])
split = sys.argv.index("--")
ckpts, folders = sys.argv[2:split], sys.argv[split + 1:]
torch.set_num_threads(1)
results = {}
for ck in ckpts:
    actor, _critic, meta = load_policy(ck)
    model = model_of(actor).eval()
    shapes = obs_shapes_of_config(model_config(meta["model_cfg"]))
    hits = defaultdict(lambda: [0, 0])  # (scenario or "all", part) -> [correct, total]
    for folder in folders:
        loaded = load_dataset(folder, expected_shapes=dict(shapes), val_fraction=0.15, seed=seed)
        scen_of = {e["episode"]: e["scenario"] for e in loaded.manifest["episode_index"]}
        stale = set(stale_scenarios(loaded.manifest))
        for part, td in (("train", loaded.train), ("val", loaded.val)):
            for start in range(0, td.batch_size[0], 256):
                b = td[start:start + 256]
                with torch.no_grad():
                    logits = model(b.select(*model.in_keys).clone())["logits"]
                pred = logits.argmax(-1)
                act = b["action"].reshape(-1)
                for ep, ok in zip(b["episode"].reshape(-1).tolist(), (pred == act).tolist()):
                    s = scen_of[ep]
                    if s in stale:
                        continue
                    for key in ((s, part), ("all", part)):
                        hits[key][0] += ok
                        hits[key][1] += 1
    results[ck] = hits
scens = sorted({s for h in results.values() for s, _ in h} - {"all"})
print("| scenario | " + " | ".join(f"{c} train | val" for c in ckpts) + " |")
print("| --- |" + " --- | --- |" * len(ckpts))
for s in scens + ["all"]:
    row = []
    for ck in ckpts:
        h = results[ck]
        for part in ("train", "val"):
            c, n = h[(s, part)]
            row.append(f"{100 * c / max(n, 1):.1f} ({n})")
    print(f"| {s} | " + " | ".join(row) + " |")
