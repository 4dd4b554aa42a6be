"""The PPO objective for Expert-ADS fine-tuning: TorchRL's clipped PPO plus the MoE terms.

    L = L_clip + c_v L_value - c_H H[pi]                       (ClipPPOLoss, Schulman et al. 2017)
        + alpha_4 * L_switch                                   (paper Eq. L_total; docs/ppo.md)
        + beta(t) * KL(pi_BC || pi_theta)                      (optional anchor to the BC policy)
        + lambda(t) * CE(a_teacher, pi_theta)                  (optional teacher term, "kickstarting")

With `value_std` (PopArt, expertad/heads.py ValueHead) the critic term is divided by sigma^2 of the
value targets: the L2 loss of the normalised value, whatever the scale of the returns.

`L_switch = N * sum_i f_i * P_i` (Switch Transformer load balancing; f_i the share of decisions
dispatched to expert i, P_i the mean router probability of expert i) is computed from the routing
outputs (`router_probs`, `expert_mask`) that the actor writes *during the loss's own forward
pass*: ClipPPOLoss runs the actor once to build the action distribution, and we read the routing
keys out of that very output, so there is no second actor forward and the switch gradient flows
through the same graph as the policy gradient.

The KL anchor uses logits of the frozen BC policy precomputed once per collected batch
(`bc_logits`, written by the trainer) and its coefficient is a buffer the trainer decays.

The teacher term is the cross-entropy of the policy to the demonstrator's action at the states the
policy itself visited (`expert_action`, written by the training envs with `env.teacher`): the
distillation loss of kickstarting (Schmitt et al. 2018, "Kickstarting Deep Reinforcement Learning",
arXiv:1803.03835, with a deterministic teacher the cross-entropy to its one-hot action), i.e. DAgger's
labels inside the RL update. States whose label the action mask excludes are left out of it.
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives import ClipPPOLoss

from expertad.functional import routing_stats, switch_loss
from policies import ACTOR_VALUE_KEY

__all__ = ["ExpertPPOLoss", "value_from_actor_output", "categorical_kl", "routing_statistics", "total_loss"]


def categorical_kl(p_logits: torch.Tensor, q_logits: torch.Tensor) -> torch.Tensor:
    """KL(p || q) for categorical distributions given by logits [..., A] -> [...].

    Actions that p gives no mass (masked to a large negative logit, or -inf) contribute 0, so
    masked actions never produce NaNs.
    """
    p_log = torch.log_softmax(p_logits, dim=-1)
    q_log = torch.log_softmax(q_logits, dim=-1)
    p = p_log.exp()
    terms = torch.where(p > 0, p * (p_log - q_log), torch.zeros_like(p))
    return terms.sum(-1)


def routing_statistics(router_probs: torch.Tensor, expert_mask: torch.Tensor) -> dict[str, torch.Tensor]:
    """The loss output's routing entries from `expertad.functional.routing_stats` (the one definition):
    `expert_load` [E] (shares of all assignments, summing to 1), `routing_entropy` [], `dead_experts` []."""
    probs = router_probs.reshape(-1, router_probs.shape[-1]).detach()
    stats = routing_stats(probs, expert_mask.reshape(-1, expert_mask.shape[-1]).detach())
    return {"expert_load": stats["load"], "routing_entropy": stats["mean_entropy"],
            "dead_experts": stats["num_unused"].to(probs.dtype)}


def value_from_actor_output(actor_value_key: str = ACTOR_VALUE_KEY, value_key: str = "state_value") -> TensorDictModule:
    """A "critic" for ClipPPOLoss that reads the value the actor already wrote.

    Our actor's model computes the value in the same forward as the logits and files it under
    `ACTOR_VALUE_KEY` (policies/actor_critic.py); ClipPPOLoss runs the actor before the critic on
    the same tensordict, so the value is there with its graph, and this module hands it to the
    critic loss as `state_value`. Passing this instead of the standalone critic saves one trunk
    pass per minibatch. Do not combine with `clip_value` (the "old" value in the batch is
    overwritten by the actor's fresh one before the critic loss reads it).
    """
    return TensorDictModule(nn.Identity(), in_keys=[actor_value_key], out_keys=[value_key])


class ExpertPPOLoss(ClipPPOLoss):
    """ClipPPOLoss + alpha_4 * switch loss (+ optional KL-to-BC anchor).

    Args (beyond ClipPPOLoss's):
        switch_coeff: alpha_4, weight of the switch (load-balancing) loss; 0 disables it. Models
            that write no routing keys (DenseADS) get no switch term, whatever the coefficient.
        kl_bc_coeff: initial weight of KL(pi_BC || pi_theta); the trainer schedules it through
            `loss.kl_bc_coeff.fill_(...)`. 0 disables the term.
        teacher_coeff: initial weight of the teacher cross-entropy; scheduled like the KL anchor
            (`loss.teacher_coeff.fill_(...)`). With it > 0 the batch must hold `teacher_action_key`.
        switch_loss_fn: `(router_probs [B,E], expert_mask [B,E]) -> scalar`; defaults to
            `expertad.functional.switch_loss` so BC and PPO share one definition.
        value_std: `() -> sigma` of the value targets (the model's PopArt statistics); the critic
            loss is divided by sigma^2. None: the plain critic loss.
        router_probs_key / expert_mask_key / logits_key / bc_logits_key / teacher_action_key /
            action_mask_key: tensordict keys.

    Output keys added to ClipPPOLoss's: `loss_switch`, `switch_loss` (unweighted, detached),
    `expert_load` [E], `routing_entropy`, `dead_experts`; with the anchor `loss_kl_bc`, `kl_bc`; with
    teacher labels in the batch `loss_teacher`, `teacher_ce` (unweighted, detached) and
    `teacher_agreement` (share of labelled states whose greedy action is the teacher's).
    Every `loss_*` entry is part of the total loss the trainer sums.
    """

    def __init__(
        self,
        actor_network,
        critic_network,
        *,
        switch_coeff: float = 0.01,
        kl_bc_coeff: float = 0.0,
        teacher_coeff: float = 0.0,
        switch_loss_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
        value_std: Callable[[], torch.Tensor] | None = None,
        router_probs_key: str = "router_probs",
        expert_mask_key: str = "expert_mask",
        logits_key: str = "logits",
        bc_logits_key: str = "bc_logits",
        teacher_action_key: str = "expert_action",
        action_mask_key: str = "action_mask",
        **kwargs,
    ) -> None:
        # Non-functional: the loss uses the actor/critic modules themselves, so the parameters the
        # optimiser sees, the ones pushed to the collector workers and the ones checkpointed are
        # the same tensors.
        kwargs.setdefault("functional", False)
        super().__init__(actor_network, critic_network, **kwargs)
        if switch_coeff < 0 or kl_bc_coeff < 0 or teacher_coeff < 0:
            raise ValueError(f"switch_coeff={switch_coeff}, kl_bc_coeff={kl_bc_coeff} and "
                             f"teacher_coeff={teacher_coeff} must be >= 0")
        self.switch_loss_fn = switch_loss if switch_loss_fn is None else switch_loss_fn
        self.value_std = value_std
        self.register_buffer("switch_coeff", torch.tensor(float(switch_coeff)))
        self.register_buffer("kl_bc_coeff", torch.tensor(float(kl_bc_coeff)))
        self.register_buffer("teacher_coeff", torch.tensor(float(teacher_coeff)))
        self.router_probs_key = router_probs_key
        self.expert_mask_key = expert_mask_key
        self.logits_key = logits_key
        self.bc_logits_key = bc_logits_key
        self.teacher_action_key = teacher_action_key
        self.action_mask_key = action_mask_key
        # The tensordict the actor wrote into during the current forward() (None outside it).
        self._actor_output: TensorDictBase | None = None

    @property
    def out_keys(self):
        keys = list(super().out_keys)
        keys += ["loss_switch", "switch_loss", "expert_load", "routing_entropy", "dead_experts", "loss_kl_bc", "kl_bc",
                 "loss_teacher", "teacher_ce", "teacher_agreement"]
        return keys

    @out_keys.setter
    def out_keys(self, values):
        self._out_keys = values

    def _get_cur_log_prob(self, tensordict: TensorDictBase, params=None):
        out = super()._get_cur_log_prob(tensordict, params)
        if params is None:
            # ClipPPOLoss ran the current actor on `tensordict` (its own shallow clone of the
            # batch): the routing outputs of that forward are now in it. Keep a reference so
            # forward() can add the switch loss from this same pass.
            self._actor_output = tensordict
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._actor_output = None
        try:
            td_out = super().forward(tensordict)
            actor_output = self._actor_output
        finally:
            self._actor_output = None
        if actor_output is None:  # pragma: no cover - only if torchrl changes its internals
            raise RuntimeError("ExpertPPOLoss: the actor forward of ClipPPOLoss was not observed")
        if self.value_std is not None and "loss_critic" in td_out.keys():
            td_out.set("loss_critic", td_out.get("loss_critic") / self.value_std().detach() ** 2)
        self._add_routing_terms(td_out, actor_output, tensordict)
        self._add_bc_anchor(td_out, actor_output, tensordict)
        self._add_teacher_term(td_out, actor_output, tensordict)
        return td_out

    def _add_routing_terms(self, td_out: TensorDictBase, actor_output: TensorDictBase, batch: TensorDictBase) -> None:
        router_probs = actor_output.get(self.router_probs_key, None)
        expert_mask = actor_output.get(self.expert_mask_key, None)
        if router_probs is None or expert_mask is None:
            return  # a dense model: no router, no switch loss
        if router_probs is batch.get(self.router_probs_key, None):
            raise RuntimeError(
                f"ExpertPPOLoss: the actor did not write {self.router_probs_key!r} in its forward; the switch "
                "loss must use this pass's routing, not the collected batch's (add the key to its out_keys)"
            )
        n_experts = router_probs.shape[-1]
        router_probs = router_probs.reshape(-1, n_experts)
        expert_mask = expert_mask.reshape(-1, n_experts)
        switch = self.switch_loss_fn(router_probs, expert_mask)
        td_out.set("loss_switch", self.switch_coeff * switch)
        td_out.set("switch_loss", switch.detach())
        for name, value in routing_statistics(router_probs, expert_mask).items():
            td_out.set(name, value)

    def _add_bc_anchor(self, td_out: TensorDictBase, actor_output: TensorDictBase, batch: TensorDictBase) -> None:
        bc_logits = batch.get(self.bc_logits_key, None)
        if bc_logits is None:
            if float(self.kl_bc_coeff) > 0:
                raise KeyError(
                    f"ExpertPPOLoss: kl_bc_coeff={float(self.kl_bc_coeff)} but the batch has no "
                    f"{self.bc_logits_key!r} (the trainer writes them with the frozen BC policy)"
                )
            return
        logits = actor_output.get(self.logits_key)
        kl = categorical_kl(bc_logits.detach(), logits).mean()
        td_out.set("loss_kl_bc", self.kl_bc_coeff * kl)
        td_out.set("kl_bc", kl.detach())

    def _add_teacher_term(self, td_out: TensorDictBase, actor_output: TensorDictBase, batch: TensorDictBase) -> None:
        labels = batch.get(self.teacher_action_key, None)  # int64 [B]
        if labels is None:
            if float(self.teacher_coeff) > 0:
                raise KeyError(
                    f"ExpertPPOLoss: teacher_coeff={float(self.teacher_coeff)} but the batch has no "
                    f"{self.teacher_action_key!r} (the training envs write it with env.teacher)"
                )
            return
        logits = actor_output.get(self.logits_key)  # [B, A], masked actions at a large negative value
        n_actions = logits.shape[-1]
        logits = logits.reshape(-1, n_actions)
        labels = labels.reshape(-1).long()
        mask = batch.get(self.action_mask_key, None)
        # a label the action mask excludes has (near) zero probability under any policy: left out
        available = torch.ones_like(labels, dtype=torch.bool) if mask is None else \
            mask.reshape(-1, n_actions).gather(-1, labels[:, None]).squeeze(-1)
        if not bool(available.any()):
            zero = logits.sum() * 0.0
            td_out.set("loss_teacher", zero)
            td_out.set("teacher_ce", zero.detach())
            td_out.set("teacher_agreement", zero.detach())
            return
        ce = F.cross_entropy(logits[available], labels[available])
        agreement = (logits[available].argmax(-1) == labels[available]).to(logits.dtype).mean()
        td_out.set("loss_teacher", self.teacher_coeff * ce)
        td_out.set("teacher_ce", ce.detach())
        td_out.set("teacher_agreement", agreement.detach())


def total_loss(td_out: TensorDictBase) -> torch.Tensor:
    """Sum of every `loss_*` entry of a loss output."""
    return sum(value for key, value in td_out.items() if key.startswith("loss_"))

