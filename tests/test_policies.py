"""Actor / critic over Expert-ADS and DenseADS, checkpoints, and policy loading."""

from __future__ import annotations

import json
import pickle

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MaskedCategorical

from policies import (
    ACTOR_VALUE_KEY,
    DENSE_OUT_KEYS,
    EXPERT_OUT_KEYS,
    ROUTING_KEYS,
    load_policy,
    make_actor_critic,
    make_actor_critic_from_config,
    model_of,
    save_policy,
)
from expertad.contract import DEFAULT_OBS_SHAPES
from policies.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

TINY = {"d_model": 16, "heads": 2, "tau": 8, "planner_hidden": 32, "bev_hidden": 4}


def random_obs(batch, seed=0):
    g = torch.Generator().manual_seed(seed)
    td = TensorDict({}, batch_size=batch)
    for key, shape in DEFAULT_OBS_SHAPES.items():
        if key == "action_mask":
            mask = torch.rand(*batch, *shape, generator=g) > 0.4
            mask[..., 1] = True  # IDLE is always available
            td.set(key, mask)
        else:
            td.set(key, torch.randn(*batch, *shape, generator=g))
    return td


@pytest.fixture(scope="module")
def expert():
    torch.manual_seed(0)
    return make_actor_critic_from_config(TINY, DEFAULT_OBS_SHAPES)


@pytest.mark.parametrize("batch", [[], [3], [2, 3]])
@pytest.mark.parametrize("kind", ["expert", "dense"])
def test_actor_writes_action_log_prob_value_and_routing(kind, batch):
    actor, critic = make_actor_critic_from_config({**TINY, "kind": kind}, DEFAULT_OBS_SHAPES)
    actor.eval()
    td = random_obs(batch)
    out = actor(td.clone())
    assert out["action"].shape == torch.Size(batch) and out["action"].dtype == torch.int64
    assert out["action_log_prob"].shape == torch.Size(batch)
    assert out["logits"].shape == torch.Size([*batch, 5])
    assert out["waypoints"].shape == torch.Size([*batch, 3, 2])
    # the value of the same pass, under the actor's key: `state_value` is the critic's (stock GAE)
    assert "state_value" not in out.keys() and "state_value" not in actor.out_keys
    assert out[ACTOR_VALUE_KEY].shape == torch.Size([*batch, 1])
    assert actor[0](td.clone())["state_value"].shape == torch.Size([*batch, 1])  # actor[0]: the model outputs
    for key in ROUTING_KEYS:
        assert (key in out.keys()) == (kind == "expert")
    if kind == "expert":
        assert out["expert_mask"].shape == torch.Size([*batch, 8])
        assert out["routing_entropy"].shape == torch.Size(batch)
    # deterministic interaction = mode of the masked categorical, and the log-prob is its log-prob
    dist = MaskedCategorical(logits=out["logits"], mask=td["action_mask"])
    assert torch.equal(out["action"], dist.mode)
    torch.testing.assert_close(out["action_log_prob"], dist.log_prob(out["action"]))
    # the critic shares the model and gives the actor's value
    assert model_of(critic) is model_of(actor)
    torch.testing.assert_close(critic(td.clone())["state_value"], out[ACTOR_VALUE_KEY])


def test_sampling_respects_the_action_mask(expert):
    actor, _ = expert
    actor.eval()
    td = random_obs([256], seed=1)
    td["action_mask"][:] = torch.tensor([False, True, False, True, True])
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        actions = torch.cat([actor(td.clone())["action"] for _ in range(4)])
    assert set(actions.unique().tolist()) <= {1, 3, 4}
    assert len(actions.unique()) > 1  # really sampling, not the mode
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        a1, a2 = actor(td.clone())["action"], actor(td.clone())["action"]
    assert torch.equal(a1, a2)


def test_picklable_and_checkpoint_round_trip(tmp_path, expert):
    actor, _ = expert
    actor.eval()
    td = random_obs([16], seed=2)
    clone = pickle.loads(pickle.dumps(actor))
    torch.testing.assert_close(clone(td.clone())["logits"], actor(td.clone())["logits"])
    path = save_policy(tmp_path / "p.pt", actor, kind="bc", counters={"epoch": 3}, config={"seed": 0})
    # weights_only=True reads it with plain torch
    raw = torch.load(path, weights_only=True)
    assert isinstance(raw["meta"], str) and "model" in raw["tensors"]
    actor2, critic2, meta = load_policy(path)
    assert meta["model_kind"] == "expert" and meta["counters"]["epoch"] == 3
    out1, out2 = actor(td.clone()), actor2(td.clone())
    assert torch.equal(out1["action"], out2["action"])
    torch.testing.assert_close(out1["logits"], out2["logits"])
    with pytest.raises(CheckpointError, match="model_kind='expert', expected 'dense'"):
        load_policy(path, model_kind="dense")


def _has_part(actor, part: str) -> bool:
    return any(name.startswith("mose.experts.") and f".{part}." in name
               for name, _ in model_of(actor).named_parameters())


@pytest.mark.parametrize("written_with, missing", [
    ({"expert_token_mlp": True, "expert_ffn": True}, ("expert_token_mlp", "expert_ffn")),  # before 2026-12-20
    ({"expert_token_mlp": False, "expert_ffn": True}, ("expert_ffn",)),  # 2026-12-20
])
def test_a_checkpoint_from_before_a_model_field_loads_as_the_model_it_holds(tmp_path, written_with, missing):
    """Files written before `expert_token_mlp` / `expert_ffn` existed hold the expert with a token MLP /
    a query FFN; their model_cfg lacks the key, and loading fills in True (so the weights fit); a new
    file keeps what it says."""
    torch.manual_seed(0)
    old_actor, _ = make_actor_critic_from_config({**TINY, **written_with}, DEFAULT_OBS_SHAPES)
    assert _has_part(old_actor, "token_mlp") is written_with["expert_token_mlp"] and _has_part(old_actor, "ffn")
    path = save_policy(tmp_path / "old.pt", old_actor, kind="bc", counters={}, config={})
    raw = torch.load(path, weights_only=True)
    meta = json.loads(raw["meta"])
    for key in missing:  # as written by the code before the field
        del meta["model_cfg"][key]
    raw["meta"] = json.dumps(meta)
    torch.save(raw, path)
    actor, _, loaded = load_policy(path)
    assert {k: loaded["model_cfg"][k] for k in written_with} == written_with
    td = random_obs([4], seed=3)
    old_actor.eval()
    torch.testing.assert_close(actor(td.clone())["logits"], old_actor(td.clone())["logits"])
    # a new file keeps what it says: here without both parts (the paper's eq. interaction to the letter)
    new_actor, _ = make_actor_critic_from_config({**TINY, "expert_ffn": False}, DEFAULT_OBS_SHAPES)
    assert not _has_part(new_actor, "token_mlp") and not _has_part(new_actor, "ffn")
    new_path = save_policy(tmp_path / "new.pt", new_actor, kind="bc", counters={}, config={})
    stored = load_policy(new_path)[2]["model_cfg"]
    assert stored["expert_token_mlp"] is False and stored["expert_ffn"] is False


def test_checkpoint_errors(tmp_path):
    meta = {"kind": "bc", "model_kind": "expert", "model_cfg": {}, "obs_spec": {}, "counters": {}, "config": {}}
    good = save_checkpoint(tmp_path / "c.pt", {"w": torch.ones(3)}, meta)
    assert [p.name for p in tmp_path.iterdir()] == ["c.pt"]  # no temporary file left behind
    with pytest.raises(CheckpointError, match="missing.pt: checkpoint file not found"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "trunc.pt").write_bytes(good.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="trunc.pt: truncated or not a checkpoint"):
        load_checkpoint(tmp_path / "trunc.pt")
    torch.save({"format": "expertad-checkpoint", "schema_version": 99, "tensors": {}, "meta": "{}"}, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="schema_version=99"):
        load_checkpoint(tmp_path / "v.pt")
    # a file of the previous schema (before the prediction / perception heads) names both versions
    torch.save({"format": "expertad-checkpoint", "schema_version": 2, "tensors": {}, "meta": "{}"}, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="schema_version=2, this code reads schema_version=3"):
        load_checkpoint(tmp_path / "v.pt")
    torch.save({"weights": torch.ones(2)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not an expertad checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save({"module": torch.nn.Linear(2, 2)}, tmp_path / "pickled.pt")
    with pytest.raises(CheckpointError, match="not loadable with weights_only=True"):
        load_checkpoint(tmp_path / "pickled.pt")
    with pytest.raises(CheckpointError, match="lacks"):
        save_checkpoint(tmp_path / "bad.pt", {}, {"kind": "bc"})
    for err in (CheckpointError("x"),):
        assert isinstance(err, ValueError)


def test_rng_state_round_trip(tmp_path):
    import random

    import numpy as np

    from policies.checkpoint import get_rng_state, set_rng_state

    meta = {"kind": "bc", "model_kind": "dense", "model_cfg": {}, "obs_spec": {}, "counters": {}, "config": {}}
    save_checkpoint(tmp_path / "r.pt", {"rng": get_rng_state()}, meta)
    expected = (torch.rand(4), np.random.rand(4), [random.random() for _ in range(4)])
    tensors, _ = load_checkpoint(tmp_path / "r.pt")
    set_rng_state(tensors["rng"])
    assert torch.equal(torch.rand(4), expected[0])
    assert np.array_equal(np.random.rand(4), expected[1])
    assert [random.random() for _ in range(4)] == expected[2]


# ------------------------------------------------------------------ with the real environment


@pytest.fixture(scope="module")
def highway_env():
    from envs import make_env

    env = make_env("highway", seed=3)
    yield env
    env.close()


def test_make_actor_critic_from_env_rollout(highway_env, tmp_path):
    actor, critic = make_actor_critic(highway_env, TINY)
    actor.eval()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        roll = highway_env.rollout(3, actor)
    assert set(EXPERT_OUT_KEYS) - {"state_value"} | {ACTOR_VALUE_KEY} <= set(roll.keys())
    assert "state_value" not in roll.keys()
    assert roll["action_mask"].gather(-1, roll["action"][:, None]).all()
    path = save_policy(tmp_path / "p.pt", actor, kind="ppo")
    actor2, _, _ = load_policy(path, highway_env)
    td = roll[:2].exclude(*EXPERT_OUT_KEYS, ACTOR_VALUE_KEY, "action", "action_log_prob", "next")
    assert torch.equal(actor2(td.clone())["action"], actor(td.clone())["action"])


def test_load_policy_rejects_env_with_other_obs_shapes(tmp_path, expert):
    from envs import make_env

    actor, _ = expert
    path = save_policy(tmp_path / "p.pt", actor, kind="bc")
    env = make_env("highway", seed=0, obs_config={"agents_count": 4})
    try:
        with pytest.raises(CheckpointError, match=r"does not fit this env.*agents: \(4, 4, 7\) vs expected \(8, 4, 7\)"):
            load_policy(path, env)
    finally:
        env.close()


def test_dense_from_env_has_no_routing_keys(highway_env):
    actor, _ = make_actor_critic(highway_env, {**TINY, "kind": "dense"})
    with torch.no_grad():
        out = actor(highway_env.reset())
    assert set(DENSE_OUT_KEYS) - {"state_value"} | {ACTOR_VALUE_KEY} <= set(out.keys()) and not set(ROUTING_KEYS) & set(out.keys())


# The actor in a 2-worker MultiSyncCollector (one worker on highway, one on merge; its outputs in the
# batch, actions within the mask): tests/test_torchrl_interop.py::test_stock_recipe_with_multisync_collector,
# which trains on that very batch (one collector start-up, ~10 s of worker imports, for both checks).


def test_ctrl_c_during_a_checkpoint_write_lands_after_the_file_is_in_place(tmp_path, monkeypatch):
    """A Ctrl-C inside torch.save would come out of torch's zip writer as a RuntimeError, unseen by the
    trainers' Ctrl-C handling; atomic_torch_save holds it until the new file is whole and in place,
    then raises it as a KeyboardInterrupt. The SIGINT handler is restored afterwards."""
    import signal

    import policies.checkpoint as checkpoint

    path = tmp_path / "last.pt"
    checkpoint.atomic_torch_save({"step": torch.tensor(1)}, path)
    real_save = torch.save

    def save_interrupted(obj, f):
        signal.raise_signal(signal.SIGINT)  # the user presses Ctrl-C mid-write
        real_save(obj, f)

    monkeypatch.setattr(checkpoint.torch, "save", save_interrupted)
    # Python's own Ctrl-C handler, whatever this process inherited: a shell's background job starts
    # with SIGINT ignored, and then a deferred Ctrl-C is (rightly) ignored too
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            checkpoint.atomic_torch_save({"step": torch.tensor(2)}, path)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    finally:
        signal.signal(signal.SIGINT, inherited)
    monkeypatch.setattr(checkpoint.torch, "save", real_save)
    assert int(torch.load(path, weights_only=True)["step"]) == 2
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]  # no temporary file left
