"""Issue 13: is intersection's yielding (SLOWER) predictable from the observation, with and without the
other vehicles' turn intent?

The same 2 x 512 ReLU MLP yardstick as results/label_predictability/mlp_probe.py (flattened ego / agents /
map / route / command / action mask, no BEV; cross-entropy, AdamW 1e-3, batch 64, dropout 0.2), trained on
the episode split trainers/bc.py uses (val_fraction 0.15, split seed 0) of the intent datasets, once on
the agents' 10 features and once on the first 7 (the intent columns dropped: the observation the
students had before). Open loop only: held-out accuracy, and SLOWER's recall and precision (the
yielding decisions the students never learnt), mean over `--seeds` training seeds.

    python results/intersection_intent/probe.py --data data/intersection_intent_s0 data/intersection_intent_s2000 \
        --epochs 40 --seeds 0 1 2 > results/intersection_intent/probe_100.txt
"""

from __future__ import annotations

import argparse
import time

import torch
import torch.nn as nn

from envs.dataset import load_dataset
from expertad.contract import Action

KEYS = ("ego", "agents", "map", ("nav", "command"), ("nav", "ref_points"), "action_mask")


def features(td, intent: bool) -> torch.Tensor:
    parts = []
    for key in KEYS:
        x = td[key].float()
        if key == "agents" and not intent:
            x = x[..., :7]  # the observation without the turn intent
        parts.append(x.flatten(td.batch_dims))
    return torch.cat(parts, -1)


def train_probe(x, y, xv, yv, epochs: int, seed: int) -> dict[str, float]:
    torch.manual_seed(seed)
    mu, sd = x.mean(0), x.std(0).clamp_min(1e-3)
    net = nn.Sequential(nn.Linear(x.shape[1], 512), nn.ReLU(), nn.Dropout(0.2), nn.Linear(512, 512), nn.ReLU(),
                        nn.Dropout(0.2), nn.Linear(512, 5))
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        net.train()
        for idx in torch.randperm(len(x), generator=g).split(64):
            loss = nn.functional.cross_entropy(net((x[idx] - mu) / sd), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    net.eval()
    with torch.no_grad():
        pred = net((xv - mu) / sd).argmax(-1)
    slower = int(Action.SLOWER)
    hit = ((pred == slower) & (yv == slower)).sum().item()
    return {"accuracy": (pred == yv).float().mean().item(),
            "slower_recall": hit / max(1, (yv == slower).sum().item()),
            "slower_precision": hit / max(1, (pred == slower).sum().item())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args()
    torch.set_num_threads(1)
    train = [load_dataset(p, val_fraction=0.15, seed=0) for p in args.data]
    tr = torch.cat([d.train for d in train])
    va = torch.cat([d.val for d in train])
    y, yv = tr["action"].reshape(-1).long(), va["action"].reshape(-1).long()
    print(f"data: {' '.join(args.data)}; train {len(y)} / held-out {len(yv)} decisions; "
          f"held-out SLOWER {(yv == int(Action.SLOWER)).sum().item()}, IDLE share {(yv == int(Action.IDLE)).float().mean():.3f}")
    for intent in (False, True):
        t0 = time.perf_counter()
        x, xv = features(tr, intent), features(va, intent)
        runs = [train_probe(x, y, xv, yv, args.epochs, s) for s in args.seeds]
        mean = {k: sum(r[k] for r in runs) / len(runs) for k in runs[0]}
        per = "; ".join(f"seed {s}: " + ", ".join(f"{k} {v:.3f}" for k, v in r.items()) for s, r in zip(args.seeds, runs))
        print(f"{'with' if intent else 'without'} intent ({x.shape[1]} inputs, {time.perf_counter() - t0:.0f} s): "
              + ", ".join(f"{k} {v:.3f}" for k, v in mean.items()))
        print(f"  {per}")


if __name__ == "__main__":
    main()
