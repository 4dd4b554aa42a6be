"""`expertad-bench train`: the trainers' own update costs, this code beside the previous one.

    expertad-bench train [--batches 3 --repeats 3 --bc-steps 8 --json train.json]

Four variants, measured interleaved (previous, same model, current, no FFN, previous, ...) on
one thread, medians:

  previous     the code and model before issue 15's update work: stock GAE(value_network=critic)
               (2 trunk passes per frame: root and next), Adam's / AdamW's per-tensor loop, and
               the expert with a token MLP and an FFN after its MHCA (`model.expert_token_mlp=true`,
               the shipped checkpoints' model);
  same model   the current code on that same model: what the code alone gains;
  current      the current code (trainers/rl/values.py: the roots' values of the collection, a
               critic pass over the next observations that follow no root;
               fused Adam / AdamW; minibatches without the `next` observations; foreach clipping)
               on the default model: the paper's embedding F_expert = Norm(FC(x)), then MHCA and
               the FFN;
  no FFN       the current code on the expert without its FFN (`model.expert_ffn=false`, eq.
               interaction to the letter). Not the default: it drove worse (results/expert_ffn_full);
               printed to show what the FFN costs. The ratio column is previous / current.

Every variant runs the trainers' current epoch loop and BC step (minibatch gather, clipping, the
shallow batch copy); "previous" differs in GAE and the optimiser, so it is a little faster than the
old code was, and the ratios are conservative.

Rows:
  ppo update   ms per frame of one PPO update on a collected batch (highway, `--frames-per-batch`
               frames from 4 envs, `--epochs` x minibatch `--mini-batch-size`): GAE, then the
               epochs (trainers/rl/update.py, the trainer's own function). The GAE share is
               printed on its own.
  bc step      BC training samples/s on batches of the default dataset already in memory
               (trainers/imitation/step.py, the trainer's own step).

Variants of one model start from the same weights; all see the same batches. The ratio column
is previous / current for times and current / previous for rates. `--json` writes every figure.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time

import torch
from torchrl.objectives.value import GAE

from expertad.errors import InputError
from policies import ACTOR_VALUE_KEY, make_actor_critic, make_actor_critic_from_config, model_of, obs_shapes_of_config
from policies.models import model_config
from trainers.common.cli import compose_config
from trainers.imitation.data import epoch_batches, make_bc_data
from trainers.imitation.step import bc_step
from trainers.objectives.bc import loss_weights
from trainers.rl.envs import make_env_fns, make_probe_env_fn
from trainers.rl.learner import (make_advantage, make_collector, make_loss, make_optimizer, shutdown_collector,
                                 split_parameters)
from trainers.rl.update import ppo_epochs

__all__ = ["main"]


def collect_batches(cfg, actor, batches: int):
    collector = make_collector(cfg, make_env_fns(cfg), actor, batches * int(cfg.collector.frames_per_batch))
    try:
        return [b.clone() for b in collector]
    finally:
        shutdown_collector(collector)


# name -> (model overrides, current code); the model overrides name the experts of the variant
VARIANTS = {
    "previous": ((("expert_token_mlp", True),), False),
    "same_model": ((("expert_token_mlp", True),), True),
    "current": ((), True),
    "no_ffn": ((("expert_ffn", False),), True),
}
MODELS = tuple(dict.fromkeys(model for model, _code in VARIANTS.values()))  # distinct models, in order


def ppo_update_costs(args) -> dict:
    """Per-frame update cost [ms] (and its GAE part) of every variant (VARIANTS)."""
    cfg = compose_config("ppo_finetune", [
        "env.scenarios=[highway]", f"seed={args.seed}", "collector.num_workers=1", "collector.asynchronous=false",
        "collector.envs_per_worker=4", f"collector.frames_per_batch={args.frames_per_batch}",
        f"optim.num_epochs={args.epochs}", f"optim.mini_batch_size={args.mini_batch_size}", "loss.kl_bc_coeff=0"])
    probe = make_probe_env_fn(cfg)()
    models = {}
    try:
        for model in MODELS:
            torch.manual_seed(args.seed)
            actor, critic = make_actor_critic(probe, {**dict(cfg.model), **dict(model)})
            model_of(actor).set_router_noise(False)
            actor.eval()
            critic.eval()
            models[model] = (actor, critic)
        obs_shapes = {k: tuple(probe.observation_spec[k].shape) for k in critic.in_keys}
    finally:
        probe.close()
    batches = collect_batches(cfg, models[()][0], args.batches)
    variants = {}
    for name, (model, current_code) in VARIANTS.items():
        a, c = copy.deepcopy(models[model])  # one copy: the critic still shares the actor's model
        actor_params, critic_params = split_parameters(a, c, obs_shapes)
        loss = make_loss(cfg, a)
        if not current_code:
            adv = GAE(gamma=float(cfg.loss.gamma), lmbda=float(cfg.loss.gae_lambda), value_network=c,
                      average_gae=False, shifted=False, deactivate_vmap=True)
        else:
            adv = make_advantage(cfg, c)
        variants[name] = (a, c, loss, adv, make_optimizer(cfg, actor_params, critic_params, fused=current_code))
    times = {name: {"update_ms": [], "gae_ms": []} for name in variants}
    for _ in range(args.repeats):
        for batch in batches:
            for name, (a, c, loss, adv, opt) in variants.items():
                data = batch.clone()
                if VARIANTS[name][1]:
                    # what the trainer's collection leaves in the batch: the actor's values of the
                    # roots with the weights this update starts from (computed in the same pass as
                    # the actions, so untimed here; the batches were collected once, by another actor)
                    with torch.no_grad():
                        data.set(ACTOR_VALUE_KEY, c(data.select(*c.in_keys).clone(False)).get("state_value"))
                t0 = time.perf_counter()
                with torch.no_grad():
                    adv(data)
                t1 = time.perf_counter()
                ppo_epochs(data, loss, opt, num_epochs=int(cfg.optim.num_epochs),
                           mini_batch_size=int(cfg.optim.mini_batch_size), max_grad_norm=float(cfg.optim.max_grad_norm))
                t2 = time.perf_counter()
                frames = data.numel()
                times[name]["update_ms"].append(1e3 * (t2 - t0) / frames)
                times[name]["gae_ms"].append(1e3 * (t1 - t0) / frames)
    return {name: {k: statistics.median(v) for k, v in t.items()} | {"samples": t} for name, t in times.items()}


def bc_rates(args) -> dict:
    """BC samples/s of the trainer's step for every variant (VARIANTS; the code differs in AdamW:
    per-tensor loop or fused)."""
    cfg = compose_config("bc", [f"seed={args.seed}"] + ([f"data.path={args.data}"] if args.data else []))
    mcfg = model_config(cfg.model)
    obs_shapes = obs_shapes_of_config(mcfg)
    train_data, _val, _manifest = make_bc_data(cfg, obs_shapes)
    weights = loss_weights(cfg.loss)
    actors = {}
    for model in MODELS:
        torch.manual_seed(args.seed)
        actors[model], _ = make_actor_critic_from_config({**mcfg.to_dict(), **dict(model)}, obs_shapes)
    variants = {}
    for name, (model, current_code) in VARIANTS.items():
        a = copy.deepcopy(actors[model])
        model = model_of(a)
        model.train()
        opt = torch.optim.AdamW(model.parameters(), lr=float(cfg.optim.lr), weight_decay=float(cfg.optim.weight_decay),
                                fused=current_code)
        variants[name] = (a, model, opt)
    idx = epoch_batches(len(train_data), int(cfg.train.batch_size), args.seed, 0)[: args.bc_steps]
    batches = [train_data[i] for i in idx]  # in memory before timing: the step is what is measured
    rates = {name: [] for name in variants}
    for _ in range(args.repeats):
        for name, (a, model, opt) in variants.items():
            t0 = time.perf_counter()
            for batch in batches:
                bc_step(a, model, batch, weights, opt, float(cfg.optim.max_grad_norm))
            rates[name].append(sum(b.batch_size[0] for b in batches) / (time.perf_counter() - t0))
    return {name: {"samples_per_s": statistics.median(r), "samples": r} for name, r in rates.items()}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="expertad-bench train", description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", type=int, default=2, help="collected PPO batches (each timed per repeat)")
    p.add_argument("--frames-per-batch", type=int, default=128)
    p.add_argument("--mini-batch-size", type=int, default=64)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--bc-steps", type=int, default=8, help="BC steps per timed block")
    p.add_argument("--data", default=None, help="BC dataset (default: the embedded default of configs/bc.yaml)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--skip", choices=("ppo", "bc"), default=None, help="leave one of the two rows out")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    for name in ("batches", "frames_per_batch", "mini_batch_size", "epochs", "bc_steps", "repeats"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    torch.set_num_threads(1)
    result: dict = {"threads": 1}
    print(f"{'row':32s} {'previous':>10s} {'same model':>10s} {'current':>10s} {'no FFN':>10s} {'ratio':>7s}"
          f" {'target':>7s}")
    if args.skip != "ppo":
        ppo = ppo_update_costs(args)
        result["ppo"] = ppo
        for key, label, target in (("update_ms", "PPO update [ms per frame]", ">= 2x"),
                                   ("gae_ms", "  of which GAE [ms per frame]", "")):
            fig = {name: ppo[name][key] for name in VARIANTS}
            row = " ".join(f"{x:10.2f}" for x in fig.values())
            print(f"{label:32s} {row} {fig['previous'] / fig['current']:6.2f}x {target:>7s}")
    if args.skip != "bc":
        bc = bc_rates(args)
        result["bc"] = bc
        fig = {name: bc[name]["samples_per_s"] for name in VARIANTS}
        row = " ".join(f"{x:10.1f}" for x in fig.values())
        print(f"{'BC training [samples/s]':32s} {row} {fig['current'] / fig['previous']:6.2f}x {'>= 2x':>7s}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return 0
