"""The trainers' configuration schema: Hydra structured configs shared by BC and PPO.

One dataclass per config group; the same concept has the same group and key name in both trainers:

    seed, run_dir, resume, num_threads      top level
    model                                    config group (configs/model/expert.yaml, dense.yaml),
                                             validated by expertad.ModelConfig
    optim.max_grad_norm, optim.weight_decay  optimiser (BC: lr; PPO: actor_lr, critic_lr, ...)
    loss.*_coeff, loss.gamma                 loss weights (every weight ends in `_coeff`)
    logger.backend/exp_name/progress_bar     logging (csv | tensorboard | wandb | none), one factory
    checkpoint.*                             when last.pt is written

The YAML files in configs/ (bc.yaml, ppo_finetune.yaml) list this schema first in their defaults,
so Hydra rejects unknown keys and values of the wrong type at composition, and set the defaults a
user sees. Semantic checks (ranges, scenario names, the model) are in trainers/config/validate.py.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

__all__ = ["RunConfig", "LoggerConfig", "BCConfig", "PPOConfig", "register_schemas", "plain_config", "LOGGER_BACKENDS",
           "COLLECTOR_BACKENDS"]

LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")
COLLECTOR_BACKENDS = ("local", "ray")


# --------------------------------------------------------------------------------------------- shared


@dataclass
class RunConfig:
    """The top-level keys both trainers have."""

    seed: int = 0
    run_dir: str = MISSING
    resume: bool = False  # continue RUN_DIR/checkpoints/last.pt
    num_threads: int = 0  # torch threads; 0 = leave as is
    model: Any = MISSING  # the `model` config group (configs/model/), validated by expertad.ModelConfig


@dataclass
class LoggerConfig:
    backend: str = "csv"  # csv | tensorboard | wandb (if installed) | none; files under RUN_DIR/logs
    exp_name: str = "run"
    progress_bar: bool = True  # tqdm bar


# --------------------------------------------------------------------------------------------- BC


@dataclass
class BCDefaultDataConfig:
    """The demo dataset collected once when data.path is null, then reused."""

    out: str = "data/default_demo"
    scenarios: list[str] = field(default_factory=lambda: ["highway", "merge"])
    episodes: int = 6  # per scenario
    seed: int = 1000
    workers: int = 1
    per_group: bool = False  # episodes per skill group instead of per scenario (expertad-collect --per-group)
    demonstrator: str = "teacher"  # who drives: envs.demonstrator.DEMONSTRATOR_KINDS (teacher: each scenario's)


@dataclass
class BCDataConfig:
    path: Any = None  # TED dataset folder (expertad-collect --out), a list of them, or null: the default
    val_fraction: float = 0.15  # share of episodes held out for validation
    verify_checksums: bool = True
    # episodes of scenarios whose definition changed since the dataset was collected: false = refuse the
    # dataset (the error names them), true = leave those episodes out (envs.collect.stale_scenarios)
    drop_stale_scenarios: bool = False
    default: BCDefaultDataConfig = field(default_factory=BCDefaultDataConfig)


@dataclass
class BCTrainConfig:
    epochs: int = 10  # total epochs of the run (a resume continues up to this number)
    batch_size: int = 64


@dataclass
class BCOptimConfig:
    lr: float = 3.0e-4
    weight_decay: float = 1.0e-4
    max_grad_norm: float = 1.0  # 0 = no clipping


@dataclass
class BCLossConfig:
    action_coeff: float = 1.0  # action cross-entropy
    waypoint_coeff: float = 0.1  # waypoint L2 [m], masked where the logged future is missing
    switch_coeff: float = 0.01  # alpha_4 * switch loss (Expert-ADS only)
    value_coeff: float = 0.0  # critic warm start on discounted returns-to-go; 0 = off
    perception_coeff: float = 0.1  # alpha_1 * L_perc (BCE of perc_bev on the current occupancy / drivable share)
    prediction_coeff: float = 0.2  # alpha_2 * L_pred (masked L2 [m] of pred_agents on future_agents)
    gamma: float = 0.99  # discount of the returns-to-go
    action_weighting: str = "none"  # none | balanced: per-class weights of the action CE (trainers/objectives/bc.py)
    action_weighting_power: float = 1.0  # p of w_c = (N / (C (n_c + 1)))^p; 1 = balanced, 0 = unweighted


@dataclass
class DAggerConfig:
    rounds: int = 0  # DAgger rounds after the BC epochs (0 = plain BC)
    episodes: int = 4  # learner roll-outs per scenario and round
    epochs: int = 2  # training epochs on the aggregate after each round
    scenarios: list[str] = field(default_factory=lambda: ["highway", "merge"])
    seed: int = 50000
    max_steps: int = 40  # per roll-out
    repeat: int = 1  # each round's states enter the aggregate this many times (oversampling)
    demonstrator: str = "teacher"  # who labels the visited states: envs.demonstrator.DEMONSTRATOR_KINDS
    eval_episodes: int = 0  # closed-loop check per scenario after the BC epochs and each round (0 = off)
    eval_seed: int = 200000  # first seed of the checks (a range of its own)
    eval_scenarios: Optional[list[str]] = None  # null: dagger.scenarios
    eval_workers: int = 1  # processes of the checks
    backend: str = "local"  # where a round's roll-outs run: local (in process; a pool with workers > 1) | ray
    workers: int = 1  # roll-out processes (local), or CPUs of the local Ray / roll-outs in flight (ray)
    ray_address: str = ""  # backend ray: an existing cluster (auto, HOST:PORT, ray://HOST:10001); empty: a local Ray


@dataclass
class BCCheckpointConfig:
    interval_epochs: int = 1  # last.pt every so many epochs (and at the end / on Ctrl-C); best.pt on improvement


@dataclass
class BCConfig(RunConfig):
    data: BCDataConfig = field(default_factory=BCDataConfig)
    train: BCTrainConfig = field(default_factory=BCTrainConfig)
    optim: BCOptimConfig = field(default_factory=BCOptimConfig)
    loss: BCLossConfig = field(default_factory=BCLossConfig)
    dagger: DAggerConfig = field(default_factory=DAggerConfig)
    logger: LoggerConfig = field(default_factory=lambda: LoggerConfig(exp_name="bc"))
    checkpoint: BCCheckpointConfig = field(default_factory=BCCheckpointConfig)


# --------------------------------------------------------------------------------------------- PPO


@dataclass
class PPOEnvConfig:
    scenarios: Any = field(default_factory=lambda: ["highway"])  # a name or a list: env k drives scenarios[k % n]
    collision_penalty: float = 1.0  # added (as -coefficient) to the reward on the crash step
    goal_bonus: float = 0.0  # added to the reward on the step the goal is first reached (envs.transforms.GoalBonus)
    lane_shaping: float = 0.0  # reward per lane change toward the exit lane, minus as much away (envs.transforms.LaneShaping)
    # the demonstrator kind (envs.demonstrator.DEMONSTRATOR_KINDS) that labels every visited state
    # for the teacher term (loss.teacher_coeff > 0); "teacher" runs the search in 4 scenarios (~0.5 s a decision)
    teacher: str = "rule"
    overrides: dict[str, Any] = field(default_factory=dict)  # highway-env config overrides for every scenario


@dataclass
class PPOCollectorConfig:
    num_workers: int = 1
    envs_per_worker: int = 4  # envs stepped one after the other in each worker (SerialEnv, batch [n])
    frames_per_batch: int = 256
    # true: MultiAsyncCollector, workers keep collecting while the trainer updates (policy lag of one
    # batch); false: in-process Collector (1 worker) / MultiSyncCollector (>1), on-policy.
    # (Named `async` before; that is a Python keyword and cannot be a schema field.)
    asynchronous: bool = True
    reset_at_each_iter: bool = False
    max_frames_per_traj: int = -1
    # local: the collectors above, worker processes on this machine; ray: torchrl's RayCollector,
    # one remote collector (a Ray actor) per worker, weights pushed from the trainer (docs/scale-out.md)
    backend: str = "local"
    ray_address: str = ""  # ray backend: an existing cluster ("auto", "ray://HOST:10001"); empty starts a local one
    ray_num_cpus: int = 2  # CPUs of the local Ray instance started when ray_address is empty


@dataclass
class PPOTrainConfig:
    total_frames: int = 40000
    warmup_frames: int = 2048  # critic warm-up: actor frozen, only critic-only parameters learn
    actor_ramp_frames: int = 4096  # then the actor LR ramps linearly from 0 to optim.actor_lr (PIRLNav)


@dataclass
class PPOLossConfig:
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.003
    critic_coeff: float = 0.5
    loss_critic_type: str = "l2"
    normalize_advantage: bool = True
    switch_coeff: float = 0.01  # alpha_4 of the switch (load-balancing) loss
    kl_bc_coeff: float = 0.1  # initial weight of KL(pi_BC || pi); 0 disables the anchor
    kl_bc_decay_frames: int = 20000
    teacher_coeff: float = 0.0  # initial weight of CE(teacher action, pi) on the visited states (kickstarting); 0 = off
    teacher_decay_frames: int = 0  # linear decay to 0 over this many frames after warm-up; 0 = constant
    recompute_advantage: bool = False
    value_trunk_grad: Optional[bool] = None  # null = auto (off with init, on from scratch)
    value_norm: bool = True  # PopArt value-target normalisation (expertad/heads.py ValueHead)
    value_norm_beta: float = 0.05  # per-batch step of its running target statistics


@dataclass
class PPOOptimConfig:
    actor_lr: float = 1.0e-4
    critic_lr: float = 3.0e-4
    weight_decay: float = 0.0
    eps: float = 1.0e-5
    max_grad_norm: float = 0.5  # per parameter group (actor, critic)
    num_epochs: int = 4
    mini_batch_size: int = 64
    anneal_lr: bool = False


@dataclass
class PPOLoggerConfig(LoggerConfig):
    eval_interval_frames: int = 8192  # closed-loop evaluation every so many frames (and at the end); 0 disables
    eval_episodes: int = 10
    eval_seed: int = 100000  # held-out seeds: eval_seed, eval_seed + 1, ...
    eval_scenarios: Any = None  # null: the training scenarios
    eval_at_start: bool = True


@dataclass
class PPOCheckpointConfig:
    interval_frames: int = 4096  # last.pt every so many frames (and at the end / on Ctrl-C)


@dataclass
class PPOConfig(RunConfig):
    # `model` is built from scratch only: with `init` the checkpoint's model config wins
    init: Optional[str] = None  # BC (or PPO) checkpoint to start from; null trains from scratch
    run_dir: str = "runs/ppo_finetune"
    resume: bool = True  # continue from RUN_DIR/checkpoints/last.pt when it exists
    num_threads: int = 1
    env: PPOEnvConfig = field(default_factory=PPOEnvConfig)
    collector: PPOCollectorConfig = field(default_factory=PPOCollectorConfig)
    train: PPOTrainConfig = field(default_factory=PPOTrainConfig)
    loss: PPOLossConfig = field(default_factory=PPOLossConfig)
    optim: PPOOptimConfig = field(default_factory=PPOOptimConfig)
    logger: PPOLoggerConfig = field(default_factory=lambda: PPOLoggerConfig(exp_name="ppo_finetune"))
    checkpoint: PPOCheckpointConfig = field(default_factory=PPOCheckpointConfig)


def register_schemas() -> None:
    """Put the schemas in Hydra's ConfigStore (idempotent): `bc_schema`, `ppo_schema`."""
    cs = ConfigStore.instance()
    cs.store(name="bc_schema", node=BCConfig)
    cs.store(name="ppo_schema", node=PPOConfig)


def plain_config(cfg) -> dict[str, Any]:
    """The config as a plain JSON-serialisable dict (interpolations resolved, the hydra node dropped)."""
    out = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else copy.deepcopy(dict(cfg))
    out.pop("hydra", None)
    return out
