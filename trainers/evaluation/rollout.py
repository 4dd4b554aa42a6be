"""One closed-loop episode of a policy (a checkpoint or the demonstrator) in a `make_env` scenario.

`run_episode(EpisodeTask(...))` resets the scenario with the task's seed, lets the policy decide
once per second until the env ends the episode, and returns the `EpisodeRecord` the metrics are
computed from (every fact read from the env: `crashed`, `on_road`, `arrived`, `route_progress`,
`speed`). With `on_frame` it also renders every decision headless (the video).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from envs import make_env
from envs.demonstrator import make_demonstrator
from envs.observation import ObservationConfig
from envs.scenarios import get_scenario
from envs.simulator import ego_frame_to_world, enable_headless_rendering, lead_gap, unwrapped_env
from expertad.errors import InputError
from policies import load_policy
from policies.checkpoint import CheckpointError, load_checkpoint
from trainers.evaluation.metrics import EpisodeRecord, offroad_events, time_to_collision

__all__ = ["PolicySpec", "EpisodeTask", "Frame", "make_eval_env", "checkpoint_obs_config", "load_checkpoint_policy",
           "run_episode"]


@dataclass(frozen=True)
class PolicySpec:
    """What a worker needs to rebuild a policy (picklable)."""

    label: str
    kind: str  # "demonstrator" | "checkpoint"
    path: str | None = None
    demonstrator: str = "teacher"  # the demonstrator's kind, one of envs.demonstrator.DEMONSTRATOR_KINDS


@dataclass(frozen=True)
class EpisodeTask:
    policy: PolicySpec
    scenario: str
    seed: int
    overrides: tuple[tuple[str, Any], ...] = ()
    deterministic: bool = True


@dataclass
class Frame:
    """One decision's view for the video: the rendered image plus what the policy decided."""

    image: Any
    action: int | None = None
    expert_weights: list[float] = field(default_factory=list)
    waypoints_world: list[tuple[float, float]] = field(default_factory=list)
    t: float = 0.0


def make_eval_env(scenario: str, seed: int, overrides: dict[str, Any], render: bool = False,
                  obs_config: ObservationConfig | None = None):
    env = make_env(scenario, seed=seed, overrides=dict(overrides) or None, obs_config=obs_config)
    if render:
        enable_headless_rendering(unwrapped_env(env))
    return env


# Per-process caches: a worker rebuilds each policy once, not once per episode. Keyed on the
# file's identity too, so a checkpoint overwritten in place (last.pt during training) is reloaded.
_POLICY_CACHE: dict[tuple[str, int, int], Any] = {}


def _cache_key(path: str) -> tuple[str, int, int]:
    stat = os.stat(path)
    return (os.path.abspath(path), stat.st_mtime_ns, stat.st_size)


_OBS_CONFIG_CACHE: dict[tuple[str, int, int], ObservationConfig] = {}


def checkpoint_obs_config(path: str) -> ObservationConfig:
    """The observation a checkpoint's model reads (its `obs_spec`: sizes, the agents' turn intent), so
    that its episodes run in envs that build it; cached per process."""
    key = _cache_key(path)
    if key not in _OBS_CONFIG_CACHE:
        _tensors, meta = load_checkpoint(path)
        try:
            _OBS_CONFIG_CACHE[key] = ObservationConfig.from_shapes(meta["obs_spec"])
        except InputError as err:
            raise CheckpointError(f"{path}: {err}") from None
    return _OBS_CONFIG_CACHE[key]


def load_checkpoint_policy(path: str, env):
    """(actor, meta) for a checkpoint; cached per process."""
    key = _cache_key(path)
    if key not in _POLICY_CACHE:
        actor, _critic, meta = load_policy(path, env)
        actor.eval()
        _POLICY_CACHE[key] = (actor, meta)
    return _POLICY_CACHE[key]


def _to_list(value) -> list[float]:
    return [float(x) for x in value.reshape(-1).tolist()]


def _action_index(action) -> int:
    flat = action.reshape(-1)
    if flat.numel() == 1:
        return int(flat.item())
    return int(flat.argmax().item())  # one-hot encoding


def _write_action(td, env, index: int) -> None:
    """Write a categorical action index in the env's action encoding (index, or one-hot)."""
    spec = env.action_spec
    if "OneHot" in type(spec).__name__:
        value = torch.nn.functional.one_hot(torch.tensor(index), spec.shape[-1]).to(spec.dtype)
    else:
        value = torch.tensor(index, dtype=spec.dtype).reshape(spec.shape)
    td.set("action", value)


def _fact(td, key: str):
    value = td.get(key, None)
    if value is None:
        raise KeyError(f"the env does not write the episode fact {key!r} (docs/CONTRACTS.md)")
    return value


def _first(td, key: str) -> float:
    return float(_fact(td, key).reshape(-1)[0])


def lead_time_to_collision(uw) -> float:
    """TTC [s] of the ego to the vehicle ahead in its own lane; inf when there is none or it is not closing."""
    gap = lead_gap(uw)
    return math.inf if gap is None else time_to_collision(*gap)


def run_episode(task: EpisodeTask, on_frame: Callable[[Frame, Any], None] | None = None) -> EpisodeRecord:
    """One closed-loop episode of `task.policy` in `task.scenario` reset with `task.seed`.

    With `on_frame`, every decision (and the final state) is rendered headless and passed, with the
    highway-env env whose viewer drew it, to `on_frame(frame, env_unwrapped)` before the next step.
    """
    render = on_frame is not None
    torch.manual_seed(task.seed)  # --sample draws are reproducible per episode
    scenario = get_scenario(task.scenario)
    obs_config = checkpoint_obs_config(task.policy.path) if task.policy.kind == "checkpoint" else None
    env = make_eval_env(task.scenario, task.seed, dict(task.overrides), render=render, obs_config=obs_config)
    try:
        uw = unwrapped_env(env)
        td = env.reset()
        dt = 1.0 / float(uw.config["policy_frequency"])  # [s]
        max_steps = int(round(float(uw.config["duration"]) * float(uw.config["policy_frequency"])))
        demo = actor = None
        if task.policy.kind == "demonstrator":
            demo = make_demonstrator(task.scenario, kind=task.policy.demonstrator, seed=task.seed)
            demo.reset()
        else:
            actor, _meta = load_checkpoint_policy(task.policy.path, env)
        exploration = ExplorationType.DETERMINISTIC if task.deterministic else ExplorationType.RANDOM

        speeds, rewards, ttcs, accels, latencies = [], [], [], [], []
        expert_counts: list[int] = []
        on_road_flags: list[bool] = []
        prev_speed = _first(td, "speed")
        crashed = arrived = False
        on_road = True
        progress = 0.0
        steps = 0
        # The env ends every episode (a crash, its goal, or truncation at the registry's duration); the
        # bound only guards against a broken env.
        for steps in range(1, max_steps + 1):
            t0 = time.perf_counter()
            if demo is not None:
                index = int(demo.act(uw))
                _write_action(td, env, index)
            else:
                with torch.no_grad(), set_exploration_type(exploration):
                    td = actor(td)
                index = _action_index(td["action"])
            latencies.append((time.perf_counter() - t0) * 1e3)
            weights: list[float] = []
            mask = td.get("expert_mask", None) if actor is not None else None
            if mask is not None:
                selected = [int(x > 0.5) for x in _to_list(mask)]
                expert_counts = [a + b for a, b in zip(expert_counts, selected)] if expert_counts else selected
                if td.get("expert_weights", None) is not None:
                    weights = _to_list(td["expert_weights"])
            if render:
                waypoints = []
                if actor is not None and td.get("waypoints", None) is not None:
                    wp = td["waypoints"].reshape(-1, 2).tolist()
                    waypoints = ego_frame_to_world(wp, _to_list(_fact(td, "ego_world")))
                on_frame(Frame(uw.render(), index, weights, waypoints, (steps - 1) * dt), uw)

            td = env.step(td)
            nxt = td["next"]
            speed = _first(nxt, "speed")
            speeds.append(speed)
            accels.append((speed - prev_speed) / dt)
            prev_speed = speed
            rewards.append(float(nxt["reward"].reshape(-1)[0]))
            ttcs.append(lead_time_to_collision(uw))
            crashed = crashed or bool(_first(nxt, "crashed"))
            on_road = bool(_first(nxt, "on_road"))
            on_road_flags.append(on_road)
            arrived = arrived or bool(_first(nxt, "arrived"))
            progress = max(progress, _first(nxt, "route_progress"))
            done = bool(nxt["done"].reshape(-1)[0])
            td = step_mdp(td)
            if done:
                break
        if render:
            on_frame(Frame(uw.render(), None, [], [], steps * dt), uw)
    finally:
        env.close()

    return EpisodeRecord(
        scenario=task.scenario,
        seed=task.seed,
        goal_kind=scenario.goal_kind,
        steps=steps,
        max_steps=max_steps,
        crashed=crashed,
        vehicle_collisions=int(crashed),  # highway-env ends the episode at the first collision
        offroad_events=offroad_events(on_road_flags),
        on_road_at_end=on_road,
        arrived=arrived,
        route_progress=progress,
        # one definition: the env's facts (for duration goals `arrived` = survived to the time limit)
        reached_end=arrived and not crashed,
        speeds=speeds,
        rewards=rewards,
        ttc=ttcs,
        accelerations=accels,
        latencies_ms=latencies,
        expert_counts=expert_counts,
        dt=dt,
    )
