"""The stock TorchRL PPO recipe, written as a TorchRL user would, on the project's env and policy.

    collector over envs.make_env -> GAE(value_network=critic) -> replay buffer with
    SamplerWithoutReplacement -> ClipPPOLoss(actor, critic) -> Adam

Nothing here is project-specific glue: if one of these stock components needs a workaround for
our actor or env, this file fails.
"""

from __future__ import annotations

import functools

import torch
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from envs.make import env_factory, make_env
from policies import ACTOR_VALUE_KEY, make_actor_critic

TINY = {"d_model": 16, "heads": 2, "tau": 8, "planner_hidden": 32, "bev_hidden": 4}
DURATION = {"duration": 4}  # short episodes: resets happen inside the tiny batches


def stock_ppo_iteration(collector, actor, critic, frames_per_batch: int, seen: list | None = None) -> dict[str, float]:
    """One iteration of torchrl's sota PPO recipe (sota-implementations/ppo), unchanged (`seen`, when
    given, gets a copy of each collected batch for the test to inspect)."""
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True, deactivate_vmap=True)
    loss_module = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.01)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch), sampler=SamplerWithoutReplacement(),
                          batch_size=frames_per_batch // 2)
    optim = torch.optim.Adam(loss_module.parameters(), lr=1e-4)
    out = {}
    for data in collector:
        if seen is not None:
            seen.append(data.clone())
        with torch.no_grad():
            advantage(data)
        buffer.extend(data.reshape(-1))
        for _ in range(2):
            batch = buffer.sample()
            losses = loss_module(batch)
            loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
            optim.zero_grad()
            loss.backward()
            optim.step()
            out = {k: float(v.detach()) for k, v in losses.items() if k.startswith("loss_")}
        collector.update_policy_weights_()
    return out


def test_check_env_specs_on_make_env():
    env = make_env("highway", seed=0, overrides=DURATION)
    try:
        check_env_specs(env, seed=0)
    finally:
        env.close()


def test_exploration_modes_deterministic_is_the_mode_random_samples():
    env = make_env("highway", seed=0, overrides=DURATION)
    try:
        actor, critic = make_actor_critic(env, TINY)
        td = env.reset()
        with torch.no_grad():
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                greedy = [int(actor(td.clone())["action"]) for _ in range(3)]
            logits = actor(td.clone())["logits"]
            with set_exploration_type(ExplorationType.RANDOM):
                sampled = {int(actor(td.clone())["action"]) for _ in range(200)}
        masked = logits.masked_fill(~td["action_mask"], float("-inf"))
        assert greedy == [int(masked.argmax())] * 3
        assert len(sampled) > 1 and all(td["action_mask"][a] for a in sampled)
        # the actor leaves no key a stock value estimator would try to stack with `next`
        assert "state_value" not in actor(td.clone()).keys()
        assert "state_value" in critic(td.clone()).keys()
    finally:
        env.close()


def test_stock_recipe_with_collector():
    torch.manual_seed(0)
    env = make_env("highway", seed=0, overrides=DURATION)
    actor, critic = make_actor_critic(env, TINY)
    collector = Collector(env, actor, frames_per_batch=16, total_frames=32)
    try:
        losses = stock_ppo_iteration(collector, actor, critic, 16)
    finally:
        collector.shutdown()
        env.close()
    assert set(losses) == {"loss_objective", "loss_critic", "loss_entropy"}
    assert all(torch.isfinite(torch.tensor(v)) for v in losses.values())


def test_stock_recipe_with_multisync_collector():
    """Two worker processes, one driving highway and one merge (the same observation spec), the
    actor's outputs in the batch it trains on."""
    torch.manual_seed(0)
    probe = make_env("highway", seed=0, overrides=DURATION)
    actor, critic = make_actor_critic(probe, TINY)
    probe.close()
    fns = [functools.partial(env_factory, name, seed=s, overrides=DURATION) for name, s in (("highway", 1), ("merge", 2))]
    collector = MultiSyncCollector(fns, actor, frames_per_batch=16, total_frames=16)
    seen = []
    try:
        losses = stock_ppo_iteration(collector, actor, critic, 16, seen)
    finally:
        collector.shutdown()
    assert all(torch.isfinite(torch.tensor(v)) for v in losses.values())
    (data,) = seen
    assert data.numel() == 16
    assert {"action", "action_log_prob", ACTOR_VALUE_KEY, "expert_mask"} <= set(data.keys())
    assert data["action_mask"].gather(-1, data["action"].unsqueeze(-1)).all()
