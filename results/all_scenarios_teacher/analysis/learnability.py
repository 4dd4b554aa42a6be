"""Per-scenario train/val action accuracy of a BC checkpoint on a dataset (analysis, not part of the library).

    PYTHONPATH=. python results/all_scenarios_teacher/analysis/learnability.py CKPT DATASET_DIR
"""
import json, sys, collections
import torch
from envs.dataset import load_dataset
from policies import load_policy
from trainers.objectives.bc import bc_view

ckpt, data = sys.argv[1], sys.argv[2]
torch.set_num_threads(1)
actor, _critic, _meta = load_policy(ckpt)
man = json.load(open(f"{data}/manifest.json"))
scen_of = {e["episode"]: e["scenario"] for e in man["episode_index"]}
loaded = load_dataset(data, val_fraction=0.15, seed=0)
for split, td in (("train", loaded.train), ("val", loaded.val)):
    view = bc_view(td, 0.99)
    preds = []
    with torch.no_grad():
        for s in range(0, view.batch_size[0], 256):
            out = actor[0](view[s:s+256].clone())
            preds.append(out["logits"].argmax(-1))  # [b]
    pred = torch.cat(preds)
    act = view["action"]  # [N] int64
    ep = td["episode"].reshape(-1)
    stats = collections.defaultdict(lambda: [0, 0, collections.Counter(), collections.Counter()])
    for i in range(pred.shape[0]):
        s = scen_of[int(ep[i])]
        st = stats[s]; st[0] += int(pred[i] == act[i]); st[1] += 1; st[2][int(act[i])] += 1
        if pred[i] != act[i]: st[3][(int(act[i]), int(pred[i]))] += 1
    print(split)
    for s, (c, n, dist, conf) in sorted(stats.items()):
        print(f"  {s:16s} acc {c/n:.3f} n {n:5d} labels {dict(sorted(dist.items()))} top errors (label,pred) {conf.most_common(3)}")
