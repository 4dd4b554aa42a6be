"""`expertad-bench latency`: Expert-ADS vs its all-experts dense-attention variant vs DenseADS.

    expertad-bench latency --json latency.json [--calls-b1 200 --calls-b64 30 --threads 1,all]

Variants (measured side by side in one run, interleaved A B C A B C ... after a warm-up):
  expert            Expert-ADS, top-4 of 8 experts, sparse attention (block / sliding / top-k)
  expert_all_dense  the same weights with all 8 experts and dense attention (top_k=8, sparse_attention=False)
  dense             DenseADS (no PA, one dense prediction block over all modality tokens)
  expert_shipped    Expert-ADS with a per-token MLP and a query FFN in every expert
                    (`expert_token_mlp=True, expert_ffn=True`): the default expert before 2026-12-20
                    and the shipped checkpoints' model

Latency is per forward pass in eval mode under ``torch.inference_mode`` (median and inter-quartile
range over many calls), at batch 1 and batch 64, with one thread and with all threads. GFLOPs are
counted by ``torch.utils.flop_counter.FlopCounterMode`` (a multiply-add = 2 FLOPs) for one forward
of one sample (a batch-64 forward divided by 64, which averages over the routing decisions).
The JSON's ``variants.<name>.latency_ms_b1/latency_ms_b64`` are the one-thread wall-clock medians;
``cpu_ms_b1/cpu_ms_b64`` the one-thread CPU-time medians (the cost on a dedicated core: on a
shared, oversubscribed machine the wall clock also counts time spent preempted).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import torch
from tensordict import TensorDict
from torch.utils.flop_counter import FlopCounterMode

from expertad import build_model

VARIANTS = ("expert", "expert_all_dense", "dense", "expert_shipped")


def random_obs(cfg, batch: int, seed: int = 0) -> TensorDict:
    """Observations with the contract's shapes and plausible value ranges."""
    g = torch.Generator().manual_seed(seed)
    T, K, M, P, R = cfg.history, cfg.num_agents, cfg.num_lanes, cfg.lane_points, cfg.num_ref_points
    bev = (torch.rand(batch, T, cfg.bev_channels, cfg.bev_height, cfg.bev_width, generator=g) > 0.8).float()
    agents = torch.randn(batch, K, T, cfg.agent_features, generator=g) * 10
    agents[..., 0] = (torch.rand(batch, K, T, generator=g) > 0.3).float()
    lanes = torch.randn(batch, M, P, cfg.lane_features, generator=g) * 10
    lanes[..., 0] = 1.0
    ego = torch.randn(batch, T, cfg.ego_features, generator=g)
    ego[..., 0] = 20 + 5 * ego[..., 0]
    command = torch.nn.functional.one_hot(torch.randint(0, cfg.num_commands, (batch,), generator=g),
                                          cfg.num_commands).float()
    ref = torch.randn(batch, R, cfg.ref_point_features, generator=g) * 20
    mask = torch.ones(batch, cfg.num_actions, dtype=torch.bool)
    return TensorDict({"bev": bev, "agents": agents, "map": lanes, "ego": ego,
                       "nav": TensorDict({"command": command, "ref_points": ref}, batch_size=[batch]),
                       "action_mask": mask}, batch_size=[batch])


def make_variants(overrides: dict | None = None, seed: int = 0) -> dict:
    torch.manual_seed(seed)
    base = dict(overrides or {})
    expert = build_model({**base, "kind": "expert", "top_k": 4, "sparse_attention": True})
    all_dense = build_model({**base, "kind": "expert", "top_k": 8, "sparse_attention": False})
    all_dense.load_state_dict(expert.state_dict())  # same weights, only routing / attention differ
    dense = build_model({**base, "kind": "dense"})
    # built last: the other variants draw the same initial weights as without it
    shipped = build_model({**base, "kind": "expert", "top_k": 4, "sparse_attention": True, "expert_token_mlp": True,
                           "expert_ffn": True})
    models = {"expert": expert, "expert_all_dense": all_dense, "dense": dense, "expert_shipped": shipped}
    for m in models.values():
        m.eval()
    return models


def count_gflops(model, obs: TensorDict) -> float:
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        model(obs.clone())
    return counter.get_total_flops() / 1e9


def _time_calls(models: dict, obs: TensorDict, calls: int, warmup: int) -> tuple[dict, dict]:
    """Per-call wall-clock and CPU milliseconds, variants interleaved (order rotated each round).

    The CPU time is the calling thread's (``time.thread_time``): with one intra-op thread every op
    runs there, so it is the forward's cost on a dedicated core, immune to other processes
    preempting this one on a shared machine."""
    wall = {name: [] for name in models}
    cpu = {name: [] for name in models}
    order = list(models)
    with torch.inference_mode():
        for _ in range(warmup):
            for name in order:
                models[name](obs.clone())
        for i in range(calls):
            rot = order[i % len(order):] + order[: i % len(order)]  # rotate to spread drift evenly
            for name in rot:
                td = obs.clone()
                c0, t0 = time.thread_time(), time.perf_counter()
                models[name](td)
                t1, c1 = time.perf_counter(), time.thread_time()
                wall[name].append((t1 - t0) * 1e3)
                cpu[name].append((c1 - c0) * 1e3)
    return wall, cpu


def _summary(ms: list[float]) -> dict:
    q = statistics.quantiles(ms, n=4)
    return {"median": statistics.median(ms), "q1": q[0], "q3": q[2], "iqr": q[2] - q[0],
            "min": min(ms), "calls": len(ms)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="expertad-bench latency", description=__doc__.split("\n")[0])
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--calls-b1", type=int, default=200)
    ap.add_argument("--calls-b64", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--threads", default="1,all", help="comma list of thread counts; 'all' = os.cpu_count()")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="few calls (smoke test)")
    args = ap.parse_args(argv)
    if args.quick:
        args.calls_b1, args.calls_b64, args.warmup = 10, 3, 2
    all_threads = os.cpu_count() or 1
    try:
        thread_list = [all_threads if t.strip() == "all" else int(t) for t in args.threads.split(",")]
    except ValueError:
        print(f"expertad-bench latency: --threads {args.threads!r}: expected e.g. '1,all'", file=sys.stderr)
        return 2
    thread_list = list(dict.fromkeys(thread_list))

    models = make_variants(seed=args.seed)
    cfg = models["expert"].cfg
    obs = {1: random_obs(cfg, 1, args.seed), 64: random_obs(cfg, 64, args.seed)}
    prev_threads = torch.get_num_threads()
    results = {name: {"params": sum(p.numel() for p in m.parameters())} for name, m in models.items()}
    for name, m in models.items():
        results[name]["gflops"] = count_gflops(m, obs[64]) / 64
        results[name]["gflops_b1"] = count_gflops(m, obs[1])
    latency: dict = {name: {} for name in models}
    cpu_time: dict = {name: {} for name in models}
    try:
        for n_threads in thread_list:
            torch.set_num_threads(n_threads)
            for batch, calls in ((1, args.calls_b1), (64, args.calls_b64)):
                wall, cpu = _time_calls(models, obs[batch], calls, args.warmup)
                for name in models:
                    latency[name][f"b{batch}_t{n_threads}"] = _summary(wall[name])
                    if n_threads == 1:
                        cpu_time[name][f"b{batch}_t1"] = _summary(cpu[name])
    finally:
        torch.set_num_threads(prev_threads)
    t1 = 1 if 1 in thread_list else thread_list[0]
    for name in models:
        results[name]["latency"] = latency[name]
        results[name]["latency_ms_b1"] = latency[name][f"b1_t{t1}"]["median"]
        results[name]["latency_ms_b64"] = latency[name][f"b64_t{t1}"]["median"]
        if cpu_time[name]:
            results[name]["cpu_time"] = cpu_time[name]
            results[name]["cpu_ms_b1"] = cpu_time[name]["b1_t1"]["median"]
            results[name]["cpu_ms_b64"] = cpu_time[name]["b64_t1"]["median"]
    ref = results["expert_all_dense"]
    ratios = {
        "latency_b1": results["expert"]["latency_ms_b1"] / ref["latency_ms_b1"],
        "latency_b64": results["expert"]["latency_ms_b64"] / ref["latency_ms_b64"],
        "gflops": results["expert"]["gflops"] / ref["gflops"],
    }
    if "cpu_ms_b1" in ref:
        ratios["cpu_b1"] = results["expert"]["cpu_ms_b1"] / ref["cpu_ms_b1"]
        ratios["cpu_b64"] = results["expert"]["cpu_ms_b64"] / ref["cpu_ms_b64"]
    old = results["expert_shipped"]  # the shipped checkpoints' expert: what the paper's embedding saves
    vs_shipped = {key: results["expert"][key] / old[key] for key in
                    ("latency_ms_b1", "latency_ms_b64", "cpu_ms_b1", "cpu_ms_b64", "gflops") if key in old}
    targets = {"latency_b1": 0.85, "latency_b64": 0.75, "gflops": 0.70, "cpu_b1": 0.85, "cpu_b64": 0.75}
    targets = {k: v for k, v in targets.items() if k in ratios}
    try:
        load = os.getloadavg()[0]
    except OSError:  # pragma: no cover
        load = None
    report = {
        "bench": "latency",
        "torch": torch.__version__,
        "machine": platform.processor() or platform.machine(),
        "cpu_count": all_threads,
        "load_average_1min": load,
        "threads": thread_list,
        "one_thread_setting": t1,
        "calls": {"b1": args.calls_b1, "b64": args.calls_b64, "warmup": args.warmup},
        "model_cfg": cfg.to_dict(),
        "variants": results,
        "ratios_expert_vs_all_dense": ratios,
        "ratios_expert_vs_shipped": vs_shipped,
        "targets": targets,
        "targets_met": {k: ratios[k] <= v for k, v in targets.items()},
    }

    # ---- table ----
    cols = [f"b{b}_t{n}" for n in thread_list for b in (1, 64)]
    head = f"{'variant':<18}{'params':>9}{'GFLOPs':>9}" + "".join(f"{c + ' ms':>19}" for c in cols)
    if any(cpu_time.values()):
        head += "".join(f"{'cpu ' + c + ' ms':>19}" for c in ("b1_t1", "b64_t1"))
    print(head)
    print("-" * len(head))
    for name in models:
        r = results[name]
        cells = "".join(f"{latency[name][c]['median']:>10.2f} ±{latency[name][c]['iqr'] / 2:<7.2f}" for c in cols)
        cells += "".join(f"{cpu_time[name][c]['median']:>10.2f} ±{cpu_time[name][c]['iqr'] / 2:<7.2f}"
                         for c in ("b1_t1", "b64_t1") if cpu_time[name])
        print(f"{name:<18}{r['params']:>9,}{r['gflops']:>9.4f}{cells}")
    print("(median ± half the IQR per forward over the calls; wall clock unless 'cpu' = the thread's CPU time; "
          f"GFLOPs per sample; tK = K threads; 1-min load average {load})")
    print("expert / expert_all_dense: " + ", ".join(
        f"{k} {v:.3f} (target <= {targets[k]:.2f}{'' if v <= targets[k] else ', MISSED'})" if k in targets
        else f"{k} {v:.3f}" for k, v in ratios.items()))
    print("expert / expert_shipped: " + ", ".join(f"{k} {v:.3f}" for k, v in vs_shipped.items()))
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
