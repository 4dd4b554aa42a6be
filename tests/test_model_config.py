"""ModelConfig validation and (de)serialisation."""

import json

import pytest

from expertad import ModelConfig, build_model


@pytest.mark.parametrize("changes,field,expected", [
    ({"top_k": 9}, "top_k", "<= num_experts=8"),
    ({"tau": 65}, "tau", "<= d_model=64"),
    ({"d_model": 0}, "d_model", "positive"),
    ({"heads": -1}, "heads", "positive"),
    ({"top_k": 0}, "top_k", "positive"),
    ({"block_size": 0}, "block_size", "positive"),
    ({"window": -1}, "window", ">= 0"),
    ({"pa_epsilon": 0.0}, "pa_epsilon", "positive"),
    ({"d_model": 66}, "d_model", "multiple of heads"),
    ({"num_experts": 4}, "num_experts", "8"),
    ({"kind": "sparse"}, "kind", "'expert' or 'dense'"),
    ({"use_pa": "yes"}, "use_pa", "bool"),
    ({"bev_height": 30}, "bev_height", "multiple of 4"),
    ({"agent_features": 5}, "agent_features", ">= 7"),
    ({"pa_regularizer": "tsallis"}, "pa_regularizer", "'shannon' or 'binary'"),
    ({"routing": "batch"}, "routing", "'sample' or 'token'"),
])
def test_invalid_values_name_field_value_and_expectation(changes, field, expected):
    with pytest.raises(ValueError) as info:
        ModelConfig(**changes)
    msg = str(info.value)
    assert f"ModelConfig.{field}=" in msg and repr(changes[field]) in msg and expected in msg


def test_unknown_field_rejected():
    with pytest.raises(ValueError, match="unknown field.*topk"):
        ModelConfig.from_dict({"topk": 3})


def test_round_trip_json_and_build():
    cfg = ModelConfig(kind="dense", tau=16, top_k=2, use_router=False)
    text = json.dumps(cfg.to_dict())
    again = ModelConfig.from_dict(json.loads(text))
    assert again == cfg
    assert ModelConfig.from_json(cfg.to_json()) == cfg
    # JSON/YAML number coercion: 1 for a float field, 4.0 for an int field
    assert ModelConfig.from_dict({"pa_epsilon": 1, "top_k": 4.0}).top_k == 4
    assert type(build_model(cfg)).__name__ == "DenseADS"
    assert type(build_model(cfg.to_dict(), kind="expert")).__name__ == "ExpertADS"
    assert cfg.replace(top_k=3).top_k == 3


def test_expert_patterns():
    cfg = ModelConfig()
    assert [cfg.expert_pattern(n) for n in ("tracking", "velocity", "command")] == ["block", "sliding", "topk"]
    assert ModelConfig(sparse_attention=False).expert_pattern("tracking") == "dense"


def test_defaults_are_the_papers_operators():
    cfg = ModelConfig()
    assert cfg.pa_regularizer == "shannon" and cfg.routing in ("sample", "token")


def test_expert_key_sets_mean_what_the_tokens_stand_for():
    cfg = ModelConfig()  # K=8 agents, T=4, M=6 lanes, P=12 points, 2 ego tokens
    t, p = cfg.history, cfg.lane_points
    track = cfg.expert_key_sets("tracking")
    assert len(track) == 16 and track[3] == tuple(range(3 * t, 4 * t))  # agent 3 -> its own track
    assert track[8] == tuple(a * t + t - 1 for a in range(8))  # lane query -> agents' current states
    lanes = cfg.expert_key_sets("mapping")
    assert lanes[8 + 2] == tuple(range(2 * p, 3 * p))  # lane query 2 -> its own polyline
    vel = ModelConfig(window=1).expert_key_sets("velocity")
    assert vel[5] == (t + 5 * t + 2, t + 5 * t + 3)  # agent 5 -> last 2 steps of its own track
    assert vel[14] == (0, 1, 2) and vel[15] == (2, 3)  # ego tokens slide over the ego history
    assert cfg.expert_key_sets("command") is None  # global top-k: chosen at run time
