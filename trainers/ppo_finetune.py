"""PPO fine-tuning of an Expert-ADS / DenseADS policy from a BC checkpoint.

    python trainers/ppo_finetune.py init=runs/bc/checkpoints/best.pt run_dir=runs/ppo train.total_frames=40000
    python trainers/ppo_finetune.py run_dir=runs/ppo_scratch              # no init: PPO from scratch
    python trainers/ppo_finetune.py init=... env.scenarios=[highway,merge] collector.num_workers=2

The loop (TorchRL sota-implementations/ppo, CleanRL diagnostics):

  collect (Collector / MultiSyncCollector / MultiAsyncCollector over envs.make_env, routing
  deterministic) -> GAE -> [KL anchor: frozen BC logits] -> epochs x minibatches of
  ExpertPPOLoss (clip + value + entropy + alpha_4 switch + beta KL-to-BC), grad clipping ->
  push weights to the collector -> log -> periodic closed-loop eval (best.pt by driving score) ->
  last.pt.

Keeping BC's skill: for the first `train.warmup_frames` only the critic-only parameters (the value
head) learn, the actor (trunk and policy head) is frozen; then the actor LR ramps from 0 to
`optim.actor_lr` over `train.actor_ramp_frames` (PIRLNav, Ramrakhya et al. 2023); the optional KL
anchor to the frozen BC policy decays linearly to 0.

Checkpoints (policies/checkpoint.py, atomic, weights_only): RUN_DIR/checkpoints/last.pt (model,
optimiser, RNG, counters; written every `checkpoint.interval_frames`, at the end and on Ctrl-C)
and best.pt (highest eval driving score). A run restarted with the same RUN_DIR resumes from
last.pt. An env that raises mid-rollout stops training with EnvironmentFailure; last.pt is left
as it was (a collector error after Ctrl-C / SIGTERM is the interrupt: final last.pt, 130 / 143).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):  # `python trainers/ppo_finetune.py`: make the repo importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from trainers.common.cli import run_trainer  # noqa: E402
from trainers.rl.loop import train_ppo as train  # noqa: E402  (tests and users call ppo_finetune.train)


def _before(cfg: DictConfig) -> None:
    torch.set_num_threads(int(cfg.num_threads or 1))
    # Ctrl-C and SIGTERM (a job scheduler) stop the loop the same way: a final last.pt, then exit
    # 130 / 143 (trainers/common/cli.py installs the handlers for every trainer).


def _report(cfg: DictConfig) -> None:
    summary = train(cfg)
    c = summary["counters"]
    print(f"ppo_finetune: {c['frames']} frames, {c['iterations']} iterations, best eval DS "
          f"{c['best_driving_score']}, checkpoint {summary['checkpoint']}")


main = run_trainer(_report, config_name="ppo_finetune", trainer="ppo", prog="ppo_finetune.py", before=_before)

if __name__ == "__main__":
    main()
