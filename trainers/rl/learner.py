"""The learner's parts of a PPO run: parameter groups, collector, advantage, loss, optimiser."""

from __future__ import annotations

import copy
import signal
import threading
from typing import Any, Callable, Mapping, Sequence

import torch
from torch import nn
from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.envs import ExplorationType
from torchrl.objectives.value import GAE

from expertad.contract import OBS_KEYS
from policies import ACTOR_VALUE_KEY, core_of, model_of
from trainers.objectives.ppo import ExpertPPOLoss, value_from_actor_output
from trainers.common.threads import keeping_thread_count
from trainers.rl.values import write_gae_values

__all__ = ["EnvironmentFailure", "WorkerDied", "BatchAdvantage", "push_weights", "shutdown_collector", "frozen_copy", "split_parameters", "set_requires_grad", "make_collector",
           "collected_values_are_current", "make_advantage", "make_loss", "make_optimizer"]


class EnvironmentFailure(RuntimeError):
    """An environment raised during a rollout; training stopped, the last checkpoint is intact."""


def frozen_copy(actor: nn.Module) -> nn.Module:
    """A frozen copy of the init policy for the KL anchor."""
    anchor = copy.deepcopy(actor)
    for p in anchor.parameters():
        p.requires_grad_(False)
    return anchor.eval()


def split_parameters(actor: nn.Module, critic: nn.Module, obs_shapes: Mapping) -> tuple[list[nn.Parameter], list[nn.Parameter]]:
    """(actor_params, critic_only_params) of a shared-trunk actor/critic.

    Found by probing, not by names: critic-only parameters are those the value depends on and the
    logits do not. Everything else (the trunk, the policy head, unused heads) belongs to the
    actor, and is what the critic warm-up freezes.
    """
    core = core_of(actor)
    gen = torch.Generator().manual_seed(0)
    inputs = []
    for key in OBS_KEYS:
        shape = (2, *obs_shapes[key])
        if key == "action_mask":
            inputs.append(torch.ones(shape, dtype=torch.bool))
        else:
            inputs.append(torch.rand(shape, generator=gen))
    params = [p for p in core.parameters() if p.requires_grad]
    outputs = dict(zip(core.out_keys, core(*inputs)))
    logit_grads = torch.autograd.grad(outputs["logits"].sum(), params, allow_unused=True, retain_graph=True)
    value_grads = torch.autograd.grad(outputs["state_value"].sum(), params, allow_unused=True)
    critic_only = [p for p, gl, gv in zip(params, logit_grads, value_grads) if gl is None and gv is not None]
    ids = {id(p) for p in critic_only}
    actor_params = [p for p in params if id(p) not in ids]
    extra = [p for p in critic.parameters() if id(p) not in ids and all(p is not q for q in params)]
    critic_only += extra
    if not critic_only:
        raise ValueError("could not find critic-only parameters (a value head) in the model")
    return actor_params, critic_only


def set_requires_grad(params: Sequence[nn.Parameter], flag: bool) -> None:
    for p in params:
        p.requires_grad_(flag)


def make_collector(cfg, env_fns: Sequence[Callable[[], Any]], actor, total_frames: int):
    """`Collector` in-process (1 worker, sync), `MultiSyncCollector` (>1 workers, sync) or
    `MultiAsyncCollector` (async: workers keep collecting while the trainer updates)."""
    fpb = int(cfg.collector.frames_per_batch)
    common = dict(
        frames_per_batch=fpb,
        total_frames=total_frames,
        max_frames_per_traj=int(cfg.collector.max_frames_per_traj),
        exploration_type=ExplorationType.RANDOM,
        reset_at_each_iter=bool(cfg.collector.reset_at_each_iter),
    )
    if str(cfg.collector.get("backend", "local")) == "ray":
        return make_ray_collector(cfg, env_fns, actor, common)
    if not cfg.collector.asynchronous and len(env_fns) == 1:
        return Collector(env_fns[0], actor, **common)
    cls = MultiAsyncCollector if cfg.collector.asynchronous else MultiSyncCollector
    return cls(list(env_fns), actor, num_threads=1, num_sub_threads=1, **common)


def ray_init_config(cfg) -> dict[str, Any]:
    """ray.init kwargs: join `collector.ray_address`, or (empty) start a local Ray of
    `collector.ray_num_cpus` CPUs that the collector's shutdown stops again."""
    address = str(cfg.collector.get("ray_address", "") or "")
    if address:
        return {"address": address, "ignore_reinit_error": True, "log_to_driver": True}
    return {"num_cpus": int(cfg.collector.get("ray_num_cpus", 2)), "include_dashboard": False,
            "ignore_reinit_error": True, "log_to_driver": True}


def make_ray_collector(cfg, env_fns: Sequence[Callable[[], Any]], actor, common: Mapping[str, Any]):
    """torchrl's RayCollector: one remote `Collector` (a Ray actor, 1 CPU) per worker's env
    constructor, sync (batches of all workers stacked, like MultiSyncCollector) or async (first
    ready, like MultiAsyncCollector); `update_policy_weights_()` pushes the trainer's weights
    through Ray's object store. docs/scale-out.md."""
    # Imported here: ray is an optional extra (.[ray]); the local backend must not need it.
    from torchrl.collectors.distributed import RayCollector

    return RayCollector(
        list(env_fns), actor,
        collector_class=Collector,
        num_collectors=len(env_fns),
        sync=not bool(cfg.collector.asynchronous),
        ray_init_config=ray_init_config(cfg),
        remote_configs={"num_cpus": 1, "num_gpus": None, "memory": 2 * 1024**3},
        **common,
    )


def shutdown_collector(collector) -> None:
    """`collector.shutdown()`, keeping this process's torch thread count.

    torchrl 0.14 raises the count on the way out: a multi-process collector's shutdown, and the
    `SerialEnv.close()` inside a single-process one, call `torch.set_num_threads(min(
    torchrl._THREAD_POOL_INIT, threads + workers))`, i.e. all cores. Whatever the process ran next
    (the next row of a benchmark, an evaluation after training, the next test) then used 2
    intra-op threads on a 2-core machine whose cores its own workers, or other runs, kept busy:
    every parallel op waited for the descheduled thread. Measured here after a 1-worker PPO
    collector's shutdown, with two other processes busy: an elementwise add of [2048, 64] took
    7.3 ms instead of 12 us, a batch-128 Expert-ADS forward 2.2-2.8 s instead of 0.1 s.
    """
    with keeping_thread_count():
        collector.shutdown()


class WorkerDied(RuntimeError):
    """A collector worker process is no longer running (its env raised, or it was killed)."""


def _raise_if_dead(procs) -> None:
    dead = [(i, proc.exitcode) for i, proc in enumerate(procs) if not proc.is_alive()]
    if dead:
        raise WorkerDied(", ".join(f"collector worker {i} exited with status {code}" for i, code in dead)
                         + " (its traceback is above)")


def push_weights(collector, poll_s: float = 0.2) -> None:
    """`collector.update_policy_weights_()`, raising WorkerDied if a worker process is (or dies) gone.

    torchrl 0.14's multi-process collectors wait for each worker's acknowledgement of new weights
    without a timeout (SharedMemWeightSyncScheme._wait_for_ack): a push to a worker whose env
    raised while the trainer was updating never returned (PPO with asynchronous workers hung
    instead of exiting). The workers are checked before the push, and during it a watcher thread
    polls them and interrupts the main thread's wait (SIGUSR1) if one dies.
    """
    procs = list(getattr(collector, "procs", None) or ())
    _raise_if_dead(procs)
    if not procs or threading.current_thread() is not threading.main_thread():
        collector.update_policy_weights_()
        return
    done, died = threading.Event(), threading.Event()
    main_id = threading.main_thread().ident

    def watch() -> None:
        while not done.wait(poll_s):
            if any(not proc.is_alive() for proc in procs):
                died.set()
                signal.pthread_kill(main_id, signal.SIGUSR1)
                return

    def on_worker_death(signum, frame) -> None:
        if died.is_set():
            _raise_if_dead(procs)

    previous = signal.signal(signal.SIGUSR1, on_worker_death)
    watcher = threading.Thread(target=watch, name="collector-watch", daemon=True)
    watcher.start()
    try:
        collector.update_policy_weights_()
    finally:
        done.set()
        watcher.join()
        signal.signal(signal.SIGUSR1, previous)


class BatchAdvantage:
    """GAE over a collected batch [*B, T] whose values come from at most one critic pass over the
    batch's distinct observations (trainers/rl/values.py): the same advantages and value targets as
    `GAE(value_network=critic)`, for about half its trunk passes, or only the N/T new next
    observations' when the batch's collected values can be used (below).

    `collected_value_key`: where the batch holds the values its collection computed with the
    weights the update starts from (the actor's `ACTOR_VALUE_KEY`; only true of synchronous
    collection, where the trainer's weights reach every env before the batch is collected). A call
    then evaluates only the next observations that are not the following root (episode ends, the
    last step of every row). `recompute` always runs the critic: for the epochs after the first,
    when the weights have moved (`loss.recompute_advantage`)."""

    def __init__(self, gae: GAE, critic, collected_value_key: str | None = None):
        self.gae, self.critic, self.collected_value_key = gae, critic, collected_value_key
        self.last_passes = 0  # observations the critic ran on for the last batch

    def __call__(self, data):
        key = self.collected_value_key
        known = data.get(key) if key is not None and key in data.keys() else None
        self.last_passes = write_gae_values(self.critic, data, root_values=known)
        return self.gae(data)

    def recompute(self, data):
        self.last_passes = write_gae_values(self.critic, data)
        return self.gae(data)


def collected_values_are_current(cfg) -> bool:
    """Whether a collected batch's values were computed with the weights its update starts from:
    synchronous collection on the local backend (`make_collector`: the trainer pushes its weights
    before every batch). Asynchronous workers collect the next batch during the update, with older
    weights, and Ray's collectors are not relied on for the order of pushes and roll-outs."""
    return not bool(cfg.collector.asynchronous) and str(cfg.collector.get("backend", "local")) == "local"


def make_advantage(cfg, critic) -> BatchAdvantage:
    gae = GAE(gamma=float(cfg.loss.gamma), lmbda=float(cfg.loss.gae_lambda), value_network=None,
              average_gae=False)  # values already in the batch (BatchAdvantage writes them)
    return BatchAdvantage(gae, critic, ACTOR_VALUE_KEY if collected_values_are_current(cfg) else None)


def make_loss(cfg, actor):
    model = model_of(actor)
    return ExpertPPOLoss(
        actor,
        value_from_actor_output(),  # the actor's model writes state_value in the same pass
        clip_epsilon=float(cfg.loss.clip_epsilon),
        entropy_coeff=float(cfg.loss.entropy_coeff),
        critic_coeff=float(cfg.loss.critic_coeff),
        loss_critic_type=str(cfg.loss.loss_critic_type),
        normalize_advantage=bool(cfg.loss.normalize_advantage),
        switch_coeff=float(cfg.loss.switch_coeff),
        kl_bc_coeff=float(cfg.loss.kl_bc_coeff),
        teacher_coeff=float(cfg.loss.get("teacher_coeff", 0.0)),
        value_std=model.value_target_std if cfg.loss.get("value_norm", True) else None,
    )


def make_optimizer(cfg, actor_params, critic_params, *, fused: bool = True) -> torch.optim.Optimizer:
    """Adam with two groups, "actor" (trunk + policy head) and "critic" (value head), each with its
    own base LR (stored as `base_lr`, scaled by the warm-up / ramp / anneal schedule)."""
    groups = [
        {"params": list(actor_params), "lr": float(cfg.optim.actor_lr), "base_lr": float(cfg.optim.actor_lr), "name": "actor"},
        {"params": list(critic_params), "lr": float(cfg.optim.critic_lr), "base_lr": float(cfg.optim.critic_lr), "name": "critic"},
    ]
    # fused: one kernel over all parameters instead of a Python loop over ~280 tensors (1.7 vs 6.8 ms a
    # step for the default Expert-ADS on one CPU thread); the same update to float rounding.
    # fused=False is the per-tensor loop `expertad-bench train` compares against.
    return torch.optim.Adam(groups, eps=float(cfg.optim.eps), weight_decay=float(cfg.optim.weight_decay), fused=fused)
