"""Sparse patterns by meaning (issue 12, item 2): C_i is what the tokens stand for, skipped keys
cannot reach a query, and permuting the agent slots permutes the per-agent outputs only."""

import pytest
import torch

from _model_obs import one_thread, random_obs
from expertad import ModelConfig, build_model
from expertad.attention import sparse_attention, token_pair_attention

_single_thread = pytest.fixture(autouse=True, scope="module")(one_thread)

SET_EXPERTS = ("tracking", "mapping", "velocity", "yaw", "acceleration")  # block and sliding


@pytest.mark.parametrize("window", [1, 4])
@pytest.mark.parametrize("name", SET_EXPERTS)
def test_keys_outside_c_i_leave_the_query_bit_identical(name, window):
    torch.manual_seed(0)
    model = build_model({"window": window}).eval()
    expert = model.mose.experts[name]
    sets = model.cfg.expert_key_sets(name)
    obs, _ = model._read(random_obs((2,), seed=1))
    bev = model.bev_encoder(obs["bev"])
    tokens = model.tokenizer(obs, bev)[name]  # [2, Lm, F]
    f_ego = torch.randn(2, len(sets), model.cfg.d_model)
    lk = tokens.shape[1]
    with torch.no_grad():
        base = expert(f_ego, tokens)  # [2, L, d]
        g = torch.Generator().manual_seed(2)
        for j in range(lk):  # change key j (every feature) and see who notices
            changed = tokens.clone()
            changed[:, j] = changed[:, j] + 5.0 * torch.randn(changed[:, j].shape, generator=g)
            out = expert(f_ego, changed)
            for i, c_i in enumerate(sets):
                if j not in c_i:
                    assert torch.equal(out[:, i], base[:, i]), (name, i, j)
                else:  # and keys inside C_i do reach the query
                    assert not torch.equal(out[:, i], base[:, i]), (name, i, j)


def test_key_sets_attention_matches_masked_dense_and_skips_the_work():
    from torch.utils.flop_counter import FlopCounterMode
    torch.manual_seed(0)
    sets = ModelConfig().expert_key_sets("mapping")  # 16 queries, 72 keys
    q, k, v = torch.randn(3, 4, 16, 8), torch.randn(3, 4, 72, 8), torch.randn(3, 4, 72, 8)
    member = torch.zeros(16, 72, dtype=torch.bool)
    for i, c in enumerate(sets):
        member[i, list(c)] = True
    scores = (q @ k.transpose(-1, -2) / 8 ** 0.5).masked_fill(~member, float("-inf"))
    ref = scores.softmax(-1) @ v
    torch.testing.assert_close(sparse_attention(q, k, v, "block", key_sets=sets), ref, atol=1e-5, rtol=1e-5)
    with FlopCounterMode(display=False) as fc:
        sparse_attention(q, k, v, "block", key_sets=sets)
    dense_flops = 2 * 2 * 3 * 4 * 16 * 72 * 8
    assert fc.get_total_flops() <= 0.4 * dense_flops  # |C_i| <= 24 of 72 keys
    # per-token dispatch of the same pairs gives the same rows
    rows, pos = torch.tensor([0, 2, 1, 2]), torch.tensor([3, 9, 15, 0])
    pair = token_pair_attention(q[rows, :, pos], k, v, rows, pos, "block", key_sets=sets)
    torch.testing.assert_close(pair, ref[rows, :, pos], atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="key_sets"):
        sparse_attention(q, k, v, "block", key_sets=sets[:3])


def test_an_agents_history_reaches_only_its_own_query_in_the_tracking_expert():
    torch.manual_seed(1)
    model = build_model({}).eval()
    obs, _ = model._read(random_obs((2,), seed=3))
    bev = model.bev_encoder(obs["bev"])
    expert = model.mose.experts["tracking"]
    f_ego = torch.randn(2, 16, model.cfg.d_model)
    with torch.no_grad():
        base = expert(f_ego, model.tokenizer(obs, bev)["tracking"])
        changed = dict(obs)
        changed["agents"] = obs["agents"].clone()
        changed["agents"][:, 3, :-1] += 7.0  # agent 3's past (not its current state)
        out = expert(f_ego, model.tokenizer(changed, bev)["tracking"])
    others = [i for i in range(16) if i != 3]
    assert torch.equal(out[:, others], base[:, others]) and not torch.equal(out[:, 3], base[:, 3])


@pytest.mark.parametrize("routing", ["sample", "token"])
def test_permuting_agent_slots_permutes_predictions_and_keeps_the_plan(routing):
    torch.manual_seed(2)
    model = build_model({"routing": routing}).eval()
    obs = random_obs((5,), seed=4)
    perm = torch.tensor([5, 2, 7, 0, 1, 6, 3, 4])
    permuted = obs.clone()
    permuted["agents"] = obs["agents"][:, perm]
    with torch.no_grad():
        a, b = model(obs.clone()), model(permuted)
    torch.testing.assert_close(b["pred_agents"], a["pred_agents"][:, perm], atol=1e-4, rtol=1e-4)
    for key in ("logits", "waypoints", "state_value", "router_probs", "perc_bev"):
        torch.testing.assert_close(b[key], a[key], atol=1e-4, rtol=1e-4)
    assert torch.equal(b["expert_mask"], a["expert_mask"])
