"""Probe of issue 13: how predictable are the teacher's labels from the structured observation, and
how does a plain MLP cloned on them drive?

A 2 x 512 ReLU MLP on the flattened ego / agents / map / route / command / action-mask tensors (no
BEV), trained by cross-entropy on the same episode split as trains/bc.py (val_fraction 0.15, split
seed 0), then driven closed loop on the test seeds with deterministic (masked argmax) actions by
the project's evaluation runner. Not a project model: a yardstick for the BC ceiling.

    python results/label_predictability/mlp_probe.py --data data/all8_teacher_g100 data/all8_teacher_g100_s2000 \
        --epochs 15 --seed 0 --episodes 50 --json results/label_predictability/mlp_s0.json
"""

from __future__ import annotations

import argparse
import json
import time

import torch
import torch.nn as nn

from envs.collect import stale_scenarios
from envs.dataset import load_dataset
from envs.scenarios import SCENARIOS
from trainers.evaluation import rollout
from trainers.evaluation.report import markdown_report, write_json
from trainers.evaluation.runner import evaluate_policies

OBS_KEYS = ("ego", "agents", "map", ("nav", "command"), ("nav", "ref_points"), "action_mask")


def features(td) -> torch.Tensor:
    return torch.cat([td[k].float().flatten(td.batch_dims) for k in OBS_KEYS], -1)


def scenario_of(path: str, td) -> list[str]:
    index = json.load(open(f"{path}/manifest.json"))["episode_index"]
    lut = {e["episode"]: e["scenario"] for e in index}
    return [lut[int(e)] for e in td["episode"]]


class MLPActor(nn.Module):
    """td -> td with "action" = argmax over the available actions."""

    def __init__(self, dim: int, mu: torch.Tensor, sd: torch.Tensor, actions: int = 5):
        super().__init__()
        self.register_buffer("mu", mu)
        self.register_buffer("sd", sd)
        self.net = nn.Sequential(nn.Linear(dim, 512), nn.ReLU(), nn.Dropout(0.2), nn.Linear(512, 512), nn.ReLU(),
                                 nn.Dropout(0.2), nn.Linear(512, actions))

    def logits(self, x):
        return self.net((x - self.mu) / self.sd)

    def forward(self, td):
        x = features(td)
        logits = self.logits(x.unsqueeze(0) if x.dim() == 1 else x)
        logits = logits.masked_fill(~td["action_mask"].reshape(logits.shape), float("-inf"))
        td.set("action", logits.argmax(-1).reshape(td["action_mask"].shape[:-1]))
        return td


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--test-seed", type=int, default=1000)
    ap.add_argument("--label", default="mlp-probe")
    ap.add_argument("--json", required=True)
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), help="closed-loop scenarios")
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)  # beside other runs on 2 cores, 2 threads stall
    t0 = time.time()
    train, val, val_scen = [], [], []
    for p in args.data:
        ld = load_dataset(p, val_fraction=0.15, seed=0, verify_checksums=False)
        stale = stale_scenarios(ld.manifest)  # as data.drop_stale_scenarios=true
        for part, out in ((ld.train, train), (ld.val, val)):
            names = scenario_of(p, part)
            keep = torch.tensor([n not in stale for n in names], dtype=torch.bool)
            out.append(part[keep])
            if out is val:
                val_scen += [n for n in names if n not in stale]
    train, val = torch.cat(train), torch.cat(val)
    xt, yt, xv, yv = features(train), train["action"], features(val), val["action"]
    actor = MLPActor(xt.shape[1], xt.mean(0), xt.std(0) + 1e-3)
    opt = torch.optim.AdamW(actor.parameters(), 1e-3, weight_decay=1e-2)
    for _ in range(args.epochs):
        actor.train()
        perm = torch.randperm(len(yt))
        for i in range(0, len(yt), 128):
            b = perm[i:i + 128]
            loss = nn.functional.cross_entropy(actor.logits(xt[b]), yt[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
    actor.eval()
    with torch.no_grad():
        pv = actor.logits(xv).argmax(1)
    acc = {"overall": float((pv == yv).float().mean())}
    for name in sorted(set(val_scen)):
        m = torch.tensor([s == name for s in val_scen])
        acc[name] = float((pv[m] == yv[m]).float().mean())
    train_s = time.time() - t0
    print(f"[probe] {len(yt)} train / {len(yv)} val transitions, val accuracy {acc['overall']:.3f}, {train_s:.0f} s")

    # closed loop through the project's runner: the probe stands in for a checkpoint's actor
    rollout.load_checkpoint_policy = lambda path, env: (actor, {})
    spec = rollout.PolicySpec(label=args.label, kind="checkpoint", path="<mlp-probe>")
    results = evaluate_policies([spec], list(args.scenarios), args.episodes, args.test_seed, {}, workers=1, progress=False)
    results["val_accuracy"] = acc
    results["command"] = "python results/label_predictability/mlp_probe.py " + " ".join(
        f"--{k.replace('_', '-')} {' '.join(v) if isinstance(v, list) else v}" for k, v in vars(args).items())
    results["wall_s"] = {"train": round(train_s), "total": round(time.time() - t0)}
    write_json(results, args.json)
    with open(args.json.removesuffix(".json") + ".md", "w") as f:
        f.write(markdown_report(results))
    print(json.dumps({k: v for k, v in results.items() if k in ("val_accuracy", "wall_s")}, indent=1))


if __name__ == "__main__":
    main()
