"""Per-batch PPO diagnostics from a collected batch (episode returns, lengths, collisions)."""

from __future__ import annotations

import torch

__all__ = ["episode_stats", "rollout_explained_variance"]


def rollout_explained_variance(values: torch.Tensor, targets: torch.Tensor) -> float:
    """1 - Var[target - V] / Var[target] over a whole collected batch, with the values the critic
    gave *before* this batch's update (Stable-Baselines3's `explained_variance` of its rollout
    buffer). ClipPPOLoss's `explained_variance` is per minibatch during the epochs, after the
    critic has already fitted part of the batch, so it reads higher."""
    values, targets = values.detach().reshape(-1).double(), targets.detach().reshape(-1).double()
    var = targets.var(unbiased=False)
    if not var > 0:
        return float("nan")
    return float(1.0 - (targets - values).var(unbiased=False) / var)


def episode_stats(data) -> dict[str, float]:
    """Episodes that ended in this batch: return (shaped and env), length, collision rate; and the
    per-step env reward / collision penalty sums of the batch."""
    nxt = data.get("next")
    done = nxt.get("done").reshape(-1)
    out: dict[str, float] = {
        "train/env_reward_per_step": float(nxt.get("env_reward").float().mean()),
        "train/collision_penalty_per_step": float(nxt.get("collision_penalty").float().mean()),
        "train/reward_per_step": float(nxt.get("reward").float().mean()),
    }
    crashed_step = nxt.get("collision_penalty").reshape(-1) < 0
    out["train/crashes"] = float(crashed_step.sum())
    n = int(done.sum())
    out["train/episodes"] = float(n)
    if n:
        out["train/episode_reward"] = float(nxt.get("episode_reward").reshape(-1)[done].mean())
        if "step_count" in nxt.keys():
            out["train/episode_length"] = float(nxt.get("step_count").reshape(-1)[done].float().mean())
        out["train/collision_rate"] = float(nxt.get("crashed").reshape(-1)[done].float().mean())
        # The penalty is paid once, on the crash step, which ends the episode: the unshaped episode
        # return is the shaped one minus the final step's penalty.
        out["train/episode_env_reward"] = out["train/episode_reward"] - float(
            nxt.get("collision_penalty").reshape(-1)[done].mean())
    return out
