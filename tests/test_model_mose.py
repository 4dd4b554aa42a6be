"""Mixture of Sparse Experts: real sparse dispatch, equivalence with the dense mixture, batch
independence, gradients into the gate, router noise."""

import pytest
import torch

from _model_obs import one_thread, random_obs
from expertad import EXPERT_NAMES, build_model, switch_loss

_single_thread = pytest.fixture(autouse=True, scope="module")(one_thread)


def trunk_inputs(model, batch=6, seed=0):
    obs, _ = model._read(random_obs((batch,), seed=seed))
    bev = model.bev_encoder(obs["bev"])
    f_ego = model._queries(obs, bev, bev)
    return f_ego, model.tokenizer(obs, bev)


def dense_mixture(mose, f_ego, tokens, weights):
    """Reference: run every expert on every sample and mix with the routing weights (eq. MoE)."""
    out = torch.zeros_like(f_ego)
    for e, (name, expert) in enumerate(mose.experts.items()):
        out = out + weights[:, e, None, None] * expert(f_ego, tokens[name])
    return out


@pytest.mark.parametrize("sparse_attention", [True, False])
def test_sparse_dispatch_equals_dense_mixture_with_all_experts(sparse_attention):
    torch.manual_seed(0)
    model = build_model({"top_k": 8, "sparse_attention": sparse_attention}).eval()
    with torch.no_grad():
        f_ego, tokens = trunk_inputs(model)
        out, gate = model.mose(f_ego, tokens)
        assert gate.mask.eq(1).all()
        torch.testing.assert_close(out, dense_mixture(model.mose, f_ego, tokens, gate.probs), atol=1e-5, rtol=1e-5)


def test_router_off_runs_all_experts_with_equal_weights_and_no_gate():
    torch.manual_seed(0)
    model = build_model({"use_router": False}).eval()
    names = [n for n, _ in model.mose.named_parameters()]
    assert not any(n.startswith(("w_gate", "w_noise", "router_norm")) for n in names), names
    with torch.no_grad():
        f_ego, tokens = trunk_inputs(model)
        out, gate = model.mose(f_ego, tokens)
        assert gate.mask.eq(1).all()
        torch.testing.assert_close(gate.weights, torch.full((6, 8), 1 / 8))
        torch.testing.assert_close(out, dense_mixture(model.mose, f_ego, tokens, torch.full((6, 8), 1 / 8)),
                                   atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("top_k", [1, 2, 4])
def test_only_selected_experts_run(top_k):
    torch.manual_seed(1)
    model = build_model({"top_k": top_k}).eval()
    seen = {name: [] for name in EXPERT_NAMES}
    hooks = [expert.register_forward_hook(lambda mod, args, out, name=name: seen[name].append(args[0].shape[0]))
             for name, expert in model.mose.experts.items()]
    try:
        with torch.no_grad():
            f_ego, tokens = trunk_inputs(model, batch=10)
            out, gate = model.mose(f_ego, tokens)
    finally:
        for h in hooks:
            h.remove()
    counts = gate.mask.sum(0).long().tolist()
    assert gate.mask.sum(-1).eq(top_k).all()
    for e, name in enumerate(EXPERT_NAMES):
        # each expert ran at most once, on exactly the samples routed to it
        assert seen[name] == ([counts[e]] if counts[e] else []), (name, seen[name], counts[e])
    assert sum(sum(v) for v in seen.values()) == 10 * top_k
    # and the result is the weighted mixture over the selected experts only
    with torch.no_grad():
        ref = dense_mixture(model.mose, f_ego, tokens, gate.weights)
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("cfg", [{"kind": "expert"}, {"kind": "expert", "top_k": 1}, {"kind": "dense"}])
def test_sample_output_independent_of_batch(cfg):
    torch.manual_seed(2)
    model = build_model(cfg).eval()
    batch = random_obs((7,), seed=3)
    with torch.no_grad():
        full = model(batch.clone())
        for i in (0, 3, 6):
            alone = model(batch[i:i + 1].clone())
            for key in model.out_keys:
                torch.testing.assert_close(alone[key][0], full[key][i], atol=1e-5, rtol=1e-4)
        # reversing the batch permutes the outputs and nothing else
        rev = model(batch.flip(0).clone() if hasattr(batch, "flip") else batch[torch.arange(6, -1, -1)].clone())
        torch.testing.assert_close(rev["logits"], full["logits"].flip(0), atol=1e-5, rtol=1e-4)


def test_gradients_reach_gate_through_task_and_switch_loss():
    torch.manual_seed(3)
    model = build_model({}).train()
    out = model(random_obs((8,), seed=4))
    task = out["logits"].log_softmax(-1)[:, 1].mean() + out["waypoints"].square().mean()
    g_task = torch.autograd.grad(task, [model.mose.w_gate], retain_graph=True)[0]
    assert g_task.abs().sum() > 0
    sw = switch_loss(out["router_probs"], out["expert_mask"])
    g_sw, g_noise = torch.autograd.grad(sw, [model.mose.w_gate, model.mose.w_noise])
    assert g_sw.abs().sum() > 0 and g_noise.abs().sum() > 0  # noise scale is learnt too


def test_router_noise_absent_in_eval_and_when_disabled():
    torch.manual_seed(4)
    model = build_model({})
    obs = random_obs((16,), seed=5)
    model.eval()
    with torch.no_grad():
        a, b = model(obs.clone()), model(obs.clone())
        torch.testing.assert_close(a["router_logits"], b["router_logits"])
        torch.testing.assert_close(a["logits"], b["logits"])
        model.train()
        n1, n2 = model(obs.clone()), model(obs.clone())
        assert not torch.allclose(n1["router_logits"], n2["router_logits"])
        model.set_router_noise(False)  # PPO: deterministic routing even in train mode
        d1, d2 = model(obs.clone()), model(obs.clone())
        torch.testing.assert_close(d1["router_logits"], d2["router_logits"])
        torch.testing.assert_close(d1["router_logits"], a["router_logits"])
        torch.testing.assert_close(d1["expert_mask"], a["expert_mask"])
    assert build_model({"noisy_gating": False}).mose.noise_enabled is False


# ---------------------------------------------------------------------------------------- per-token routing
def token_mixture(mose, f_ego, tokens, weights):
    """Reference for per-token routing: every expert on every sample, mixed per token. weights [B, L, N]."""
    out = torch.zeros_like(f_ego)
    for e, (name, expert) in enumerate(mose.experts.items()):
        out = out + weights[..., e, None] * expert(f_ego, tokens[name])
    return out


@pytest.mark.parametrize("top_k", [1, 4])
def test_token_dispatch_runs_only_routed_tokens_and_equals_the_mixture(top_k):
    torch.manual_seed(5)
    model = build_model({"routing": "token", "top_k": top_k}).eval()
    pairs = {}
    originals = {}
    for name, expert in model.mose.experts.items():
        originals[name] = expert.forward_pairs

        def counted(f_tok, positions, toks, rows, name=name):
            pairs[name] = (f_tok.shape[0], toks.shape[0])
            return originals[name](f_tok, positions, toks, rows)
        expert.forward_pairs = counted
    with torch.no_grad():
        f_ego, tokens = trunk_inputs(model, batch=5)
        gate = model.mose.gate(f_ego)  # token-level [B·L, N]
        out, per_sample = model.mose(f_ego, tokens)
        b, length = f_ego.shape[:2]
        assert gate.mask.shape == (b * length, 8) and gate.mask.sum(-1).eq(top_k).all()
        counts = gate.mask.sum(0).long().tolist()
        for e, name in enumerate(EXPERT_NAMES):  # each expert ran on exactly its routed tokens
            assert pairs.get(name, (0, 0))[0] == counts[e], name
        assert sum(v[0] for v in pairs.values()) == b * length * top_k
        ref = token_mixture(model.mose, f_ego, tokens, gate.weights.view(b, length, 8))
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    # per-sample outputs: means over the tokens; the mask is the share of tokens per expert (sums to k)
    torch.testing.assert_close(per_sample.mask.sum(-1), torch.full((b,), float(top_k)))
    torch.testing.assert_close(per_sample.probs, gate.probs.view(b, length, 8).mean(1))


def test_token_switch_loss_equals_the_loss_over_tokens():
    torch.manual_seed(6)
    model = build_model({"routing": "token"}).train()
    f_ego, tokens = trunk_inputs(model, batch=4)
    torch.manual_seed(0)
    gate = model.mose.gate(f_ego)
    per_sample = model.mose._per_sample(gate, 4)
    over_tokens = switch_loss(gate.probs, gate.mask)
    torch.testing.assert_close(switch_loss(per_sample.probs, per_sample.mask), over_tokens)
    g = torch.autograd.grad(over_tokens, model.mose.w_gate)[0]
    assert g.abs().sum() > 0


def test_expert_load_has_one_definition_summing_to_one():
    from expertad.functional import expert_load, routing_stats
    mask = torch.zeros(5, 8).scatter(-1, torch.randint(0, 8, (5, 4)), 1.0)
    load = expert_load(mask)
    torch.testing.assert_close(load.sum(), torch.tensor(1.0))
    torch.testing.assert_close(routing_stats(torch.full((5, 8), 1 / 8), mask)["load"], load)
    torch.testing.assert_close(expert_load(torch.ones(3, 8)), torch.full((8,), 1 / 8))


@pytest.mark.parametrize("routing", ["sample", "token"])
def test_expert_ffn_false_is_the_papers_mhca_and_the_default_adds_an_ffn(routing):
    """eq. interaction: F̄_expert = MHCA(F_ego, F_expert, F_expert) with F_expert = Norm(FC(x)), no
    more, with `expert_ffn=False`; the default adds h + FFN(Norm(F_ego + h)) and changes the update.
    Both dispatch paths (per sample, per token pair) use the same expert."""
    torch.manual_seed(0)
    model = build_model({"routing": routing, "expert_ffn": False}).eval()
    with_ffn = build_model({"routing": routing}).eval()
    with_ffn.load_state_dict(model.state_dict(), strict=False)  # same weights apart from the FFNs
    with torch.no_grad():
        f_ego, tokens = trunk_inputs(model)
        for name, expert in model.mose.experts.items():
            assert expert.ffn is None and not hasattr(expert, "ffn_norm")
            mhca = expert.attn(expert.query_norm(f_ego), expert.modality_norm(expert.embed(tokens[name])))
            torch.testing.assert_close(expert(f_ego, tokens[name]), mhca)
            other = with_ffn.mose.experts[name]
            assert not torch.allclose(other(f_ego, tokens[name]), mhca, atol=1e-4)
        n_ffn = sum(p.numel() for n, p in with_ffn.named_parameters() if ".ffn" in n and "mose.experts" in n)
        assert sum(p.numel() for p in with_ffn.parameters()) - sum(p.numel() for p in model.parameters()) == n_ffn > 0
