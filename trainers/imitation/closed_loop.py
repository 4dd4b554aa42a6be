"""The closed-loop check of a BC run with DAgger: the policy as it stands after the BC epochs and
after each DAgger round, driven on held-out seeds of every DAgger scenario.

Open-loop validation (trainers/imitation/validation.py) cannot see what DAgger is for: the states
the learner's own mistakes lead to. So after the BC epochs (check 0) and after the epochs of each
round r (check r + 1) the model is saved as `checkpoints/dagger_check_{k}.pt` and evaluated with
`trainers.evaluation.runner.evaluate_policies` (deterministic actions, the metrics of
docs/evaluation.md) on `dagger.eval_episodes` episodes per scenario from seed `dagger.eval_seed`
(a range of its own: neither the DAgger roll-out seeds nor the usual test seeds 1000..). Each check
is one line of `dagger/closed_loop.jsonl` and `dagger/eval_*` scalars of the logger (step = k).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from trainers.evaluation.runner import PolicySpec, evaluate_policies

__all__ = ["CHECK_METRICS", "check_epochs", "closed_loop_check", "append_check", "read_checks"]

CHECK_METRICS = ("driving_score", "collision_rate", "success_rate", "route_completion", "mean_return", "mean_speed")


def check_epochs(bc_epochs: int, rounds: int, round_epochs: int) -> list[int]:
    """Epoch counts at which check k is due: after the BC epochs, then after each round's epochs.
    No check 0 without BC epochs (nothing trained yet)."""
    epochs = [bc_epochs + r * round_epochs for r in range(rounds + 1)]
    return epochs if bc_epochs > 0 else epochs[1:]


def closed_loop_check(checkpoint: Path, scenarios: list[str], episodes: int, seed: int,
                      workers: int = 1) -> dict[str, Any]:
    """Overall and per-scenario metrics of one saved policy (see the module docstring)."""
    t0 = time.perf_counter()
    results = evaluate_policies([PolicySpec("check", "checkpoint", str(checkpoint))], scenarios, episodes, seed,
                                {}, deterministic=True, workers=workers, progress=False)
    res = results["policies"]["check"]
    out: dict[str, Any] = {k: float(res["overall"][k]) for k in CHECK_METRICS}
    out["scenarios"] = {name: {k: float(v[k]) for k in ("driving_score", "collision_rate", "success_rate")}
                        for name, v in res["scenarios"].items()}
    out["episodes"] = episodes * len(scenarios)
    out["wall_s"] = time.perf_counter() - t0
    return out


def append_check(path: Path, record: dict[str, Any]) -> None:
    """One JSON line per check, appended and flushed to disk (an interrupted run keeps earlier lines)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(record, sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())


def read_checks(path: Path) -> list[dict[str, Any]]:
    """The checks written so far (complete lines only)."""
    if not path.exists():
        return []
    lines = path.read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines if line.strip()]
