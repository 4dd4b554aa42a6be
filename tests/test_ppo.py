"""PPO fine-tuning: the loss, the schedules, config validation and the trainer end to end."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torchrl.modules import MaskedCategorical, ProbabilisticActor

from trainers.ppo_loss import ExpertPPOLoss, categorical_kl, total_loss, value_from_actor_output

N_EXPERTS, TOP_K, N_ACTIONS, OBS = 4, 2, 5, 6


class TinyRouted(nn.Module):
    """A stand-in for Expert-ADS: a router picks TOP_K of N_EXPERTS linear experts per sample and
    writes the same routing outputs the real model does (docs/CONTRACTS.md)."""

    def __init__(self):
        super().__init__()
        self.router = nn.Linear(OBS, N_EXPERTS)
        self.experts = nn.ModuleList(nn.Linear(OBS, 16) for _ in range(N_EXPERTS))
        self.policy = nn.Linear(16, N_ACTIONS)
        self.value = nn.Linear(16, 1)

    def forward(self, obs, action_mask):
        probs = self.router(obs).softmax(-1)  # [B, E]
        top = probs.topk(TOP_K, dim=-1).indices
        mask = torch.zeros_like(probs).scatter(-1, top, 1.0)
        weights = probs * mask
        hidden = sum(weights[..., i : i + 1] * torch.tanh(e(obs)) for i, e in enumerate(self.experts))
        logits = self.policy(hidden).masked_fill(~action_mask, -1e9)
        return logits, self.value(hidden), probs, mask


def make_tiny_actor():
    module = TensorDictModule(
        TinyRouted(),
        in_keys=["obs", "action_mask"],
        out_keys=["logits", "state_value", "router_probs", "expert_mask"],
    )
    return ProbabilisticActor(
        module,
        in_keys={"logits": "logits", "mask": "action_mask"},
        out_keys=["action"],
        distribution_class=MaskedCategorical,
        return_log_prob=True,
        log_prob_key="action_log_prob",
        default_interaction_type=InteractionType.RANDOM,
    )


def random_batch(actor, n=32, seed=0):
    gen = torch.Generator().manual_seed(seed)
    mask = torch.ones(n, N_ACTIONS, dtype=torch.bool)
    mask[: n // 2, 0] = False  # some actions unavailable
    td = TensorDict({"obs": torch.randn(n, OBS, generator=gen), "action_mask": mask}, batch_size=[n])
    with torch.no_grad():
        actor(td)
    td["advantage"] = torch.randn(n, 1, generator=gen)
    td["value_target"] = torch.randn(n, 1, generator=gen)
    return td


def make_loss(actor, **kw):
    kw.setdefault("switch_coeff", 0.5)
    return ExpertPPOLoss(actor, value_from_actor_output(), clip_epsilon=0.2, entropy_coeff=0.01, **kw)


def test_switch_loss_is_in_the_total_and_its_gradient_reaches_the_router():
    torch.manual_seed(0)
    actor = make_tiny_actor()
    loss = make_loss(actor)
    out = loss(random_batch(actor))
    assert {"loss_objective", "loss_critic", "loss_entropy", "loss_switch"} <= set(out.keys())
    assert torch.allclose(out["loss_switch"], 0.5 * out["switch_loss"])
    assert out["expert_load"].shape == (N_EXPERTS,)
    # Only the switch term: the router gets a gradient from it (f is a count, P carries it).
    router = actor.module[0].module.router
    actor.zero_grad()
    out["loss_switch"].backward()
    assert router.weight.grad is not None and router.weight.grad.abs().sum() > 0
    # And it is part of the total the trainer minimises.
    out = loss(random_batch(actor))
    total = total_loss(out)
    expected = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"] + out["loss_switch"]
    assert torch.allclose(total, expected)


def test_switch_loss_comes_from_the_loss_own_forward(monkeypatch):
    """The routing outputs stored in the collected batch are detached; the loss must use the
    fresh ones from its own (single) actor pass."""
    torch.manual_seed(0)
    actor = make_tiny_actor()
    loss = make_loss(actor)
    batch = random_batch(actor)
    calls = []
    core = actor.module[0].module
    original = core.forward
    monkeypatch.setattr(core, "forward", lambda *a: calls.append(1) or original(*a))
    out = loss(batch)
    assert len(calls) == 1  # one model pass gives logits, value and routing
    assert out["loss_switch"].requires_grad


def test_kl_anchor_zero_at_init_and_positive_after_drift():
    torch.manual_seed(0)
    actor = make_tiny_actor()
    batch = random_batch(actor)
    batch["bc_logits"] = batch["logits"].clone()
    loss = make_loss(actor, kl_bc_coeff=1.0)
    out = loss(batch)
    assert out["kl_bc"].abs() < 1e-6
    with torch.no_grad():
        actor.module[0].module.policy.bias.add_(torch.tensor([0.0, 2.0, 0.0, -1.0, 0.0]))
    out = loss(batch)
    assert out["kl_bc"] > 1e-3 and torch.allclose(out["loss_kl_bc"], out["kl_bc"])
    loss.kl_bc_coeff.fill_(0.25)
    assert torch.allclose(loss(batch)["loss_kl_bc"], 0.25 * out["kl_bc"])


def test_kl_anchor_without_bc_logits_is_a_clear_error():
    actor = make_tiny_actor()
    with pytest.raises(KeyError, match="bc_logits"):
        make_loss(actor, kl_bc_coeff=0.1)(random_batch(actor))


def test_categorical_kl_handles_masked_actions():
    p = torch.tensor([[0.0, 1.0, -1e9], [1.0, 1.0, float("-inf")]])
    q = torch.tensor([[1.0, 0.0, -1e9], [1.0, 1.0, float("-inf")]])
    kl = categorical_kl(p, q)
    assert torch.isfinite(kl).all() and kl[0] > 0 and kl[1].abs() < 1e-7


def test_dense_model_gets_no_switch_term():
    module = TensorDictModule(nn.Linear(OBS, N_ACTIONS), in_keys=["obs"], out_keys=["logits"])
    value = TensorDictModule(nn.Linear(OBS, 1), in_keys=["obs"], out_keys=["state_value"])
    actor = ProbabilisticActor(module, in_keys={"logits": "logits", "mask": "action_mask"}, out_keys=["action"],
                               distribution_class=MaskedCategorical, return_log_prob=True,
                               log_prob_key="action_log_prob")
    loss = ExpertPPOLoss(actor, value, switch_coeff=0.5)
    out = loss(random_batch(actor))
    assert "loss_switch" not in out.keys()
