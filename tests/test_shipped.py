"""The shipped policies (checkpoints/, model card checkpoints/README.md) load and drive on a fresh clone."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from envs import make_env
from policies import load_policy
from policies.checkpoint import SCHEMA_VERSION, load_checkpoint

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"


@pytest.mark.parametrize("name, kind", [("expert-ads.pt", "expert"), ("dense-ads.pt", "dense")])
def test_shipped_checkpoint_loads_and_drives(name, kind):
    """If this fails after a model or schema change, the shipped files must be retrained with the
    commands of checkpoints/README.md (they are not converted silently)."""
    path = CHECKPOINTS / name
    _tensors, meta = load_checkpoint(path, model_kind=kind)
    assert meta["schema_version"] == SCHEMA_VERSION and meta["kind"] == "ppo"
    assert path.stat().st_size < 8_000_000  # "a few MB"
    env = make_env("merge", seed=1000)
    try:
        actor, _critic, _ = load_policy(path, env, model_kind=kind)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            roll = env.rollout(3, policy=actor, break_when_any_done=True)
    finally:
        env.close()
    actions = roll["action"].reshape(-1)
    assert actions.numel() == roll.batch_size[0] >= 1 and bool(((actions >= 0) & (actions < 5)).all())
    assert "README.md" in {p.name for p in CHECKPOINTS.iterdir()}
