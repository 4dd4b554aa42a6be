"""Pure functions of Expert-ADS: soft top-k, sparse attention, noisy top-k gate, switch loss.

Each function implements one equation of the paper (ExpertAD, Jiang et al., AAAI 2026); the
``nn.Module`` classes in :mod:`expertad.modules` are thin shells around them.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import torch
import torch.nn.functional as F

__all__ = [
    "soft_top_k",
    "switch_loss",
    "sparse_attention",
    "query_key_centres",
    "noisy_top_k_gate",
    "GateOutput",
    "routing_stats",
]


# --------------------------------------------------------------------------------------------
# Learned Adapter: soft top-tau (paper eq. lambda_)
# --------------------------------------------------------------------------------------------
def soft_top_k(scores: torch.Tensor, k: float, epsilon: float = 0.05, iters: int = 50,
               tol: float = 1e-4) -> torch.Tensor:
    r"""Entropy-regularised soft top-k over the last dimension (paper eq. ``lambda_``).

    Solves, independently for every leading index,

        λ* = argmax_λ  sᵀλ + ε Ω(λ)   s.t.  1ᵀλ = k,  λ ∈ [0, 1]^d,

    with the (binary) entropy Ω(λ) = -Σ_i [λ_i log λ_i + (1-λ_i) log(1-λ_i)], the regulariser of
    the soft top-k of Lei et al. 2023 ("Conditional Adapters"). The KKT conditions give the unique
    solution λ_i = σ((s_i + b)/ε), where the dual variable b is the root of the strictly increasing
    function h(b) = Σ_i σ((s_i + b)/ε) - k.  As ε → 0, λ tends to the hard top-k indicator.

    **Solver.** The plain fixed-point iteration of the released code needs thousands of steps when
    ε is small relative to the spread of the scores. Here b is found with a *safeguarded Newton*
    method on h, started from b₀ = -mean(s) + ε·logit(k/d) (exact for equal scores): the root is
    bracketed by
    ``[-max(s) + ε·logit(k/d), -min(s) + ε·logit(k/d)]`` (at those ends every λ_i is ≤ resp. ≥ k/d),
    each step takes the Newton update b - h/h' when it lands strictly inside the current bracket
    and the bisection midpoint otherwise, and the bracket shrinks with the sign of h. Bisection
    alone halves the bracket every step (50 steps shrink any score range by 2⁻⁵⁰), Newton makes the
    end game quadratic, so the sum is within 1e-3·k after at most ``iters`` = 50 steps for any ε and
    score scale (usually < 15; the loop stops early once ``|h| ≤ tol·k`` for every row).

    **Gradient.** The solve runs without autograd. b(s) is then re-attached with its exact
    implicit-function derivative: from h(b(s), s) = 0, ∂b/∂s_j = -g_j / Σ_i g_i with
    g_i = λ_i(1-λ_i)/ε, so ``b = b* - Σ_j ĝ_j (s_j - ŝ_j) / Σ_j ĝ_j`` (hats = detached) has the value
    b* and the right first derivative. Autograd through σ((s + b)/ε) then yields the exact Jacobian
    diag(g) - g gᵀ / Σg of the solution map (checked with ``torch.autograd.gradcheck``).

    Args:
        scores: [..., d] selection scores s.
        k: target mass τ, 0 < k ≤ d (k = d returns ones).
        epsilon: entropy weight ε > 0.
        iters: maximum solver steps.
        tol: early-stop tolerance on |Σλ - k| relative to k.

    Returns:
        λ: [..., d] in [0, 1], summing to k along the last dimension.
    """
    if scores.dim() < 1 or scores.shape[-1] < 1:
        raise ValueError(f"soft_top_k: scores must have a non-empty last dimension, got shape {tuple(scores.shape)}")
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
        shift = epsilon * math.log(k / (d - k))
        lo = -s.amax(-1, keepdim=True) + shift  # [..., 1]  h(lo) <= 0
        hi = -s.amin(-1, keepdim=True) + shift  # [..., 1]  h(hi) >= 0
        # start where the answer is exact for equal scores; Newton from there, bisection as guard.
        # Work in units of epsilon (s/ε, b/ε) to save an op per step.
        s_e = s / epsilon
        lo, hi = lo / epsilon, hi / epsilon
        b = (-s_e.mean(-1, keepdim=True) + shift / epsilon).clamp(lo, hi)
        tol_k = tol * k
        for _ in range(iters):
            lam = (s_e + b).sigmoid_()
            h = lam.sum(-1, keepdim=True) - k
            if torch.linalg.vector_norm(h, float("inf")).item() <= tol_k:
                break
            below = h < 0  # h is increasing in b: the root lies above b
            lo = torch.where(below, b, lo)
            hi = torch.where(below, hi, b)
            # Newton step b - h/h', h' = Σλ(1-λ) (per unit b/ε); a NaN/inf step (h' = 0) fails the test
            newton = b - h / (lam - lam.square()).sum(-1, keepdim=True)
            b = torch.where((newton > lo) & (newton < hi), newton, (lo + hi) * 0.5)
        b = b * epsilon
        lam = torch.sigmoid((s + b) / epsilon)
        g = lam * (1.0 - lam) / epsilon  # [..., d]
        g_sum = g.sum(-1, keepdim=True).clamp_min(torch.finfo(s.dtype).tiny)
    if scores.requires_grad:
        # value b*, derivative db/ds = -g / Σg (implicit function theorem)
        b = b - (g * (scores - s)).sum(-1, keepdim=True) / g_sum
    return torch.sigmoid((scores + b) / epsilon)


# --------------------------------------------------------------------------------------------
# Switch loss (paper eq. switch loss)
# --------------------------------------------------------------------------------------------
def switch_loss(router_probs: torch.Tensor, expert_mask: torch.Tensor) -> torch.Tensor:
    r"""Load-balancing loss L_switch = N · Σ_i f_i · P_i (paper eq. ``switch loss``, Fedus et al.).

    Args:
        router_probs: [B, N] routing probabilities softmax(g(x)) per sample.
        expert_mask: [B, N] 1 where the expert was selected for the sample (top-k), else 0.

    f_i is the share of the batch's routing assignments that went to expert i
    (mask.sum(0) / mask.sum(), so that Σ f_i = 1 for any top-k) and P_i = mean_b router_probs[b, i].
    Under uniform routing (P_i = f_i = 1/N) the loss is exactly 1; when the router collapses onto
    the same experts it grows up to N/k. Gradients flow through P (f is a count).
    """
    if router_probs.shape != expert_mask.shape or router_probs.dim() != 2:
        raise ValueError(f"switch_loss: router_probs {tuple(router_probs.shape)} and expert_mask "
                         f"{tuple(expert_mask.shape)} must both be [B, N]")
    n = router_probs.shape[-1]
    mask = expert_mask.detach().to(router_probs.dtype)
    f = mask.sum(0) / mask.sum().clamp_min(1.0)  # [N]
    p = router_probs.mean(0)  # [N]
    return n * (f * p).sum()


# --------------------------------------------------------------------------------------------
# Sparse attention (paper eq. sparse attention)
# --------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=256)
def _centres_cpu(lq: int, lk: int) -> torch.Tensor:
    i = torch.arange(lq, dtype=torch.float64)
    return ((i + 0.5) * lk / lq).floor().clamp_(0, lk - 1).long()


def query_key_centres(lq: int, lk: int, device=None) -> torch.Tensor:
    """Key position c(i) = floor((i + 0.5)·Lk/Lq) that query i is centred on, [Lq] int64.

    With equal lengths c(i) = i; otherwise the queries are spread evenly over the key sequence
    (query i covers the i-th of Lq equal slices of the keys and sits at that slice's centre).
    """
    c = _centres_cpu(lq, lk)
    return c if device is None else c.to(device)


class _GroupPlan(NamedTuple):
    """Grouped (blocked / banded) computation: queries in G groups of r, each group attending to
    its own S gathered keys. Index tensors are None where the layout is a plain reshape."""

    groups: int  # G
    rows: int  # r queries per group (padded)
    span: int  # S keys per group (padded)
    q_idx: torch.Tensor | None  # [G·r] query gathered into each slot
    out_idx: torch.Tensor | None  # [Lq] slot holding query i
    k_idx: torch.Tensor | None  # [G·S] key gathered into each slot
    mask: torch.Tensor | None  # [G, r, S] bool, True = key j in C_i
    bias: torch.Tensor | None  # [G, r, S] float, 0 where mask else -inf


def _plan_from_sets(lq: int, lk: int, group_of_query: list[int], keys_of_group: list[list[int]],
                    allowed) -> _GroupPlan:
    # allowed(i [.., r, 1], j [.., 1, S]) -> bool: the exact C_i membership, vectorised
    groups = sorted(set(group_of_query))
    members = {g: [i for i in range(lq) if group_of_query[i] == g] for g in groups}
    r = max(len(m) for m in members.values())
    span = max(len(keys_of_group[g]) for g in groups)
    q_idx, out_idx, k_idx, n_keys = [], [0] * lq, [], []
    for gi, g in enumerate(groups):
        for slot, i in enumerate(members[g]):
            out_idx[i] = gi * r + slot
        q_idx += members[g] + [members[g][-1]] * (r - len(members[g]))  # pad with a repeat (discarded)
        k_idx += keys_of_group[g] + [keys_of_group[g][-1]] * (span - len(keys_of_group[g]))
        n_keys.append(len(keys_of_group[g]))
    q_idx_t, out_idx_t, k_idx_t = (torch.tensor(x, dtype=torch.long) for x in (q_idx, out_idx, k_idx))
    g_count = len(groups)
    i_t, j_t = q_idx_t.view(g_count, r, 1), k_idx_t.view(g_count, 1, span)
    real_key = torch.arange(span).view(1, 1, span) < torch.tensor(n_keys).view(g_count, 1, 1)
    mask = real_key & allowed(i_t, j_t)  # [G, r, S]
    plain_q = len(q_idx) == lq and bool((q_idx_t == torch.arange(lq)).all())
    plain_k = len(k_idx) == lk and bool((k_idx_t == torch.arange(lk)).all())
    return _GroupPlan(g_count, r, span, None if plain_q else q_idx_t, None if plain_q else out_idx_t,
                      None if plain_k else k_idx_t, None if bool(mask.all()) else mask,
                      None if bool(mask.all()) else torch.zeros(mask.shape).masked_fill_(~mask, float("-inf")))


@functools.lru_cache(maxsize=256)
def _block_plan(lq: int, lk: int, m: int) -> _GroupPlan:
    # C_i = {j : floor(j/m) = floor(c(i)/m)}: one group per key block that holds some query centre
    centres = _centres_cpu(lq, lk)
    blk = (centres // m).tolist()
    nb = -(-lk // m)
    keys = [list(range(b * m, min((b + 1) * m, lk))) for b in range(nb)]
    allowed = lambda i, j: j // m == centres[i] // m  # noqa: E731
    if lq >= 8 and max(blk.count(b) for b in set(blk)) < 4:
        # under 4 queries per key block (e.g. 16 queries on 9 blocks): the per-block matrices are so
        # small that CPU bmm overhead dominates; use chunks of 4 consecutive queries attending to
        # the union of their blocks instead, restricted to the exact block by the mask
        chunk = [i // 4 for i in range(lq)]
        keys = [list(range(blk[g * 4] * m, min(lk, (blk[min(lq, g * 4 + 4) - 1] + 1) * m)))
                for g in range(-(-lq // 4))]
        return _plan_from_sets(lq, lk, chunk, keys, allowed)
    return _plan_from_sets(lq, lk, blk, keys, allowed)


@functools.lru_cache(maxsize=256)
def _sliding_plan(lq: int, lk: int, w: int) -> _GroupPlan:
    # C_i = [c(i) - w, c(i) + w] ∩ [0, Lk): chunks of r consecutive queries share the union of
    # their bands (Longformer-style chunked band), the exact band is restored by the mask
    centres = _centres_cpu(lq, lk)
    c = centres.tolist()
    # chunks of at least 8 queries: fewer, larger matrices (tiny-matrix bmm overhead dominates here)
    r = max(1, min(lq, max(8, math.ceil((2 * w + 1) * lq / lk))))
    chunk = [i // r for i in range(lq)]
    keys = []
    for g in range(-(-lq // r)):
        first, last = c[g * r], c[min(lq, (g + 1) * r) - 1]
        keys.append(list(range(max(0, first - w), min(lk, last + w + 1))))
    return _plan_from_sets(lq, lk, chunk, keys, lambda i, j: (j - centres[i]).abs() <= w)


def _softmax(x: torch.Tensor) -> torch.Tensor:
    # torch's CPU softmax takes a slow scalar path when the last dim is < 16 (~10x slower here);
    # the explicit form is exact and vectorises. Rows always hold >= 1 finite score.
    if x.shape[-1] >= 16:
        return x.softmax(-1)
    e = (x - x.amax(-1, keepdim=True)).exp()
    return e / e.sum(-1, keepdim=True)


def _pv(p: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    # P @ V for many tiny matrices ([.., r, S] @ [.., S, dh], r and S < 16): CPU bmm is ~2x faster
    # as (Vᵀ Pᵀ)ᵀ with a contiguous Vᵀ (exactly the same sums, only the operand layout changes)
    if p.shape[-2] <= 2 and p.shape[-1] < 16:
        return torch.matmul(v.transpose(-1, -2).contiguous(), p.transpose(-1, -2)).transpose(-1, -2)
    return torch.matmul(p, v)


def _grouped_attention(q, k, v, plan: _GroupPlan, scale: float):
    bsz, heads, lq, dh = q.shape
    dev = q.device
    qg = q if plan.q_idx is None else q.index_select(2, plan.q_idx.to(dev))
    kg = k if plan.k_idx is None else k.index_select(2, plan.k_idx.to(dev))
    vg = v if plan.k_idx is None else v.index_select(2, plan.k_idx.to(dev))
    g, r, s = plan.groups, plan.rows, plan.span
    qg = qg.reshape(bsz, heads, g, r, dh) * scale
    scores = torch.matmul(qg, kg.reshape(bsz, heads, g, s, dh).transpose(-1, -2))  # [B,H,G,r,S]
    if plan.bias is not None:  # additive 0 / -inf: much cheaper than a broadcast masked_fill
        scores = scores + plan.bias.to(device=dev, dtype=scores.dtype)
    out = _pv(_softmax(scores), vg.reshape(bsz, heads, g, s, dh)).reshape(bsz, heads, g * r, dh)
    return out if plan.out_idx is None else out.index_select(2, plan.out_idx.to(dev))


def _topk_attention(q, k, v, topk: int, scale: float):
    # C_i = {j : K_j in Top_k(Q_i K^T)} with the full d-dim query and key (= sum of the per-head
    # dot products), so every head attends over the same k keys. Needs all scores.
    scores = torch.matmul(q * scale, k.transpose(-1, -2))  # [B,H,Lq,Lk]
    if topk >= scores.shape[-1]:
        return torch.matmul(_softmax(scores), v)
    full = scores.sum(1)  # [B,Lq,Lk]  Q_i·K_j over all heads
    kth = full.topk(topk, dim=-1, sorted=False).values.amin(-1, keepdim=True)  # [B,Lq,1]
    # keys below the k-th largest get -inf: an additive [B,1,Lq,Lk] bias (ties with the k-th stay in,
    # as before) costs a tenth of a broadcast masked_fill over the heads
    bias = torch.zeros_like(full).masked_fill_(full < kth, float("-inf"))
    return torch.matmul(_softmax(scores.add_(bias.unsqueeze(1))), v)  # scores is a fresh tensor


def sparse_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, pattern: str, *,
                     block_size: int | None = None, window: int | None = None,
                     topk: int | None = None) -> torch.Tensor:
    r"""MHCA(Q, K, V)_i = Σ_{j∈C_i} softmax_j(Q_i K_jᵀ/√d_k) V_j (paper eq. ``sparse attention``).

    Args:
        q: [B, heads, Lq, d_head]; k, v: [B, heads, Lk, d_head].
        pattern: the set C_i:
            ``"block"``   C_i = {j : ⌊j/m⌋ = ⌊c(i)/m⌋}, m = ``block_size`` (Environmental experts);
            ``"sliding"`` C_i = [c(i) - w, c(i) + w] ∩ [0, Lk), w = ``window`` (Ego-state experts);
            ``"topk"``    C_i = the ``topk`` keys with the largest Q_i K_jᵀ (Navigation experts),
                          Q_i·K_j taken over the full d = heads·d_head dimensions (the sum of the
                          per-head scores), so all heads share C_i and softmax within it;
            ``"dense"``   C_i = all keys.
        Query→key mapping: c(i) = ⌊(i + ½)·Lk/Lq⌋ (:func:`query_key_centres`), i.e. c(i) = i when
        Lq = Lk, and otherwise the query sits at the centre of the i-th of Lq equal slices of keys.

    Block and sliding really skip the work outside C_i: keys are reshaped into blocks (or unfolded
    into bands of 2w+1), so scores cost O(Lq·m) / O(Lq·(2w+1)) instead of O(Lq·Lk). Top-k needs the
    full score matrix to rank the keys.

    Returns:
        [B, heads, Lq, d_head].
    """
    if q.dim() != 4 or k.shape != v.shape or k.dim() != 4 or q.shape[:2] != k.shape[:2] or q.shape[-1] != k.shape[-1]:
        raise ValueError(f"sparse_attention: expected q [B,h,Lq,d], k=v [B,h,Lk,d]; got q {tuple(q.shape)}, "
                         f"k {tuple(k.shape)}, v {tuple(v.shape)}")
    scale = 1.0 / math.sqrt(q.shape[-1])
    if pattern == "dense":
        return torch.matmul(_softmax(torch.matmul(q * scale, k.transpose(-1, -2))), v)
    if pattern == "block":
        if not block_size or block_size < 1:
            raise ValueError(f"sparse_attention: pattern 'block' needs block_size >= 1, got {block_size}")
        return _grouped_attention(q, k, v, _block_plan(q.shape[2], k.shape[2], int(block_size)), scale)
    if pattern == "sliding":
        if window is None or window < 0:
            raise ValueError(f"sparse_attention: pattern 'sliding' needs window >= 0, got {window}")
        return _grouped_attention(q, k, v, _sliding_plan(q.shape[2], k.shape[2], int(window)), scale)
    if pattern == "topk":
        if not topk or topk < 1:
            raise ValueError(f"sparse_attention: pattern 'topk' needs topk >= 1, got {topk}")
        return _topk_attention(q, k, v, int(topk), scale)
    raise ValueError(f"sparse_attention: unknown pattern {pattern!r}; expected 'block', 'sliding', 'topk' or 'dense'")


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
    """Routing statistics of one batch: ``load`` [N] share of assignments per expert,
    ``entropy`` [B] entropy of each sample's routing distribution (nats), ``mean_entropy`` [],
    ``unused_experts`` [N] bool (no sample routed to it) and ``num_unused`` []."""
    with torch.no_grad():
        m = mask.to(probs.dtype)
        load = m.sum(0) / m.sum().clamp_min(1.0)
        entropy = -(probs * probs.clamp_min(1e-12).log()).sum(-1)
        unused = m.sum(0) == 0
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
