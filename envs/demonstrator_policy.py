"""The demonstrator as a TorchRL policy.

`make_env(..., expert_labels=True)` writes the demonstrator's choice at every state into
`expert_action`; `DemonstratorPolicy` copies it into `action`, so the demonstrator runs in any
TorchRL collector or `env.rollout(...)` exactly like a learnt policy (and, since the label is
written for every visited state, the same env labels learner-visited states for DAgger).
"""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase


class DemonstratorPolicy(TensorDictModuleBase):
    """Reads `expert_action` (int64 [*B]) and writes `action` (the categorical index)."""

    in_keys = ["expert_action"]
    out_keys = ["action"]

    def __init__(self, in_key: str = "expert_action", out_key: str = "action") -> None:
        super().__init__()
        self.in_keys = [in_key]
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        key = self.in_keys[0]
        if key not in tensordict.keys():
            raise KeyError(
                f"{key!r} is not in the tensordict: build the env with make_env(..., expert_labels=True)"
            )
        action = tensordict.get(key)
        if action.shape != tensordict.batch_size:
            raise ValueError(
                f"{key!r} has shape {list(action.shape)}, expected the batch shape {list(tensordict.batch_size)} "
                "(one int64 scalar per state, docs/CONTRACTS.md)"
            )
        tensordict.set(self.out_keys[0], action.clone())
        return tensordict
