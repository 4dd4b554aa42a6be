"""Pure functions of expertad: soft top-k, sparse attention patterns, switch loss, noisy gate."""

import math

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from _model_obs import one_thread
from expertad import noisy_top_k_gate, query_key_centres, soft_top_k, sparse_attention, switch_loss

_single_thread = pytest.fixture(autouse=True, scope="module")(one_thread)


def paper_scores(batch, d, scale=1.0, seed=0, dtype=torch.float32):
    """LayerNorm'ed features times random weights, as in the Learned Adapter (eq. q1)."""
    g = torch.Generator().manual_seed(seed)
    feats = torch.nn.functional.layer_norm(torch.randn(batch, d, generator=g), (d,))
    return (feats * torch.randn(d, generator=g) * scale).to(dtype)


# ---------------------------------------------------------------------------------------- soft top-k
REGS = pytest.mark.parametrize("reg", ["shannon", "binary"])


@REGS
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("epsilon", [1.0, 0.1, 0.01, 1e-3])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_soft_top_k_sums_and_bounds(dtype, epsilon, scale, reg):
    d, k = 256, 128  # the paper's shape
    lam = soft_top_k(paper_scores(8, d, scale, dtype=dtype), k, epsilon, iters=50, regularizer=reg)
    assert lam.shape == (8, d) and lam.dtype == dtype
    assert (lam >= 0).all() and (lam <= 1).all()
    assert (lam.sum(-1) - k).abs().max().item() <= 1e-3 * k


@REGS
@pytest.mark.parametrize("d,k", [(64, 5), (64, 32), (10, 9), (7, 0.5)])
def test_soft_top_k_other_sizes_and_leading_dims(d, k, reg):
    s = paper_scores(6, d).view(2, 3, d)
    lam = soft_top_k(s, k, 0.01, 50, regularizer=reg)
    assert lam.shape == (2, 3, d)
    assert (lam.sum(-1) - k).abs().max().item() <= 1e-3 * k


@REGS
def test_soft_top_k_edge_cases(reg):
    s = torch.randn(3, 8)
    assert torch.equal(soft_top_k(s, 8, 0.1, regularizer=reg), torch.ones(3, 8))  # τ = d
    for bad_k in (0, -1, 9):
        with pytest.raises(ValueError, match="k="):
            soft_top_k(s, bad_k, 0.1, regularizer=reg)
    with pytest.raises(ValueError, match="epsilon"):
        soft_top_k(s, 2, 0.0, regularizer=reg)
    # equal scores: every channel gets k/d
    assert torch.allclose(soft_top_k(torch.zeros(2, 8), 2, 0.1, regularizer=reg), torch.full((2, 8), 0.25), atol=1e-5)
    # ties: tied channels get the same value, at any ε
    for eps in (1.0, 0.01, 1e-3):
        lam = soft_top_k(torch.tensor([[2.0, 2.0, 2.0, 0.0, 0.0, -1.0]]), 2, eps, regularizer=reg)
        assert torch.allclose(lam[0, :3], lam[0, :1].expand(3)) and torch.allclose(lam[0, 3:5], lam[0, 3:4].expand(2))
        assert abs(lam.sum().item() - 2) <= 2e-3


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_soft_top_k_shannon_solver_converges_without_its_exact_start(monkeypatch, dtype):
    # the sorted exact start usually leaves nothing to do; the safeguarded loop alone must still
    # meet the guarantee (from the equal-scores start)
    import expertad.functional as fn
    monkeypatch.setattr(fn, "_shannon_start", lambda z, k: -z.mean(-1, keepdim=True) + math.log(k / z.shape[-1]))
    for eps in (1.0, 0.1, 0.01, 1e-3):
        for scale in (1e-3, 1.0, 1e3):
            lam = soft_top_k(paper_scores(8, 256, scale, dtype=dtype), 128, eps, iters=50)
            assert (lam.sum(-1) - 128).abs().max().item() <= 1e-3 * 128, (eps, scale)


def test_soft_top_k_rejects_unknown_regularizer():
    with pytest.raises(ValueError, match="regularizer"):
        soft_top_k(torch.randn(2, 8), 2, 0.1, regularizer="tsallis")


def test_soft_top_k_shannon_is_the_kkt_solution():
    # λ_i = min(1, exp((s_i + b)/ε)): on uncapped channels ε·log λ_i - s_i is one constant b
    s = paper_scores(4, 256, 1.0, dtype=torch.float64)
    for eps in (1.0, 0.1, 0.03):
        lam = soft_top_k(s, 128, eps, regularizer="shannon", tol=1e-12)
        free = lam < 1 - 1e-9
        b = eps * lam.clamp_min(1e-300).log() - s
        for row in range(4):
            br = b[row][free[row]]
            assert br.numel() > 0 and (br.max() - br.min()).item() < 1e-8
            # capped channels are exactly the top scores: min capped score >= max free score
            if (~free[row]).any():
                assert s[row][~free[row]].min() >= s[row][free[row]].max()
        # and it is the fixed point of Lei et al.'s water-filling iteration b <- ε log((k - #capped)/Σ_free e^{s/ε})
        z = (s / eps)
        bb = torch.zeros(4, 1, dtype=torch.float64)
        for _ in range(500):
            lam_it = (z + bb).clamp(max=0).exp()
            capped = lam_it >= 1
            bb = torch.log((128 - capped.sum(-1, keepdim=True)) / (z.exp() * ~capped).sum(-1, keepdim=True))
        assert torch.allclose(lam, (z + bb).clamp(max=0).exp(), atol=1e-6)


def test_soft_top_k_the_two_operators_differ_at_paper_size():
    s = paper_scores(8, 256, 1.0, dtype=torch.float64)
    diff = (soft_top_k(s, 128, 0.05, regularizer="shannon") - soft_top_k(s, 128, 0.05, regularizer="binary")).abs()
    assert diff.max().item() > 0.1  # not the same operator under another name


@REGS
def test_soft_top_k_gradient_is_exact(reg):
    torch.manual_seed(0)
    s = torch.randn(3, 7, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: soft_top_k(x, 3, 0.5, 50, tol=1e-12, regularizer=reg), (s,))
    s2 = torch.randn(2, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: soft_top_k(x, 2.5, 0.2, 50, tol=1e-12, regularizer=reg), (s2,))


@REGS
def test_soft_top_k_gradient_keeps_the_constraint(reg):
    # d/ds of Σλ is zero (the sum is pinned to k); the Jacobian rows sum to zero
    s = torch.randn(4, 16, dtype=torch.float64, requires_grad=True)
    soft_top_k(s, 5, 0.3, tol=1e-12, regularizer=reg).sum().backward()
    assert s.grad.abs().max().item() < 1e-8


@REGS
def test_soft_top_k_approaches_hard_top_k(reg):
    torch.manual_seed(0)
    s = torch.randn(5, 32, dtype=torch.float64)
    k = 8
    hard = torch.zeros_like(s).scatter(-1, s.topk(k, -1).indices, 1.0)
    dists = [(soft_top_k(s, k, eps, 50, regularizer=reg) - hard).abs().sum().item()
             for eps in (1.0, 0.3, 0.1, 0.03, 0.01, 1e-3)]
    assert all(a > b for a, b in zip(dists, dists[1:])), dists
    assert dists[-1] < 0.05


# ---------------------------------------------------------------------------------------- sparse attention
def masked_dense_reference(q, k, v, pattern, block_size=None, window=None, topk=None):
    lq, lk = q.shape[2], k.shape[2]
    scores = q @ k.transpose(-1, -2) / math.sqrt(q.shape[-1])  # [B,H,Lq,Lk]
    c = ((torch.arange(lq) + 0.5) * lk / lq).floor().long().clamp(max=lk - 1)  # documented mapping
    j = torch.arange(lk)
    if pattern == "block":
        mask = (j[None, :] // block_size) == (c[:, None] // block_size)
    elif pattern == "sliding":
        mask = (j[None, :] - c[:, None]).abs() <= window
    elif pattern == "topk":
        full = scores.sum(1, keepdim=True)  # Q_i·K_j over all d = heads·d_head dimensions
        mask = full >= full.topk(min(topk, lk), -1).values[..., -1:]
    else:
        mask = torch.ones(lq, lk, dtype=torch.bool)
    return scores.masked_fill(~mask, float("-inf")).softmax(-1) @ v


LENGTHS = [(16, 16), (13, 13), (16, 32), (16, 72), (16, 36), (16, 77), (7, 30), (30, 7), (1, 5), (5, 1)]
PATTERNS = [("block", {"block_size": 8}), ("block", {"block_size": 3}), ("sliding", {"window": 4}),
            ("sliding", {"window": 0}), ("sliding", {"window": 2}), ("topk", {"topk": 8}), ("topk", {"topk": 3}),
            ("dense", {})]


@pytest.mark.parametrize("lq,lk", LENGTHS)
@pytest.mark.parametrize("pattern,kw", PATTERNS, ids=[f"{p}-{list(kw.values())}" for p, kw in PATTERNS])
def test_sparse_attention_matches_masked_dense(lq, lk, pattern, kw):
    g = torch.Generator().manual_seed(lq * 100 + lk)
    q, k, v = (torch.randn(2, 4, n, 8, generator=g, dtype=torch.float64) for n in (lq, lk, lk))
    out = sparse_attention(q, k, v, pattern, **kw)
    assert out.shape == (2, 4, lq, 8)
    torch.testing.assert_close(out, masked_dense_reference(q, k, v, pattern, **kw), atol=1e-10, rtol=1e-10)


def test_sparse_attention_gradients_match_reference():
    g = torch.Generator().manual_seed(1)
    for pattern, kw in PATTERNS:
        q, k, v = (torch.randn(1, 2, n, 4, generator=g, dtype=torch.float64, requires_grad=True) for n in (16, 36, 36))
        grads = torch.autograd.grad(sparse_attention(q, k, v, pattern, **kw).square().sum(), (q, k, v))
        ref = torch.autograd.grad(masked_dense_reference(q, k, v, pattern, **kw).square().sum(), (q, k, v))
        for a, b in zip(grads, ref):
            torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-9)


@pytest.mark.parametrize("pattern,kw", [("block", {"block_size": 16}), ("sliding", {"window": 8})])
@pytest.mark.parametrize("lq", [256, 64])
def test_block_and_sliding_skip_the_work(pattern, kw, lq):
    q, k, v = torch.randn(1, 2, lq, 16), torch.randn(1, 2, 256, 16), torch.randn(1, 2, 256, 16)

    def flops(p, **a):
        with FlopCounterMode(display=False) as counter:
            sparse_attention(q, k, v, p, **a)
        return counter.get_total_flops()

    assert flops(pattern, **kw) < 0.25 * flops("dense")


def test_query_key_centres():
    assert query_key_centres(5, 5).tolist() == [0, 1, 2, 3, 4]
    assert query_key_centres(4, 8).tolist() == [1, 3, 5, 7]
    assert query_key_centres(3, 1).tolist() == [0, 0, 0]


def test_sparse_attention_rejects_bad_arguments():
    q = torch.randn(1, 2, 4, 8)
    with pytest.raises(ValueError, match="unknown pattern"):
        sparse_attention(q, q, q, "strided")
    with pytest.raises(ValueError, match="block_size"):
        sparse_attention(q, q, q, "block")
    with pytest.raises(ValueError, match="expected q"):
        sparse_attention(q, q[..., :4], q[..., :4], "dense")


# ---------------------------------------------------------------------------------------- switch loss
def test_switch_loss_is_one_under_uniform_routing():
    n, b, k = 8, 64, 4
    probs = torch.full((b, n), 1 / n)
    mask = torch.zeros(b, n)
    for i in range(b):  # balanced round-robin assignment of k experts
        mask[i, [(i + j) % n for j in range(k)]] = 1
    assert switch_loss(probs, mask).item() == pytest.approx(1.0, abs=1e-6)


def test_switch_loss_grows_under_collapse():
    n, b, k = 8, 16, 2
    probs = torch.zeros(b, n)
    probs[:, 0] = 0.9
    probs[:, 1:] = 0.1 / (n - 1)
    mask = torch.zeros(b, n)
    mask[:, :k] = 1
    loss = switch_loss(probs, mask)
    assert loss.item() > 1.5
    full = torch.zeros(b, n)
    full[:, 0] = 1
    assert switch_loss(full, mask).item() == pytest.approx(n / k)


def test_switch_loss_gradient_and_shape_check():
    logits = torch.randn(10, 8, requires_grad=True)
    probs = logits.softmax(-1)
    mask = torch.zeros_like(probs).scatter(-1, probs.topk(2, -1).indices, 1.0)
    switch_loss(probs, mask).backward()
    assert logits.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="switch_loss"):
        switch_loss(probs, mask[:, :4])


# ---------------------------------------------------------------------------------------- noisy gate
def test_noisy_gate_noise_only_in_training_and_when_enabled():
    torch.manual_seed(0)
    x, wg, wn = torch.randn(32, 16), torch.randn(16, 8), torch.randn(16, 8)
    clean = noisy_top_k_gate(x, wg, wn, 2, training=False, noise=True)
    torch.testing.assert_close(clean.logits, x @ wg)
    off = noisy_top_k_gate(x, wg, wn, 2, training=True, noise=False)
    torch.testing.assert_close(off.logits, x @ wg)
    noisy = noisy_top_k_gate(x, wg, wn, 2, training=True, noise=True)
    assert not torch.allclose(noisy.logits, x @ wg)


def test_noisy_gate_outputs_and_stats():
    x, wg = torch.randn(20, 16), torch.randn(16, 8)
    out = noisy_top_k_gate(x, wg, None, 3, training=True)
    probs = (x @ wg).softmax(-1)
    torch.testing.assert_close(out.probs, probs)
    assert out.topk_idx.shape == (20, 3) and out.mask.sum(-1).eq(3).all()
    torch.testing.assert_close(out.weights.gather(-1, out.topk_idx), out.topk_weights)
    torch.testing.assert_close(out.weights, probs * out.mask)  # R(x) = TopK(softmax(g), k)
    st = out.stats
    assert st["load"].sum().item() == pytest.approx(1.0)
    torch.testing.assert_close(st["entropy"], -(probs * probs.log()).sum(-1))
    assert st["unused_experts"].sum() == st["num_unused"]
    assert torch.equal(st["unused_experts"], out.mask.sum(0) == 0)
    with pytest.raises(ValueError, match="k=9"):
        noisy_top_k_gate(x, wg, None, 9, training=False)
