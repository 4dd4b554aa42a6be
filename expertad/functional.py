"""Pure functions of Expert-ADS: soft top-k, noisy top-k gate, expert load, switch loss (sparse attention: attention.py).

Each function implements one equation of the paper (ExpertAD, Jiang et al., AAAI 2026); the
``nn.Module`` classes in :mod:`expertad.modules` are thin shells around them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F

__all__ = [
    "soft_top_k",
    "PA_REGULARIZERS",
    "switch_loss",
    "expert_load",
    "noisy_top_k_gate",
    "GateOutput",
    "routing_stats",
]


# --------------------------------------------------------------------------------------------
# Learned Adapter: soft top-tau (paper eq. lambda_)
# --------------------------------------------------------------------------------------------
PA_REGULARIZERS = ("shannon", "binary")


def _lam_of(z: torch.Tensor, regularizer: str) -> torch.Tensor:
    # λ as a function of z = (s + b)/ε: Shannon min(1, e^z) (written e^{min(z,0)}, whose gradient
    # is 0 above the cap and never inf·0 = NaN), binary σ(z)
    return z.clamp(max=0.0).exp() if regularizer == "shannon" else z.sigmoid()


def _dlam_of(lam: torch.Tensor, regularizer: str) -> torch.Tensor:
    # dλ/dz at the solution: Shannon λ on the uncapped channels (0 where λ = 1), binary λ(1-λ)
    return torch.where(lam < 1.0, lam, torch.zeros_like(lam)) if regularizer == "shannon" else lam - lam.square()


def _shannon_start(z: torch.Tensor, k: float) -> torch.Tensor:
    # Exact dual b of the Shannon operator (in units of ε) by sorting: with the c largest z capped
    # at 1, b_c = log(k - c) - logsumexp(z_(c+1..d)); b is b_c for the smallest c whose largest
    # uncapped channel stays <= 1 (z_(c+1) + b_c <= 0). O(d log d); the solver loop checks it.
    zs = z.sort(-1, descending=True).values  # [..., d]
    tail = zs.flip(-1).logcumsumexp(-1).flip(-1)  # [..., d]  logsumexp(z_(c+1..d)) at c
    c = torch.arange(z.shape[-1], device=z.device, dtype=z.dtype)
    b_c = torch.log((k - c).clamp_min(torch.finfo(z.dtype).tiny)) - tail  # [..., d]
    ok = (zs + b_c <= 0) & (c < k)
    first = torch.where(ok, c, torch.full_like(c, float(z.shape[-1]))).amin(-1, keepdim=True)
    return b_c.gather(-1, first.long().clamp_max(z.shape[-1] - 1))  # [..., 1]


def soft_top_k(scores: torch.Tensor, k: float, epsilon: float = 0.05, iters: int = 50,
               tol: float = 1e-4, regularizer: str = "shannon") -> torch.Tensor:
    r"""Entropy-regularised soft top-k over the last dimension (paper eq. ``lambda_``).

    Solves, independently for every leading index,

        λ* = argmax_λ  sᵀλ + ε Ω(λ)   s.t.  1ᵀλ = k,  λ ∈ [0, 1]^d.

    Two regularisers Ω (``regularizer``):

    - ``"shannon"`` (default, the paper's operator): Ω(λ) = -Σ_i λ_i log λ_i, the entropy of
      Lei et al. 2023 ("Conditional Adapters", soft top-k of CoDA), whose released iterative
      algorithm converges to its fixed point. The KKT conditions (stationarity s_i + ε(-log λ_i - 1)
      + b' - μ_i = 0 with the multiplier μ_i ≥ 0 of λ_i ≤ 1) give
      λ_i = min(1, exp((s_i + b)/ε)) with one dual variable b.
    - ``"binary"``: Ω(λ) = -Σ_i [λ_i log λ_i + (1-λ_i) log(1-λ_i)], the binary entropy (the
      regulariser of e.g. the LP-relaxation soft top-k of Amos et al. 2019, "The Limited
      Multi-Label Projection Layer"), solution λ_i = σ((s_i + b)/ε). This is *not* Lei et al.'s
      operator; at d = 256, τ = 128 the two differ by 0.2–0.3 per channel. Kept for the ablation.

    In both, b is the root of the increasing function h(b) = Σ_i λ_i(b) - k, and as ε → 0 λ tends
    to the hard top-k indicator.

    **Solver.** b is found with a *safeguarded Newton* method on h (in units of ε). Shannon starts
    from the exact solution by sorting (c largest channels capped, b_c = ε[log(k - c) -
    logsumexp((s_(c+1..d))/ε)] for the smallest consistent c) and its proposal step is the
    water-filling update b + ε·log((k - #capped)/Σ_uncapped λ) (Lei et al.'s iteration), exact once
    the capped set is right; binary starts from the value that is exact for equal scores,
    b₀ = -mean(s) + ε·logit(k/d), and takes Newton steps b - h/h'. The root is bracketed by ``[-max(s) + ε·φ(k/d), -min(s) + ε·φ(k/d)]`` (at those ends
    every λ_i is ≤ resp. ≥ k/d); each step takes the proposal when it lands strictly inside the current
    bracket and the previous step at least halved the bracket, and the bisection midpoint otherwise;
    the bracket shrinks with the sign of h. So the bracket halves at least every second step (50
    steps shrink any score range by 2⁻²⁵; h is continuous and d-Lipschitz in b/ε), the proposals
    make the end game fast, so the sum is
    within 1e-3·k after at most ``iters`` = 50 steps for any ε and score scale (the loop stops early
    once ``|h| ≤ tol·k`` for every row).

    **Gradient.** The solve runs without autograd. b(s) is then re-attached with its exact
    implicit-function derivative: from h(b(s), s) = 0, ∂b/∂s_j = -g_j / Σ_i g_i with g_i = ∂λ_i/∂s_i
    (Shannon: λ_i/ε on the channels below the cap, 0 on capped ones; binary: λ_i(1-λ_i)/ε), so
    ``b = b* - Σ_j ĝ_j (s_j - ŝ_j) / Σ_j ĝ_j`` (hats = detached) has the value b* and the right first
    derivative. Autograd through λ((s + b)/ε) then yields the exact Jacobian diag(g) - g gᵀ / Σg of
    the solution map (checked with ``torch.autograd.gradcheck``).

    Args:
        scores: [..., d] selection scores s.
        k: target mass τ, 0 < k ≤ d (k = d returns ones).
        epsilon: entropy weight ε > 0.
        iters: maximum solver steps.
        tol: early-stop tolerance on |Σλ - k| relative to k.
        regularizer: ``"shannon"`` | ``"binary"`` (see above).

    Returns:
        λ: [..., d] in [0, 1], summing to k along the last dimension.
    """
    if scores.dim() < 1 or scores.shape[-1] < 1:
        raise ValueError(f"soft_top_k: scores must have a non-empty last dimension, got shape {tuple(scores.shape)}")
    if regularizer not in PA_REGULARIZERS:
        raise ValueError(f"soft_top_k: regularizer={regularizer!r}; expected one of {PA_REGULARIZERS}")
    d = scores.shape[-1]
    if not (0 < k <= d):
        raise ValueError(f"soft_top_k: k={k} must satisfy 0 < k <= d={d}")
    if not epsilon > 0:
        raise ValueError(f"soft_top_k: epsilon={epsilon} must be > 0")
    if k == d:
        return torch.ones_like(scores)
    k = float(k)
    with torch.no_grad():
        s = scores.detach()
        # φ(k/d) in units of ε: the per-channel z that gives λ = k/d
        shift = math.log(k / d) if regularizer == "shannon" else math.log(k / (d - k))
        # work in units of epsilon (z = s/ε + b/ε) to save an op per step
        s_e = s / epsilon  # [..., d]
        lo = -s_e.amax(-1, keepdim=True) + shift  # [..., 1]  h(lo) <= 0
        hi = -s_e.amin(-1, keepdim=True) + shift  # [..., 1]  h(hi) >= 0
        if regularizer == "shannon":
            b = _shannon_start(s_e, k).clamp(lo, hi)  # exact up to rounding: usually no step is needed
        else:  # start where the answer is exact for equal scores; Newton from there, bisection as guard
            b = (-s_e.mean(-1, keepdim=True) + shift).clamp(lo, hi)
        tol_k = tol * k
        width = hi - lo  # [..., 1]
        for _ in range(iters):
            lam = _lam_of(s_e + b, regularizer)
            h = lam.sum(-1, keepdim=True) - k
            if torch.linalg.vector_norm(h, float("inf")).item() <= tol_k:
                break
            below = h < 0  # h is increasing in b: the root lies above b
            lo = torch.where(below, b, lo)
            hi = torch.where(below, hi, b)
            # a row whose bracket did not at least halve in this step bisects next: the bracket
            # halves at least every second step whatever the proposals do
            slow = (hi - lo) > 0.5 * width
            width = hi - lo
            if regularizer == "shannon":
                # water-filling step: rescale the uncapped mass to k - #capped (exact once the capped
                # set is right); a NaN/inf step (nothing uncapped, or #capped >= k) fails the bracket test
                free = lam < 1.0
                newton = b + torch.log((k - (~free).sum(-1, keepdim=True)) / (lam * free).sum(-1, keepdim=True))
            else:  # Newton step b - h/h' (per unit b/ε); a NaN/inf step (h' = 0) fails the bracket test
                newton = b - h / _dlam_of(lam, regularizer).sum(-1, keepdim=True)
            b = torch.where((newton > lo) & (newton < hi) & ~slow, newton, (lo + hi) * 0.5)
        lam = _lam_of(s_e + b, regularizer)
        b = b * epsilon
        g = _dlam_of(lam, regularizer) / epsilon  # [..., d]  ∂λ_i/∂s_i at fixed b
        g_sum = g.sum(-1, keepdim=True).clamp_min(torch.finfo(s.dtype).tiny)
    if scores.requires_grad:
        # value b*, derivative db/ds = -g / Σg (implicit function theorem)
        b = b - (g * (scores - s)).sum(-1, keepdim=True) / g_sum
    return _lam_of((scores + b) / epsilon, regularizer)


# --------------------------------------------------------------------------------------------
# Switch loss (paper eq. switch loss)
# --------------------------------------------------------------------------------------------
def expert_load(expert_mask: torch.Tensor) -> torch.Tensor:
    """Expert load, the one definition used everywhere (switch loss, routing stats, logs):
    the share of all routing assignments that went to each expert, [..., N] -> [N], **summing to 1**
    for any top-k (mask.sum over the leading dims / mask.sum()). Under uniform routing every
    expert has load 1/N. (The share of decisions that *use* expert i is k times this.)"""
    m = expert_mask.detach().reshape(-1, expert_mask.shape[-1]).to(torch.float32 if not expert_mask.is_floating_point()
                                                                   else expert_mask.dtype)
    return m.sum(0) / m.sum().clamp_min(1.0)


def switch_loss(router_probs: torch.Tensor, expert_mask: torch.Tensor) -> torch.Tensor:
    r"""Load-balancing loss L_switch = N · Σ_i f_i · P_i (paper eq. ``switch loss``, Fedus et al.).

    Args:
        router_probs: [B, N] (or [B, L, N]) routing probabilities softmax(g(x)) per routed unit.
        expert_mask: same shape, 1 where the expert was selected for the unit (top-k), else 0.

    f_i = :func:`expert_load` (share of the routing assignments, Σ f_i = 1 for any top-k) and
    P_i = mean router_probs[..., i] over all routed units. Per-token routing with the per-sample
    aggregates of :class:`expertad.modules.MixtureOfSparseExperts` (mean over the L tokens of the
    probabilities and of the mask) gives exactly the loss over tokens, since every sample has L
    tokens. Under uniform routing the loss is exactly 1; when the router collapses onto the same
    experts it grows up to N/k. Gradients flow through P (f is a count).
    """
    if router_probs.shape != expert_mask.shape or router_probs.dim() not in (2, 3):
        raise ValueError(f"switch_loss: router_probs {tuple(router_probs.shape)} and expert_mask "
                         f"{tuple(expert_mask.shape)} must both be [B, N] or [B, L, N]")
    n = router_probs.shape[-1]
    f = expert_load(expert_mask).to(router_probs.dtype)  # [N]
    p = router_probs.reshape(-1, n).mean(0)  # [N]
    return n * (f * p).sum()


# --------------------------------------------------------------------------------------------
# Router: noisy top-k gate (paper eqs. gating, Router)
# --------------------------------------------------------------------------------------------
class GateOutput(NamedTuple):
    logits: torch.Tensor  # [B, N] g(x) as used (noisy while training with noise on)
    probs: torch.Tensor  # [B, N] softmax(g(x))
    topk_idx: torch.Tensor  # [B, k] selected experts, by decreasing probability
    topk_weights: torch.Tensor  # [B, k] R(x) of the selected experts
    weights: torch.Tensor  # [B, N] R(x) scattered, 0 where not selected
    mask: torch.Tensor  # [B, N] 1.0 where selected
    stats: dict  # routing statistics, see routing_stats()


def routing_stats(probs: torch.Tensor, mask: torch.Tensor) -> dict:
    """Routing statistics of one batch: ``load`` [N] share of assignments per expert (:func:`expert_load`, sums to 1),
    ``entropy`` [B] entropy of each sample's routing distribution (nats), ``mean_entropy`` [],
    ``unused_experts`` [N] bool (no sample routed to it) and ``num_unused`` []."""
    with torch.no_grad():
        m = mask.to(probs.dtype)
        load = expert_load(m)
        entropy = -(probs * probs.clamp_min(1e-12).log()).sum(-1)
        unused = load == 0
    return {"load": load, "entropy": entropy, "mean_entropy": entropy.mean(),
            "unused_experts": unused, "num_unused": unused.sum()}


def noisy_top_k_gate(x: torch.Tensor, w_gate: torch.Tensor, w_noise: torch.Tensor | None, k: int, *,
                     training: bool, noise: bool = True, noise_epsilon: float = 1e-2,
                     generator: torch.Generator | None = None) -> GateOutput:
    r"""Noisy top-k gating of Shazeer et al. 2017 (paper eqs. ``gating`` and ``Router``).

        g(x) = x·W_gate + η·(softplus(x·W_noise) + ε),  η ~ N(0, 1),
        R(x) = TopK(softmax(g(x)), k).

    The noise term is added only when ``training`` **and** ``noise`` are both true (and
    ``w_noise`` is given); otherwise routing is deterministic. As in the paper the selected weights
    are the softmax probabilities themselves (not renormalised over the k experts).

    Args:
        x: [B, d] router input; w_gate, w_noise: [d, N]; k: experts per sample (1 ≤ k ≤ N).
    """
    n = w_gate.shape[-1]
    if not 1 <= k <= n:
        raise ValueError(f"noisy_top_k_gate: k={k} must be in [1, {n}]")
    logits = x @ w_gate  # [B, N]
    if training and noise and w_noise is not None:
        sigma = F.softplus(x @ w_noise) + noise_epsilon
        eta = torch.randn(logits.shape, dtype=logits.dtype, device=logits.device, generator=generator)
        logits = logits + eta * sigma
    probs = logits.softmax(-1)
    topk_weights, topk_idx = probs.topk(k, dim=-1)  # [B, k]
    weights = torch.zeros_like(probs).scatter(-1, topk_idx, topk_weights)
    mask = torch.zeros_like(probs).scatter(-1, topk_idx, 1.0)
    return GateOutput(logits, probs, topk_idx, topk_weights, weights, mask, routing_stats(probs, mask))
