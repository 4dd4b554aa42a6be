"""Config keys that were renamed when BC and PPO moved to one schema: an old key names its new one.

Checked on the command line before Hydra composes (so `train.grad_clip=1` says "renamed to
optim.max_grad_norm" instead of Hydra's "not in struct") and on configs loaded from elsewhere.
"""

from __future__ import annotations

from typing import Iterable, Mapping

__all__ = ["RENAMED_KEYS", "renamed_key_problems"]

# trainer -> {old dotted key: new dotted key}
RENAMED_KEYS: dict[str, dict[str, str]] = {
    "bc": {
        "train.grad_clip": "optim.max_grad_norm",
        "train.resume": "resume",
        "train.progress": "logger.progress_bar",
        "train.num_threads": "num_threads",
        "loss.action": "loss.action_coeff",
        "loss.waypoint": "loss.waypoint_coeff",
        "loss.switch": "loss.switch_coeff",
        "loss.value": "loss.value_coeff",
    },
    "ppo": {
        "collector.async": "collector.asynchronous",
    },
    "experiments": {},
}


def _override_key(token: str) -> str | None:
    """The dotted key of a Hydra override token (`a.b=1`, `+a.b=1`, `++a.b=1`, `~a.b`), else None."""
    token = token.lstrip("+~")
    if "=" in token:
        token = token.split("=", 1)[0]
    return token or None


def renamed_key_problems(trainer: str, overrides: Iterable[str] = (), config: Mapping | None = None) -> list[str]:
    """One message per old key found among command-line `overrides` or in a (nested) `config`."""
    renamed = RENAMED_KEYS[trainer]
    found: list[str] = []
    for token in overrides:
        key = _override_key(token)
        if key in renamed:
            found.append(key)
    if config is not None:
        for old in renamed:
            node = config
            for part in old.split("."):
                node = node.get(part) if isinstance(node, Mapping) else None
                if node is None:
                    break
            else:
                if old not in found:
                    found.append(old)
    return [f"{old} was renamed to {renamed[old]}" for old in found]
