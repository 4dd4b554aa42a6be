"""Sparse attention of the experts (paper eq. sparse attention): block, sliding-window and global
top-k patterns, per-query key sets, and the per-token pair attention of token routing.

Only the keys a query may see are gathered and attended (no masked dense matrix): the skipped work
is really skipped. Pure functions; :mod:`expertad.modules` wraps them.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import torch

__all__ = ["sparse_attention", "token_pair_attention", "query_key_centres", "softmax_rows"]


def _plan_cache(fn):
    """lru_cache for the index / mask plans, built outside inference mode: a plan first made under
    `torch.inference_mode()` (a benchmark, an evaluation) would otherwise be an inference tensor
    that a later training forward in the same process cannot save for backward."""
    cached = functools.lru_cache(maxsize=256)(fn)

    @functools.wraps(fn)
    def plan(*args):
        with torch.inference_mode(False):
            return cached(*args)

    plan.cache_clear = cached.cache_clear
    return plan


# --------------------------------------------------------------------------------------------
# Sparse attention (paper eq. sparse attention)
# --------------------------------------------------------------------------------------------
@_plan_cache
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


@_plan_cache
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


@_plan_cache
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


def _key_set_table(lk: int, key_sets: tuple) -> torch.Tensor:
    # key_sets[i] = C_i as key positions -> idx [Lq, S], each row padded with its set's last key
    if any(len(ks) == 0 or min(ks) < 0 or max(ks) >= lk for ks in key_sets):
        raise ValueError(f"sparse_attention: key_sets must be non-empty sets of positions in [0, {lk})")
    span = max(len(ks) for ks in key_sets)
    return torch.tensor([list(ks) + [ks[-1]] * (span - len(ks)) for ks in key_sets], dtype=torch.long)


class _KeySetPlan(NamedTuple):
    """Explicit C_i, computed in two kinds of groups: ``shared`` = (queries, keys) pairs where several
    queries have the same C_i (one small dense attention over the gathered keys each), and
    ``single`` = the queries with a C_i of their own, batched as one gather [n, S] (scores by a
    broadcast multiply-sum, no tiny matmuls). ``inverse`` puts the concatenated rows back in query order."""

    shared: tuple  # ((q_idx [n_g], k_idx [S_g]), ...)
    single_q: torch.Tensor | None  # [n] queries with their own C_i
    single_k: torch.Tensor | None  # [n, S] their keys (padded with a repeat)
    single_bias: torch.Tensor | None  # [n, S] 0 / -inf on the padding, None without padding
    single_start: int | None  # the single keys are the contiguous range start.. (a view, no gather)
    shared_start: tuple  # per shared group: first key when its keys are a contiguous range, else None
    inverse: torch.Tensor | None  # [Lq] row of the concatenated result holding query i (None: identity)


@_plan_cache
def _key_set_plan(lk: int, key_sets: tuple) -> _KeySetPlan:
    # explicit C_i per query (the experts' patterns by meaning, ModelConfig.expert_key_sets)
    _key_set_table(lk, key_sets)  # validates
    by_set: dict[tuple, list[int]] = {}
    for i, ks in enumerate(key_sets):
        by_set.setdefault(tuple(ks), []).append(i)
    shared = [(q, ks) for ks, q in by_set.items() if len(q) > 1]
    singles = [(q[0], ks) for ks, q in by_set.items() if len(q) == 1]
    order: list[int] = []
    single_q = single_k = single_bias = None
    if singles:
        idx = _key_set_table(lk, tuple(ks for _, ks in singles))
        n = torch.tensor([len(ks) for _, ks in singles]).view(-1, 1)
        pad = torch.arange(idx.shape[1]).view(1, -1) >= n
        single_q, single_k = torch.tensor([q for q, _ in singles]), idx
        single_bias = torch.zeros(idx.shape).masked_fill_(pad, float("-inf")) if bool(pad.any()) else None
        order += [q for q, _ in singles]
    for q, _ in shared:
        order += q
    inverse = torch.empty(len(key_sets), dtype=torch.long)
    inverse[torch.tensor(order)] = torch.arange(len(order))

    def start_of(keys: list[int]) -> int | None:  # contiguous range -> its first key
        return keys[0] if keys == list(range(keys[0], keys[0] + len(keys))) else None

    single_start = start_of(single_k.flatten().tolist()) if single_k is not None else None
    return _KeySetPlan(tuple((torch.tensor(q), torch.tensor(ks)) for q, ks in shared), single_q, single_k,
                       single_bias, single_start, tuple(start_of(list(ks)) for _, ks in shared),
                       None if order == list(range(len(key_sets))) else inverse)


def _key_set_attention(q, k, v, plan: _KeySetPlan, scale: float):
    # q [B,H,Lq,dh], k/v [B,H,Lk,dh] -> [B,H,Lq,dh]; only the keys of C_i are touched
    dev = q.device
    parts = []
    if plan.single_q is not None:
        n, span = plan.single_k.shape
        qs = q.index_select(2, plan.single_q.to(dev)) * scale  # [B,H,n,dh]
        if plan.single_start is not None:  # e.g. each agent's own track: consecutive blocks, a view
            ks = k.narrow(2, plan.single_start, n * span).unflatten(2, (n, span))  # [B,H,n,S,dh]
            vs = v.narrow(2, plan.single_start, n * span).unflatten(2, (n, span))
        else:
            flat = plan.single_k.to(dev).flatten()
            ks = k.index_select(2, flat).unflatten(2, (n, span))  # [B,H,n,S,dh]
            vs = v.index_select(2, flat).unflatten(2, (n, span))
        scores = (ks * qs.unsqueeze(-2)).sum(-1)  # [B,H,n,S]
        if plan.single_bias is not None:
            scores = scores + plan.single_bias.to(device=dev, dtype=scores.dtype)
        parts.append((_softmax(scores).unsqueeze(-1) * vs).sum(-2))  # [B,H,n,dh]
    for (q_idx, k_idx), start in zip(plan.shared, plan.shared_start):
        qg = q.index_select(2, q_idx.to(dev)) * scale  # [B,H,n_g,dh]
        if start is not None:
            kg, vg = k.narrow(2, start, k_idx.numel()), v.narrow(2, start, k_idx.numel())  # [B,H,S_g,dh]
        else:
            kg, vg = k.index_select(2, k_idx.to(dev)), v.index_select(2, k_idx.to(dev))
        parts.append(_pv(_softmax(torch.matmul(qg, kg.transpose(-1, -2))), vg))
    out = parts[0] if len(parts) == 1 else torch.cat(parts, 2)
    return out if plan.inverse is None else out.index_select(2, plan.inverse.to(dev))


@_plan_cache
def _key_set_gather(lk: int, key_sets: tuple) -> tuple[torch.Tensor, torch.Tensor]:
    # for per-token dispatch: idx [Lq, S] and additive bias [Lq, S] (0 in C_i, -inf on padding)
    idx = _key_set_table(lk, key_sets)
    n = torch.tensor([len(ks) for ks in key_sets]).view(-1, 1)
    bias = torch.zeros(idx.shape).masked_fill_(torch.arange(idx.shape[1]).view(1, -1) >= n, float("-inf"))
    return idx, bias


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
                     topk: int | None = None, key_sets: tuple | None = None) -> torch.Tensor:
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
        key_sets: for ``"block"`` / ``"sliding"``, C_i given explicitly as a tuple (one per query)
            of tuples of key positions, instead of by index arithmetic. This is how the experts
            use the patterns: C_i is defined by what the tokens stand for
            (:meth:`ModelConfig.expert_key_sets`); it costs |C_i| scores per query.
        Query→key mapping without ``key_sets``: c(i) = ⌊(i + ½)·Lk/Lq⌋ (:func:`query_key_centres`), i.e. c(i) = i when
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
    if key_sets is not None and pattern in ("block", "sliding"):
        if len(key_sets) != q.shape[2]:
            raise ValueError(f"sparse_attention: {len(key_sets)} key_sets for {q.shape[2]} queries")
        return _key_set_attention(q, k, v, _key_set_plan(k.shape[2], tuple(map(tuple, key_sets))), scale)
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


def token_pair_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, rows: torch.Tensor,
                         positions: torch.Tensor, pattern: str, *, topk: int | None = None,
                         key_sets: tuple | None = None) -> torch.Tensor:
    r"""The same MHCA for a set of dispatched (sample, query position) pairs (per-token routing).

    Args:
        q: [P, heads, d_head], one query per pair; k, v: [B', heads, Lk, d_head] keys of the samples.
        rows: [P] row of k / v that pair p belongs to; positions: [P] the query's position i in
            F_ego (selects C_i).
        pattern / topk / key_sets: as :func:`sparse_attention` ("block" / "sliding" need key_sets).

    Only the pairs given are computed: scores cost P·|C_i| for block / sliding (keys gathered per
    pair), P·Lk for top-k and dense. Returns [P, heads, d_head], equal to the corresponding rows
    of ``sparse_attention`` over all queries.
    """
    scale = 1.0 / math.sqrt(q.shape[-1])
    p_count, heads, dh = q.shape
    lk = k.shape[2]
    if pattern in ("block", "sliding"):
        if key_sets is None:
            raise ValueError(f"token_pair_attention: pattern {pattern!r} needs key_sets")
        idx, bias = _key_set_gather(lk, tuple(map(tuple, key_sets)))
        idx, bias = idx.to(q.device), bias.to(device=q.device, dtype=q.dtype)
        flat = (rows[:, None] * lk + idx.index_select(0, positions)).flatten()  # [P·S]
        kf = k.transpose(1, 2).reshape(-1, heads, dh)  # [B'·Lk, heads, dh]
        vf = v.transpose(1, 2).reshape(-1, heads, dh)
        kg = kf.index_select(0, flat).view(p_count, -1, heads, dh).transpose(1, 2)  # [P, heads, S, dh]
        vg = vf.index_select(0, flat).view(p_count, -1, heads, dh).transpose(1, 2)
        scores = torch.matmul(kg, (q * scale).unsqueeze(-1)).squeeze(-1)  # [P, heads, S]
        scores = scores + bias.index_select(0, positions)[:, None, :]
        return torch.matmul(_softmax(scores).unsqueeze(-2), vg).squeeze(-2)  # [P, heads, dh]
    kg, vg = k.index_select(0, rows), v.index_select(0, rows)  # [P, heads, Lk, dh]
    if pattern == "dense":
        return torch.matmul(_softmax(torch.matmul(q.unsqueeze(2) * scale, kg.transpose(-1, -2))), vg).squeeze(2)
    if pattern == "topk":
        return _topk_attention(q.unsqueeze(2), kg, vg, int(topk), scale).squeeze(2)
    raise ValueError(f"token_pair_attention: unknown pattern {pattern!r}")


softmax_rows = _softmax  # the row softmax of these kernels, shared with expertad.modules
