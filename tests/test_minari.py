"""Minari import / export of a logged dataset: round trip on a small synthetic dataset."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

pytest.importorskip("minari")
pytest.importorskip("h5py")

from envs.dataset import export_minari, import_minari, load_dataset, write_dataset  # noqa: E402


def episode(T: int, seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)

    def state(n):
        return {
            "bev": torch.rand(n, 2, 2, 4, 4, generator=g), "agents": torch.randn(n, 3, 2, 7, generator=g),
            "map": torch.randn(n, 2, 4, 5, generator=g), "ego": torch.randn(n, 6, generator=g),
            "nav": {"command": torch.rand(n, 3, generator=g), "ref_points": torch.randn(n, 5, 3, generator=g)},
            "action_mask": torch.rand(n, 5, generator=g) > 0.3, "crashed": torch.zeros(n, 1, dtype=torch.bool),
            "speed": torch.rand(n, 1, generator=g) * 30, "ego_world": torch.randn(n, 3, generator=g),
            "agents_world": torch.randn(n, 3, 3, generator=g), "agent_ids": torch.randint(0, 9, (n, 3), generator=g),
        }

    s = TensorDict(state(T + 1), batch_size=[T + 1])
    td = s[:-1].clone()
    nxt = s[1:].clone()
    done = torch.zeros(T, 1, dtype=torch.bool)
    done[-1] = True
    nxt.update({"reward": torch.randn(T, 1, generator=g), "env_reward": torch.randn(T, 1, generator=g),
                "done": done, "terminated": done.clone(), "truncated": torch.zeros(T, 1, dtype=torch.bool)})
    td.set("action", torch.randint(0, 5, (T,), generator=g))
    td.set("expert_action", torch.randint(0, 5, (T,), generator=g))
    td.set("next", nxt)
    return td


def test_round_trip_through_minari(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    write_dataset(tmp_path / "ours", [episode(5, 0), episode(3, 1)], {"demonstrator": "test"})
    mds = export_minari(tmp_path / "ours", "expertad/test-v0")
    assert mds.total_episodes == 2 and mds.total_steps == 8
    import_minari("expertad/test-v0", tmp_path / "back")
    a = load_dataset(tmp_path / "ours", val_fraction=0.0).train
    b = load_dataset(tmp_path / "back", val_fraction=0.0).train
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert torch.equal(a.get(key), b.get(key).to(a.get(key).dtype)), key
