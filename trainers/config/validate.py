"""One validator for both trainers: every problem of a config at once, before any env or dataset.

    validate_config(cfg, "bc")                       # raises ConfigError listing every problem
    validate_config(cfg, "ppo", model_cfg=...)       # model_cfg: the model that will be built

Messages name the key, the value and what was expected: `optim.lr=0: expected a number > 0`.
"""

from __future__ import annotations

import importlib.util
import math
from typing import Any, Callable, Mapping

from expertad.errors import InputError
from envs.make import scenario_config
from envs.demonstrator import DEMONSTRATOR_KINDS
from envs.scenarios import get_scenario
from policies.models import model_config
from trainers.config.renames import renamed_key_problems
from trainers.config.schema import COLLECTOR_BACKENDS, LOGGER_BACKENDS
from trainers.objectives.bc import ACTION_WEIGHTINGS
from trainers.rl.envs import env_overrides

__all__ = ["ConfigError", "validate_config"]

_MISSING = object()


class ConfigError(InputError):
    """A bad configuration value; the message names the key, the value and what was expected."""


def _get(cfg, dotted: str):
    node = cfg
    for part in dotted.split("."):
        if node is None or not hasattr(node, "get") or part not in node:
            return _MISSING
        node = node[part]
    return node


def _show(value) -> str:
    """A value as the user typed it: 0 for 0.0 (the schema turns `optim.lr=0` into a float), else repr."""
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return repr(value)


def is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def int_at_least(low: int) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: is_int(v) and v >= low), f"an integer >= {low}"


def num_at_least(low: float) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: is_num(v) and v >= low), f"a number >= {low:g}"


POSITIVE_NUMBER = ((lambda v: is_num(v) and v > 0), "a number > 0")
BOOL = ((lambda v: isinstance(v, bool)), "true or false")


class _Checker:
    def __init__(self, cfg, trainer: str):
        self.cfg, self.trainer = cfg, trainer
        self.problems: list[str] = []

    def need(self, dotted: str, rule: tuple[Callable[[Any], bool], str]) -> Any:
        ok, expected = rule
        value = _get(self.cfg, dotted)
        if value is _MISSING:
            self.problems.append(f"{dotted}: missing (see configs/{'bc' if self.trainer == 'bc' else 'ppo_finetune'}.yaml)")
            return None
        try:
            good = ok(value)
        except TypeError:
            good = False
        if not good:
            self.problems.append(f"{dotted}={_show(value)}: expected {expected}")
            return None
        return value

    def scenarios(self, dotted: str, allow_none: bool = False) -> list[str]:
        value = _get(self.cfg, dotted)
        if value is _MISSING or (value is None and allow_none):
            return []
        names = [value] if isinstance(value, str) else value
        try:
            names = list(names)
        except TypeError:
            self.problems.append(f"{dotted}={value!r}: expected a scenario name or a list of names")
            return []
        if not names and not allow_none:
            self.problems.append(f"{dotted}=[]: expected at least one scenario name")
        for name in names:
            try:
                get_scenario(name)
            except ValueError as err:
                self.problems.append(f"{dotted}: {err}")
        return names

    def env_overrides(self, scenarios: list[str]) -> None:
        """`env.overrides` checked for every scenario they apply to by make_env's own check
        (envs.make.scenario_config: key and value type), before any env starts."""
        try:
            overrides = env_overrides(self.cfg)
        except (TypeError, ValueError):
            self.problems.append(f"env.overrides={_get(self.cfg, 'env.overrides')!r}: expected a mapping of "
                                 "highway-env config keys")
            return
        seen: list[str] = []
        for name in dict.fromkeys(scenarios):
            try:
                scenario = get_scenario(name)
            except ValueError:
                continue  # reported by scenarios()
            try:
                scenario_config(scenario, overrides)
            except InputError as err:
                if str(err) not in seen:
                    seen.append(str(err))
        self.problems.extend(f"env.overrides: {message}" for message in seen)

    def model(self, model_cfg: Mapping[str, Any] | None, where: str) -> None:
        if model_cfg is None:
            return
        try:
            model_config(model_cfg)
        except (ValueError, TypeError) as err:
            self.problems.append(f"{where}: {err}")


def _shared(c: _Checker) -> None:
    """What both trainers share: seed, threads, optimiser basics, logger."""
    c.need("seed", (is_int, "an integer"))
    c.need("num_threads", int_at_least(0))
    c.need("resume", BOOL)
    c.need("optim.weight_decay", num_at_least(0))
    backend = c.need("logger.backend", ((lambda v: v in LOGGER_BACKENDS), " | ".join(LOGGER_BACKENDS)))
    c.need("logger.progress_bar", BOOL)
    package = {"tensorboard": "tensorboard", "wandb": "wandb"}.get(backend)
    if package and importlib.util.find_spec(package) is None:
        c.problems.append(f"logger.backend={backend!r}: the {package} package is not installed "
                          f"(pip install {package}); expected csv or none here")


def _bc(c: _Checker) -> None:
    c.need("optim.lr", POSITIVE_NUMBER)
    c.need("optim.max_grad_norm", ((lambda v: is_num(v) and v >= 0), "a number >= 0 (0 = off)"))
    c.need("train.batch_size", int_at_least(1))
    c.need("train.epochs", int_at_least(0))
    c.need("checkpoint.interval_epochs", int_at_least(1))
    for name in ("action_coeff", "waypoint_coeff", "switch_coeff", "value_coeff", "perception_coeff",
                 "prediction_coeff"):
        c.need(f"loss.{name}", ((lambda v: is_num(v) and v >= 0), "a weight >= 0"))
    c.need("loss.gamma", ((lambda v: is_num(v) and 0 <= v <= 1), "a discount in [0, 1]"))
    c.need("loss.action_weighting", ((lambda v: v in ACTION_WEIGHTINGS), f"one of {', '.join(ACTION_WEIGHTINGS)}"))
    c.need("loss.action_weighting_power", num_at_least(0))
    c.need("data.val_fraction", ((lambda v: is_num(v) and 0 < v < 1), "a share in (0, 1)"))
    rounds = c.need("dagger.rounds", int_at_least(0))
    if rounds:
        for name in ("episodes", "epochs", "max_steps", "repeat"):
            c.need(f"dagger.{name}", int_at_least(1))
        c.scenarios("dagger.scenarios")
        c.need("dagger.eval_episodes", int_at_least(0))
        c.need("dagger.eval_workers", int_at_least(1))
        if _get(c.cfg, "dagger.eval_scenarios") is not None:
            c.scenarios("dagger.eval_scenarios")
        _dagger_backend(c)
        _demonstrator_kind(c, "dagger.demonstrator")
    if _get(c.cfg, "data.path") is None:
        c.scenarios("data.default.scenarios")
        c.need("data.default.episodes",
               ((lambda v: is_int(v) and v >= 2), "an integer >= 2 (episodes are split into train and validation)"))
        c.need("data.default.workers", int_at_least(1))
        _demonstrator_kind(c, "data.default.demonstrator")
    elif _get(c.cfg, "data.path") == []:
        c.problems.append("data.path=[]: expected a dataset folder or a non-empty list of them")
    model = _get(c.cfg, "model")
    c.model(None if model is _MISSING else model, "model")


def _demonstrator_kind(c: _Checker, dotted: str) -> None:
    """A demonstrator kind of envs.demonstrator (a config written before the key existed: the default)."""
    if _get(c.cfg, dotted) is not _MISSING:
        c.need(dotted, ((lambda v: v in DEMONSTRATOR_KINDS), " | ".join(DEMONSTRATOR_KINDS)))


def _dagger_backend(c: _Checker) -> None:
    """dagger.backend / workers / ray_address; a config without them (written before they existed)
    means the defaults: local, 1 worker."""
    if _get(c.cfg, "dagger.backend") is not _MISSING:
        backend = c.need("dagger.backend", ((lambda v: v in COLLECTOR_BACKENDS), " | ".join(COLLECTOR_BACKENDS)))
        if backend == "ray" and importlib.util.find_spec("ray") is None:
            c.problems.append("dagger.backend='ray': the ray package is not installed (pip install -e '.[ray]'); "
                              "expected local here")
    if _get(c.cfg, "dagger.workers") is not _MISSING:
        c.need("dagger.workers", int_at_least(1))
    if _get(c.cfg, "dagger.ray_address") is not _MISSING:
        c.need("dagger.ray_address", ((lambda v: isinstance(v, str)), "a Ray address (empty: start a local Ray)"))


def _ppo(c: _Checker, model_cfg: Mapping[str, Any] | None) -> None:
    c.need("train.total_frames", int_at_least(1))
    c.need("train.warmup_frames", int_at_least(0))
    c.need("train.actor_ramp_frames", int_at_least(0))
    fpb = c.need("collector.frames_per_batch", int_at_least(1))
    workers = c.need("collector.num_workers", int_at_least(1))
    per = c.need("collector.envs_per_worker", int_at_least(1))
    is_async = c.need("collector.asynchronous", BOOL)
    c.need("collector.reset_at_each_iter", BOOL)
    backend = c.need("collector.backend", ((lambda v: v in COLLECTOR_BACKENDS), " | ".join(COLLECTOR_BACKENDS)))
    c.need("collector.ray_address", ((lambda v: isinstance(v, str)), "a Ray address (empty: start a local Ray)"))
    c.need("collector.ray_num_cpus", int_at_least(1))
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        c.problems.append("collector.backend='ray': the ray package is not installed (pip install -e '.[ray]'); "
                          "expected local here")
    c.need("collector.max_frames_per_traj", ((lambda v: is_int(v) and (v == -1 or v > 0)), "-1 or an integer >= 1"))
    c.need("optim.num_epochs", int_at_least(1))
    mbs = c.need("optim.mini_batch_size", int_at_least(1))
    for name in ("actor_lr", "critic_lr", "eps", "max_grad_norm"):
        c.need(f"optim.{name}", POSITIVE_NUMBER)
    c.need("optim.anneal_lr", BOOL)
    c.need("loss.gamma", ((lambda v: is_num(v) and 0 < v <= 1), "a number in (0, 1]"))
    c.need("loss.gae_lambda", ((lambda v: is_num(v) and 0 <= v <= 1), "a number in [0, 1]"))
    c.need("loss.clip_epsilon", ((lambda v: is_num(v) and 0 < v < 1), "a number in (0, 1)"))
    for name in ("entropy_coeff", "critic_coeff", "switch_coeff", "kl_bc_coeff", "teacher_coeff"):
        c.need(f"loss.{name}", num_at_least(0))
    c.need("loss.kl_bc_decay_frames", int_at_least(0))
    c.need("loss.teacher_decay_frames", int_at_least(0))
    c.need("env.teacher", ((lambda v: v in DEMONSTRATOR_KINDS), " | ".join(DEMONSTRATOR_KINDS)))
    c.need("loss.value_norm_beta", ((lambda v: is_num(v) and 0 < v <= 1), "a number in (0, 1]"))
    c.need("loss.loss_critic_type", ((lambda v: v in ("l1", "l2", "smooth_l1")), "one of l1, l2, smooth_l1"))
    c.need("env.collision_penalty", num_at_least(0))
    c.need("env.goal_bonus", num_at_least(0))
    c.need("env.lane_shaping", num_at_least(0))
    c.need("logger.eval_interval_frames", ((lambda v: is_int(v) and v >= 0), "an integer >= 0 (0 disables)"))
    c.need("logger.eval_episodes", int_at_least(1))
    c.need("checkpoint.interval_frames", int_at_least(1))

    if fpb and mbs and mbs > fpb:  # one update per collected batch of frames_per_batch frames
        c.problems.append(f"optim.mini_batch_size={mbs}: expected <= collector.frames_per_batch={fpb}")
    if fpb and workers and per and is_async is not None:
        # each batch holds whole env steps: frames_per_batch / (envs stepped together) steps per env
        together = per if is_async else per * workers
        if fpb % together:
            what = "collector.envs_per_worker" if is_async or workers == 1 else \
                "collector.num_workers x collector.envs_per_worker"
            c.problems.append(f"collector.frames_per_batch={fpb}: expected a multiple of {what}={together}")
    scenarios = c.scenarios("env.scenarios")
    if workers and per and 0 < workers * per < len(scenarios):
        c.problems.append(
            f"env.scenarios has {len(scenarios)} scenarios but collector.num_workers={workers} x "
            f"collector.envs_per_worker={per} = {workers * per} envs: each env drives one scenario "
            f"(env k: scenarios[k % {len(scenarios)}]); expected at least {len(scenarios)} envs")
    eval_scenarios = c.scenarios("logger.eval_scenarios", allow_none=True)
    c.env_overrides(scenarios + eval_scenarios)
    c.model(model_cfg, "the init checkpoint's model_cfg" if _get(c.cfg, "init") else "model")


def validate_config(cfg, trainer: str, model_cfg: Mapping[str, Any] | None = None) -> None:
    """Raise ConfigError naming every problem of `cfg` (a BC or PPO config), renamed keys first.

    `model_cfg` (PPO only): the model config that will be built (the checkpoint's with `init`)."""
    if trainer not in ("bc", "ppo"):
        raise ValueError(f"trainer={trainer!r}: expected 'bc' or 'ppo'")
    c = _Checker(cfg, trainer)
    c.problems.extend(renamed_key_problems(trainer, config=cfg))
    _shared(c)
    if trainer == "bc":
        _bc(c)
    else:
        _ppo(c, model_cfg)
    if c.problems:
        raise ConfigError(f"{trainer} config: " + "; ".join(c.problems))
