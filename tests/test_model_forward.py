"""Expert-ADS / DenseADS forward: the docs/CONTRACTS.md output keys, ablation switches, batch
shapes, training step and a checkpoint round trip; plus a smoke run of the latency bench."""

import io
import json

import pytest
import torch

from _model_obs import one_thread, random_obs
from expertad import ROUTING_KEYS, DenseADS, ExpertADS, ModelConfig, build_model

_single_thread = pytest.fixture(autouse=True, scope="module")(one_thread)


def check_contract(out, batch, expert: bool):
    b = tuple(batch)
    assert out["logits"].shape == b + (5,)
    assert out["waypoints"].shape == b + (3, 2)
    assert out["state_value"].shape == b + (1,)
    assert out["pred_agents"].shape == b + (8, 3, 2)
    assert out["perc_bev"].shape == b + (2, 8, 8)
    if expert:
        for key in ("router_logits", "router_probs", "expert_mask", "expert_weights"):
            assert out[key].shape == b + (8,), key
        assert out["routing_entropy"].shape == b
        torch.testing.assert_close(out["router_probs"].sum(-1), torch.ones(b))
        assert ((out["expert_weights"] > 0) <= (out["expert_mask"] > 0)).all()
    else:
        for key in ROUTING_KEYS:
            assert key not in out.keys(), key


@pytest.mark.parametrize("kind", ["expert", "dense"])
def test_forward_writes_contract_keys(kind):
    torch.manual_seed(0)
    model = build_model({"kind": kind}).eval()
    assert isinstance(model, ExpertADS if kind == "expert" else DenseADS)
    obs = random_obs((5,))
    with torch.no_grad():
        out = model(obs)
    check_contract(out, (5,), kind == "expert")
    # unavailable actions are masked to a large negative number, available ones are finite
    mask = obs["action_mask"]
    assert (out["logits"][~mask] <= -1e8).all() and out["logits"][mask].abs().lt(1e4).all()
    if kind == "expert":
        assert out["expert_mask"].sum(-1).eq(model.cfg.top_k).all()


@pytest.mark.parametrize("batch", [(), (2, 3)])
def test_any_leading_batch_shape(batch):
    model = build_model({}).eval()
    obs = random_obs(batch, seed=1)
    with torch.no_grad():
        out = model(obs)
        check_contract(out, batch, True)
        flat = model(random_obs((6,), seed=1)) if batch == (2, 3) else None
    if flat is not None:
        torch.testing.assert_close(out["logits"].reshape(6, 5), flat["logits"], atol=1e-5, rtol=1e-4)


ABLATIONS = [{"use_pa": False}, {"pa_mlp": False}, {"pa_residual": False}, {"tau": 64}, {"tau": 8},
             {"use_router": False}, {"sparse_attention": False}, {"top_k": 1}, {"top_k": 8},
             {"noisy_gating": False}, {"planner_ego_status": False}, {"pa_regularizer": "binary"},
             {"routing": "token"}, {"routing": "token", "top_k": 1}]


@pytest.mark.parametrize("overrides", ABLATIONS, ids=[json.dumps(a) for a in ABLATIONS])
def test_ablation_switches_build_and_train(overrides):
    torch.manual_seed(0)
    model = build_model(overrides).train()
    out = model(random_obs((4,), seed=2))
    check_contract(out, (4,), True)
    if overrides.get("use_router") is False:
        assert out["expert_mask"].eq(1).all()
        torch.testing.assert_close(out["expert_weights"], torch.full((4, 8), 1 / 8))
    if overrides.get("use_pa") is False:
        assert model.adapter is None
    loss = torch.nn.functional.cross_entropy(out["logits"], torch.ones(4, dtype=torch.long)) \
        + out["waypoints"].square().mean() + out["state_value"].square().mean()
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(torch.isfinite(g).all() for g in grads if g is not None)
    assert model.bev_encoder.patch.weight.grad.abs().sum() > 0


def test_perception_adapter_selection_mass():
    model = build_model({"tau": 16})
    with torch.no_grad():
        obs, _ = model._read(random_obs((3,)))
        lam = model.adapter.selection(model.bev_encoder(obs["bev"]))
    assert lam.shape == (3, 2, 64)
    assert (lam.sum(-1) - 16).abs().max() < 1e-2 and (lam >= 0).all() and (lam <= 1).all()


def test_bad_observation_shapes_are_reported():
    model = build_model({})
    obs = random_obs((2,))
    obs["agents"] = torch.zeros(2, 9, 4, 7)
    with pytest.raises(ValueError, match="'agents'"):
        model(obs)
    del obs["agents"]
    with pytest.raises(KeyError, match="agents"):
        model(obs)


def test_checkpoint_round_trip_with_weights_only():
    torch.manual_seed(0)
    model = build_model({"kind": "expert", "top_k": 2, "tau": 24}).eval()
    buf = io.BytesIO()
    torch.save({"model": model.state_dict(), "model_cfg": model.cfg.to_json()}, buf)
    buf.seek(0)
    blob = torch.load(buf, weights_only=True)
    again = build_model(ModelConfig.from_json(blob["model_cfg"])).eval()
    again.load_state_dict(blob["model"])
    obs = random_obs((3,), seed=5)
    with torch.no_grad():
        torch.testing.assert_close(model(obs.clone())["logits"], again(obs.clone())["logits"])


def test_latency_bench_smoke(tmp_path, capsys):
    from trainers.bench import latency

    out = tmp_path / "lat.json"
    assert latency.main(["--quick", "--threads", "1", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    for name in ("expert", "expert_all_dense", "dense"):
        v = report["variants"][name]
        assert {"latency_ms_b1", "latency_ms_b64", "gflops", "params"} <= set(v)
        assert v["params"] > 0 and v["gflops"] > 0
    # FLOPs are deterministic: the sparse top-4 model does much less work than all-8 dense
    assert report["ratios_expert_vs_all_dense"]["gflops"] < 0.7
    assert "expert_all_dense" in capsys.readouterr().out


def test_popart_value_head_preserves_outputs_and_tracks_target_statistics():
    """ValueHead.update_target_stats (PopArt): outputs unchanged by a statistics update; mu / sigma
    follow the targets (first update exact, then a step of beta); the raw MLP sees unit-scale targets."""
    import torch

    from expertad.config import ModelConfig
    from expertad.heads import ValueHead

    torch.manual_seed(0)
    head = ValueHead(ModelConfig(), 12)
    x = torch.randn(32, 12)
    before = head(x)
    targets = 20.0 + 5.0 * torch.randn(256)
    head.update_target_stats(targets, beta=0.1)
    torch.testing.assert_close(head(x), before, rtol=0, atol=1e-4)
    assert abs(float(head.target_mean) - float(targets.mean())) < 1e-4
    assert abs(float(head.target_std()) - float(targets.std(unbiased=False))) < 1e-3
    second = torch.full((64,), 40.0)  # second update: step max(1/2, beta) = 0.5
    head.update_target_stats(second, beta=0.1)
    assert abs(float(head.target_mean) - 0.5 * (float(targets.mean()) + 40.0)) < 1e-4
    torch.testing.assert_close(head(x), before, rtol=0, atol=1e-3)
    with pytest.raises(ValueError, match="beta=0"):
        head.update_target_stats(targets, beta=0.0)


def test_training_forward_after_a_first_forward_in_inference_mode():
    """The sparse-attention plans are cached: one first built under inference_mode (a benchmark)
    must still serve a training forward + backward in the same process."""
    import torch

    from expertad import attention
    from expertad.config import ModelConfig
    from expertad.model import ExpertADS
    from tests._model_obs import random_obs

    for name in dir(attention):
        fn = getattr(attention, name)
        if hasattr(fn, "cache_clear"):
            fn.cache_clear()
    cfg = ModelConfig(d_model=16, heads=2, tau=8, planner_hidden=32, bev_hidden=4)
    model = ExpertADS(cfg)
    obs = random_obs((3,))
    with torch.inference_mode():
        model(obs.clone())
    model(obs.clone())["logits"].sum().backward()
