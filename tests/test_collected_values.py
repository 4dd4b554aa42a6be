"""The trainer's GAE takes the root values from the collected batch (trainers/rl/learner.py
`BatchAdvantage`): that is only right if a synchronous collection computes them with the weights the
update starts from, PopArt's statistics included. Checked on real collectors, after an update and a
weight push, in-process and with two worker processes."""

from __future__ import annotations

import copy

import pytest
import torch

from policies import ACTOR_VALUE_KEY, make_actor_critic, model_of
from trainers.common.cli import compose_config
from trainers.rl.envs import make_env_fns, make_probe_env_fn
from trainers.rl.learner import (collected_values_are_current, make_advantage, make_collector, make_loss,
                                 make_optimizer, push_weights, shutdown_collector, split_parameters)
from trainers.rl.update import ppo_epochs


def _cfg(workers: int, asynchronous: bool = False):
    return compose_config("ppo_finetune", [
        "env.scenarios=[highway]", "seed=3", f"collector.num_workers={workers}", "collector.envs_per_worker=1",
        f"collector.asynchronous={str(asynchronous).lower()}", "collector.frames_per_batch=8",
        "optim.num_epochs=1", "optim.mini_batch_size=8", "loss.kl_bc_coeff=0"])


def test_only_synchronous_local_collection_counts_as_current():
    assert collected_values_are_current(_cfg(1))
    assert collected_values_are_current(_cfg(2))
    assert not collected_values_are_current(_cfg(2, asynchronous=True))
    assert make_advantage(_cfg(2, asynchronous=True), None).collected_value_key is None


@pytest.mark.parametrize("workers", [1, 2])
def test_collected_values_are_the_critics_after_an_update(workers):
    cfg = _cfg(workers)
    probe = make_probe_env_fn(cfg)()
    try:
        torch.manual_seed(0)
        actor, critic = make_actor_critic(probe, dict(cfg.model))
        obs_shapes = {k: tuple(probe.observation_spec[k].shape) for k in critic.in_keys}
    finally:
        probe.close()
    model = model_of(actor)
    model.set_router_noise(False)
    actor.eval()
    critic.eval()
    actor_params, critic_params = split_parameters(actor, critic, obs_shapes)
    loss, adv = make_loss(cfg, actor), make_advantage(cfg, critic)
    optimizer = make_optimizer(cfg, actor_params, critic_params)
    collector = make_collector(cfg, make_env_fns(cfg), actor, 3 * int(cfg.collector.frames_per_batch))
    stale = None  # the critic as it was before the last update
    try:
        for i, data in enumerate(collector):
            obs = data.select(*critic.in_keys).clone(False)
            with torch.no_grad():
                expected = critic(obs).get("state_value")
            # the batch's own values are the current critic's (float rounding: other batch sizes) ...
            torch.testing.assert_close(data.get(ACTOR_VALUE_KEY), expected, rtol=0, atol=1e-5)
            if stale is not None:  # ... and not those of the weights before the update
                with torch.no_grad():
                    old = stale(obs.clone(False)).get("state_value")
                assert (data.get(ACTOR_VALUE_KEY) - old).abs().max() > 1e-3
            stale = copy.deepcopy(critic)
            adv(data)
            model.update_value_normalizer(data.get("value_target"), 0.5)  # PopArt moves buffers too
            ppo_epochs(data, loss, optimizer, num_epochs=1, mini_batch_size=8, max_grad_norm=0.5)
            push_weights(collector)
            if i == 2:
                break
    finally:
        shutdown_collector(collector)
    assert i == 2


def test_recomputed_advantages_move_the_later_epochs(tmp_path):
    # loss.recompute_advantage: the epochs after the first take their advantages from the critic
    # (BatchAdvantage.recompute), not from the collection's values, so the run differs from one
    # that keeps the first epoch's advantages
    from test_ppo import FPB, make_cfg  # the small PPO run of the trainer tests

    from policies.checkpoint import load_checkpoint
    from trainers.ppo_finetune import train

    results = {}
    for recompute in (False, True):
        run = tmp_path / f"recompute_{recompute}"
        train(make_cfg(run, f"train.total_frames={FPB}", f"loss.recompute_advantage={str(recompute).lower()}"))
        results[recompute], _ = load_checkpoint(run / "checkpoints" / "last.pt")
    a, b = results[False]["model"], results[True]["model"]
    assert any(not torch.equal(a[k], b[k]) for k in a)
