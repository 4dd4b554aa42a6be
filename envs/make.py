"""`make_env`: a registered scenario as a TorchRL env with the structured observation and episode facts.

Layers, inside out:
1. the highway-env env, configured from the registry (+ user overrides), with a near-free observation type
   (we build our own observation from the road state, so highway-env's is never used);
2. `envs.scenario_wrapper.ScenarioWrapper` (gymnasium): structured observation, the unified 5-action space
   with its mask, scripted events (emergency brake), episode facts and the optional demonstrator label;
3. torchrl's `GymWrapper` with `FactsReader` (torchrl's default info reader crashes on highway-env's
   Python floats/bools, and we want exact dtypes/specs for the facts);
4. transforms: InitTracker, StepCounter, CollisionPenalty, RewardSum.

Masked actions: sending an action whose `action_mask` entry is False executes IDLE (keep lane and target
speed) instead; it never turns into another manoeuvre.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway-env ids; gymnasium 1.4 does not load its plugin entry point)
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import GymWrapper, TransformedEnv
from torchrl.envs.gym_like import BaseInfoDictReader

from envs.demonstrator import make_demonstrator
from envs.fast_sim import accelerate
from envs.observation import ObservationConfig
from envs.scenario_wrapper import FACTS_KEY, ScenarioWrapper, facts_spec
from envs.scenarios import Scenario, get_scenario
from envs.simulator import scenario_defaults
from envs.transforms import make_transforms
from expertad.errors import InputError

# highway-env computes this observation in O(1): an empty attribute dict.
_CHEAP_OBSERVATION = {"type": "AttributesObservation", "attributes": []}


# ---------------------------------------------------------------------------------------------- config
def _merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _expected_type(value: Any, default: Any) -> str | None:
    """What an override `value` should be for a key whose default is `default` (None: it fits)."""
    if default is None:
        return None
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "true or false"
    if isinstance(default, (int, float)):
        return None if isinstance(value, (int, float)) and not isinstance(value, bool) else "a number"
    for kind, name in ((str, "a string"), (dict, "a mapping"), ((list, tuple), "a list")):
        if isinstance(default, kind):
            return None if isinstance(value, kind) else name
    return None


def check_target_speeds(speeds: Any, scenario_name: str) -> None:
    """InputError unless `speeds` are increasing set speeds [m/s] with equal steps.

    highway-env's FASTER / SLOWER start from `MDPVehicle.speed_to_index(speed)`, which assumes evenly
    spaced set speeds ("Assumes a uniform list of target speeds", highway_env/vehicle/controller.py).
    With uneven ones the meta-actions silently do something else: with [0, 10, 20, 25, 30] the index
    of 20 m/s rounds to that of 25, so SLOWER from 20 m/s keeps 20 (the ego can never brake below it)
    and FASTER jumps to 30.
    """
    try:
        values = [float(v) for v in speeds]
    except (TypeError, ValueError):
        raise InputError(f"target_speeds={speeds!r} (scenario {scenario_name!r}): expected a list of numbers [m/s]") from None
    steps = [b - a for a, b in zip(values, values[1:])]
    if not steps or min(steps) <= 0 or max(steps) - min(steps) > 1e-6 * max(1.0, max(steps)):
        raise InputError(
            f"target_speeds={values!r} (scenario {scenario_name!r}): expected at least two increasing set speeds "
            f"with equal steps, e.g. [0, 7.5, 15, 22.5, 30]; highway-env maps a speed to its set-speed index "
            f"as if they were evenly spaced, so with uneven steps FASTER / SLOWER pick the wrong set speed")


def scenario_config(scenario: Scenario, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The highway-env config of `scenario` with `overrides` applied.

    The one check of overrides (make_env, PPO's `env.overrides`, `expertad-eval-env --override`):
    InputError on an unknown key (listing the valid ones) or on a value whose type differs from
    the default's (`lanes_count='abc': expected a number (scenario 'highway' defaults to 3)`),
    before highway-env sees it (its `configure` accepts anything and fails later, or never).
    Valid keys: the env class's `default_config()` keys, plus the keys the registry itself sets (e.g.
    `duration` for merge-v0 / two-way-v0, whose defaults lack it but whose episodes the wrapper truncates by it).
    """
    overrides = dict(overrides or {})
    defaults = scenario_defaults(scenario)
    valid = sorted(defaults)
    unknown = sorted(k for k in overrides if k not in valid)
    if unknown:
        raise InputError(
            f"unknown highway-env config key(s) {unknown} for scenario {scenario.name!r} ({scenario.env_id}); "
            f"valid keys: {', '.join(valid)}"
        )
    if "observation" in overrides:
        raise InputError("the 'observation' config key cannot be overridden: it is built by envs.observation; "
                         "pass obs_config=ObservationConfig(...) instead")
    for key, value in overrides.items():
        expected = _expected_type(value, defaults[key])
        if expected is not None:
            raise InputError(f"{key}={value!r}: expected {expected} (scenario {scenario.name!r} "
                             f"defaults to {defaults[key]!r})")
    config = _merge(scenario.full_config(), overrides)
    action = config.get("action", {})
    if action.get("type") != "DiscreteMetaAction" or not action.get("lateral", True) or not action.get("longitudinal", True):
        raise InputError(f"action config must stay a lateral+longitudinal DiscreteMetaAction, got {action!r}")
    if "target_speeds" in action:
        check_target_speeds(action["target_speeds"], scenario.name)
    config["observation"] = dict(_CHEAP_OBSERVATION)
    return config


def make_raw_env(name: str, overrides: dict[str, Any] | None = None, fast_sim: bool = True) -> gym.Env:
    """The bare highway-env env of a scenario (with the cheap observation); the benchmark's baseline.

    fast_sim: run the traffic on the accelerated step (`envs.fast_sim`, the same results as stock
    highway-env; docs/simulator.md); False: stock highway-env.
    """
    scenario = get_scenario(name)
    config = scenario_config(scenario, overrides)
    # The scenario's duration ends every episode (ScenarioWrapper truncates there). highway-env
    # registers two-way-v0 with max_episode_steps=15, which would cut a 20 s episode at 15 decisions:
    # the time limit is set to the duration instead.
    steps = math.ceil(float(config["duration"]) * float(config["policy_frequency"]))
    env = gym.make(scenario.env_id, config=config, disable_env_checker=True, max_episode_steps=steps)
    return accelerate(env) if fast_sim else env


# ---------------------------------------------------------------------------------------------- torchrl
class FactsReader(BaseInfoDictReader):
    """Copies `info[FACTS_KEY]` (numpy arrays with final dtypes) into the TensorDict; ignores the rest."""

    def __init__(self, spec: Composite) -> None:
        self._spec = spec

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        facts = info_dict.get(FACTS_KEY)
        if facts is None:
            return tensordict
        for key, value in facts.items():
            tensordict.set(key, torch.as_tensor(value))  # (np.ascontiguousarray would make 0-d arrays 1-d)
        return tensordict

    @property
    def info_spec(self) -> Composite:
        return self._spec


def _make_demonstrator(name: str, demonstrator: Any, seed: int | None) -> Any:
    if not isinstance(demonstrator, str):
        if not (hasattr(demonstrator, "act") and hasattr(demonstrator, "reset")):
            raise InputError(f"demonstrator must be a kind name or an object with reset() and act(env), got {demonstrator!r}")
        return demonstrator
    return make_demonstrator(name, kind=demonstrator, seed=seed)


def make_env(
    name: str,
    *,
    seed: int | None = None,
    overrides: dict[str, Any] | None = None,
    collision_penalty: float = 1.0,
    goal_bonus: float = 0.0,
    lane_shaping: float = 0.0,
    expert_labels: bool = False,
    demonstrator: Any = "rule",
    obs_config: ObservationConfig | dict[str, Any] | None = None,
    fast_sim: bool = True,
    **kw: Any,
) -> TransformedEnv:
    """Scenario `name` as a TorchRL env (docs/CONTRACTS.md keys).

    seed: seeds highway-env (and the scenario's scripted events) through `env.set_seed`.
    overrides: highway-env config keys on top of the scenario's (InputError listing the valid keys).
    collision_penalty: subtracted from the reward on the crash step (reward units).
    goal_bonus: added to the reward on the step the goal is first reached (reward units; 0: none,
        and no `goal_bonus` key; envs.transforms.GoalBonus says why).
    lane_shaping: reward per lane change made toward the goal lane (exit), minus as much per lane
        change away from it (envs.transforms.LaneShaping; 0: none, and no `lanes_to_goal` /
        `lane_shaping` keys).
    expert_labels: write the demonstrator's action `expert_action` (int64 []) at every reset/step.
    demonstrator: the kind passed to `envs.demonstrator.make_demonstrator`, or an object with
        `reset()` and `act(env_unwrapped) -> int`.
    obs_config: `ObservationConfig` or a dict of its fields.
    fast_sim: the accelerated traffic step (same results, docs/simulator.md); False: stock highway-env.
    kw: forwarded to torchrl's `GymWrapper` (e.g. `device`).
    """
    scenario = get_scenario(name)
    if not lane_shaping >= 0:
        raise InputError(f"lane_shaping must be a number >= 0, got {lane_shaping!r}")
    if isinstance(obs_config, dict):
        obs_config = ObservationConfig(**obs_config)
    obs_config = obs_config or ObservationConfig()
    raw = make_raw_env(name, overrides, fast_sim=fast_sim)
    demo = _make_demonstrator(name, demonstrator, seed) if expert_labels else None
    shaped_lanes = lane_shaping > 0
    wrapped = ScenarioWrapper(raw, scenario, obs_config, demonstrator=demo, lane_progress=shaped_lanes)
    base = GymWrapper(wrapped, categorical_action_encoding=True, **kw)
    base.set_info_dict_reader(FactsReader(facts_spec(obs_config, expert_labels, lane_progress=shaped_lanes)))
    env = TransformedEnv(base, make_transforms(collision_penalty, goal_bonus, lane_shaping))
    if seed is not None:
        env.set_seed(int(seed))
    return env


def env_factory(name: str, fast_sim: bool = True, **kwargs: Any) -> TransformedEnv:
    """Worker-side factory for multi-process collectors: one torch thread, then `make_env`.

    Use `functools.partial(env_factory, name, seed=..., ...)` (picklable).
    """
    torch.set_num_threads(1)
    return make_env(name, fast_sim=fast_sim, **kwargs)
