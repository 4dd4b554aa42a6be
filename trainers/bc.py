"""Behaviour cloning of Expert-ADS / DenseADS on logged trajectories.

    python trainers/bc.py data.path=DIR model=expert|dense run_dir=RUN_DIR train.epochs=E
    python trainers/bc.py                                   # collects the default demo dataset first
    python trainers/bc.py -m model.top_k=2,4,8              # ablation sweep, one run dir per job
    python trainers/bc.py run_dir=RUN_DIR train.epochs=2E resume=true         # continue a run
    python trainers/bc.py dagger.rounds=2                   # DAgger after the BC epochs

Loss: action cross-entropy + waypoint L2 + alpha_4 switch loss (+ optional value warm start).
Every epoch: validation on held-out episodes (open-loop L2 / collision at 1/2/3 s, action accuracy,
per-expert load, routing entropy), `RUN_DIR/checkpoints/last.pt` (every `checkpoint.interval_epochs`),
and `best.pt` by validation loss. Config schema: trainers/config/schema.py (BCConfig).
`train.epochs` is the total number of epochs of the run: a resume continues up to it. Ctrl-C stops
after the current step and writes `last.pt`, from which a resume continues exactly.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

if __package__ in (None, ""):  # `python trainers/bc.py` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from expertad.contract import ACTION_NAMES  # noqa: E402
from expertad.functional import expert_load  # noqa: E402
from policies import make_actor_critic_from_config, model_of, obs_shapes_of_config, policy_meta  # noqa: E402
from policies.checkpoint import CheckpointError, get_rng_state, load_checkpoint, save_checkpoint, set_rng_state  # noqa: E402
from policies.models import model_config  # noqa: E402
from trainers.common.cli import resolve_run_dir, run_trainer  # noqa: E402
from trainers.common.logging import Timer, close_logger, make_logger  # noqa: E402
from trainers.common.seeding import seed_everything  # noqa: E402
from trainers.common.threads import keeping_thread_count  # noqa: E402
from trainers.config import validate_config  # noqa: E402
from trainers.imitation.closed_loop import append_check, check_epochs, closed_loop_check  # noqa: E402
from trainers.imitation.dagger import dagger_rollouts, load_part, save_part  # noqa: E402
from trainers.imitation.data import data_obs_shapes, epoch_batches, make_bc_data  # noqa: E402
from trainers.imitation.step import bc_step  # noqa: E402
from trainers.imitation.validation import validate_open_loop  # noqa: E402
from trainers.objectives.bc import action_class_weights, loss_weights  # noqa: E402


def train(cfg: DictConfig) -> dict:
    """The whole BC run; returns the last validation metrics (and `interrupted`). Runs on
    `cfg.num_threads` torch threads (0: as set) and leaves the caller's thread count as it was."""
    validate_config(cfg, "bc")
    with keeping_thread_count(int(cfg.num_threads)):
        return _train(cfg)


def _train(cfg: DictConfig) -> dict:
    run_dir = resolve_run_dir(cfg)
    ckpt_dir = run_dir / "checkpoints"
    # observation sizes: those cfg.model sets, else the data's (e.g. agents with the turn intent)
    mcfg = model_config(cfg.model, default_obs_shapes=data_obs_shapes(cfg))
    obs_shapes = obs_shapes_of_config(mcfg)
    resume_from = None
    if cfg.resume:  # check the checkpoint before loading any data
        resume_from = load_checkpoint(ckpt_dir / "last.pt", model_kind=mcfg.kind, kind="bc")
        if resume_from[1]["model_cfg"] != mcfg.to_dict():
            diff = sorted(k for k, v in mcfg.to_dict().items() if resume_from[1]["model_cfg"].get(k) != v)
            raise CheckpointError(f"{ckpt_dir / 'last.pt'}: model_cfg differs from the config in {diff}")

    train_data, val, manifest = make_bc_data(cfg, obs_shapes)
    seed_everything(int(cfg.seed))
    actor, _critic = make_actor_critic_from_config(mcfg.to_dict(), obs_shapes)
    model = model_of(actor)
    optimizer = torch.optim.AdamW(model.parameters(), lr=float(cfg.optim.lr), weight_decay=float(cfg.optim.weight_decay),
                                  fused=True)  # one kernel for all parameters (trainers/rl/learner.py make_optimizer)
    weights = loss_weights(cfg.loss)
    # per-class weights of the action CE from the logged data (fixed through DAgger; None = unweighted)
    class_weights = action_class_weights(train_data.actions(), mcfg.num_actions, str(cfg.loss.action_weighting),
                                         float(cfg.loss.action_weighting_power))
    if class_weights is not None:
        print("[bc] action class weights (" + ", ".join(f"{n} {w:.2f}" for n, w in
                                                      zip(ACTION_NAMES, class_weights.tolist())) + ")")
    counters = {"epoch": 0, "step_in_epoch": 0, "global_step": 0, "dagger_round": 0, "best_val_loss": math.inf,
                "dagger_checks": 0, "best_check_score": -math.inf}
    dagger_dir = run_dir / "dagger"

    if resume_from is not None:
        tensors, meta = resume_from
        model.load_state_dict(tensors["model"])
        optimizer.load_state_dict(tensors["optimizer"])
        counters.update(meta["counters"])
        for r in range(int(counters["dagger_round"])):  # the aggregate as it was
            part = load_part(dagger_dir / f"round_{r}.pt")
            for _ in range(int(cfg.dagger.repeat)):
                train_data.add(part)
        set_rng_state(tensors["rng"])
        print(f"[bc] resumed {ckpt_dir / 'last.pt'} at epoch {counters['epoch']} step {counters['step_in_epoch']}")

    logger = make_logger(cfg.logger, run_dir)
    config_plain = OmegaConf.to_container(cfg, resolve=True)
    config_plain["run_dir"] = str(run_dir)

    def save(name: str, rng_state, interrupted: bool = False, training_state: bool = True) -> None:
        """A checkpoint in ckpt_dir; `training_state=False` keeps the weights only (the closed-loop
        check files: a third of the size, nothing resumes from them)."""
        meta = policy_meta(actor, kind="bc", config=config_plain,
                           counters={**counters, "interrupted": interrupted,
                                     "best_val_loss": float(counters["best_val_loss"])})
        meta["dataset"] = {k: manifest.get(k) for k in ("episodes", "transitions", "demonstrator")}
        if class_weights is not None:
            meta["action_class_weights"] = class_weights.tolist()
        tensors = {"model": model.state_dict()}
        if training_state:
            tensors.update(optimizer=optimizer.state_dict(), rng=rng_state)
        save_checkpoint(ckpt_dir / name, tensors, meta)

    bc_epochs, rounds = int(cfg.train.epochs), int(cfg.dagger.rounds)
    total_epochs = bc_epochs + rounds * int(cfg.dagger.epochs)
    timer = Timer()
    val_metrics: dict = {}
    rng_before_step = get_rng_state()
    checks_due = check_epochs(bc_epochs, rounds, int(cfg.dagger.epochs)) if rounds and cfg.dagger.eval_episodes else []
    checks_file = dagger_dir / "closed_loop.jsonl"

    def run_due_checks() -> None:
        """Closed-loop checks whose epoch has been reached (trainers/imitation/closed_loop.py); with
        them best.pt is the checked policy with the highest driving score (ties: the later one)."""
        while counters["dagger_checks"] < len(checks_due) and counters["epoch"] >= checks_due[counters["dagger_checks"]]:
            k = int(counters["dagger_checks"])
            name = f"dagger_check_{k}.pt"
            save(name, get_rng_state(), training_state=False)
            with timer.section("closed_loop"):
                res = closed_loop_check(ckpt_dir / name, list(cfg.dagger.eval_scenarios or cfg.dagger.scenarios),
                                        int(cfg.dagger.eval_episodes), int(cfg.dagger.eval_seed),
                                        int(cfg.dagger.eval_workers))
            score = res["driving_score"]
            best = score >= counters["best_check_score"]
            append_check(checks_file, {"check": k, "dagger_rounds": int(counters["dagger_round"]),
                                       "epoch": int(counters["epoch"]), "best": best, **res})
            counters["dagger_checks"] = k + 1
            if best:
                counters["best_check_score"] = score
                save("best.pt", get_rng_state())
            save("last.pt", get_rng_state())  # a resume knows this check is done
            print(f"[bc] closed-loop check {k} (after {counters['dagger_round']} DAgger rounds, {res['episodes']} "
                  f"episodes): DS {score:.3f} collisions {res['collision_rate']:.1%} success "
                  f"{res['success_rate']:.1%}" + (" (best -> best.pt)" if best else ""))
            if logger is not None:
                for key in ("driving_score", "collision_rate", "success_rate", "route_completion", "mean_return"):
                    logger.log_scalar(f"dagger/eval_{key}", float(res[key]), step=k)

    model.train()
    try:
        while counters["epoch"] < total_epochs:
            run_due_checks()  # those due after the previous epoch (or before a resumed one)
            epoch = int(counters["epoch"])
            # DAgger round r runs before the first epoch that trains on its aggregate.
            r = int(counters["dagger_round"])
            if r < rounds and epoch >= bc_epochs + r * int(cfg.dagger.epochs) and counters["step_in_epoch"] == 0:
                with timer.section("dagger"):
                    part, stats = dagger_rollouts(actor, list(cfg.dagger.scenarios), int(cfg.dagger.episodes),
                                                  int(cfg.dagger.seed) + 100_000 * r, int(cfg.dagger.max_steps),
                                                  float(cfg.loss.gamma), first_episode_id=10_000_000 * (r + 1),
                                                  backend=str(cfg.dagger.backend), workers=int(cfg.dagger.workers),
                                                  ray_address=str(cfg.dagger.ray_address or ""),
                                                  demonstrator=str(cfg.dagger.demonstrator))
                save_part(part, dagger_dir / f"round_{r}.pt")
                for _ in range(int(cfg.dagger.repeat)):  # oversampling of the learner-visited states
                    train_data.add(part)
                counters["dagger_round"] = r + 1
                # The aggregate changed: best.pt tracks the best validation loss since this round (the
                # held-out logged episodes cannot see the closed-loop gain, so the pre-DAgger model
                # would otherwise stay "best" for good).
                counters["best_val_loss"] = math.inf
                print(f"[bc] DAgger round {r}: {stats['transitions']} labelled states, learner collision rate "
                      f"{stats['collision_rate']:.1%}, agreement with the demonstrator {stats['expert_agreement']:.1%}")
                if logger is not None:
                    for k, v in stats.items():
                        logger.log_scalar(f"dagger/{k}", float(v), step=r)

            batches = epoch_batches(len(train_data), int(cfg.train.batch_size), int(cfg.seed), epoch)
            sums, seen = {}, 0
            bar = tqdm(total=len(batches), initial=int(counters["step_in_epoch"]), desc=f"epoch {epoch + 1}/{total_epochs}",
                       disable=None if cfg.logger.progress_bar else True, leave=False)  # None: only on a terminal
            for idx in batches[int(counters["step_in_epoch"]):]:
                rng_before_step = get_rng_state()
                with timer.section("data"):
                    batch = train_data[idx]
                with timer.section("train"):
                    out, parts = bc_step(actor, model, batch, weights, optimizer, float(cfg.optim.max_grad_norm),
                                         class_weights)
                counters["step_in_epoch"] += 1
                counters["global_step"] += 1
                rng_before_step = get_rng_state()
                b = idx.numel()
                for k, v in parts.items():
                    sums[k] = sums.get(k, 0.0) + float(v) * b
                if "expert_mask" in out.keys():
                    load = out["expert_mask"].detach().float().sum(0)
                    sums["_load"] = sums.get("_load", 0) + load
                    sums["routing_entropy"] = sums.get("routing_entropy", 0.0) + float(out["routing_entropy"].sum())
                seen += b
                bar.update()
                bar.set_postfix(loss=f"{float(parts['loss']):.3f}", ce=f"{float(parts['ce']):.3f}")
            bar.close()

            with timer.section("validation"):
                val_metrics = validate_open_loop(actor, val, max(256, int(cfg.train.batch_size)), weights, class_weights)
            counters["epoch"] = epoch + 1
            counters["step_in_epoch"] = 0
            # with closed-loop checks, best.pt follows them once the first one has run
            improved = val_metrics["loss"] < counters["best_val_loss"] and counters["dagger_checks"] == 0
            if improved:
                counters["best_val_loss"] = float(val_metrics["loss"])
            with timer.section("checkpoint"):
                if counters["epoch"] % int(cfg.checkpoint.interval_epochs) == 0 or counters["epoch"] == total_epochs:
                    save("last.pt", rng_before_step)
                if improved:
                    save("best.pt", rng_before_step)
            if logger is not None:
                step = int(counters["epoch"])
                if seen:
                    load = sums.pop("_load", None)
                    for k, v in sums.items():
                        logger.log_scalar(f"train/{k}", v / seen, step=step)
                    if load is not None:  # the epoch's routing counts as shares summing to 1
                        for i, v in enumerate(expert_load(load[None]).tolist()):
                            logger.log_scalar(f"train/expert_load_{i}", v, step=step)
                for k, v in val_metrics.items():
                    logger.log_scalar(f"val/{k}", float(v), step=step)
                for k, v in timer.pop().items():
                    logger.log_scalar(f"time/{k}", v, step=step)
            print(f"[bc] epoch {counters['epoch']}/{total_epochs}: val loss {val_metrics['loss']:.4f} "
                  f"acc {val_metrics['action_accuracy']:.3f} L2 {val_metrics.get('l2_mean', float('nan')):.2f} m "
                  f"coll@3s {val_metrics.get('collision_3s', float('nan')):.3f}" + (" (best)" if improved else ""))
        run_due_checks()  # after the last epoch (and on a resume of a run interrupted during its last check)
    except KeyboardInterrupt:
        # The model and optimiser hold the state after `step_in_epoch` completed steps, and
        # rng_before_step the RNG state at the start of the next one, so a resume is exact.
        save("last.pt", rng_before_step, interrupted=True)
        print(f"[bc] interrupted: wrote {ckpt_dir / 'last.pt'} (epoch {counters['epoch']}, "
              f"step {counters['step_in_epoch']}); continue with resume=true")
        return {**val_metrics, "interrupted": True}
    finally:
        close_logger(logger)
    if total_epochs == 0 or not val_metrics:  # nothing left to train: report the current model
        val_metrics = validate_open_loop(actor, val, max(256, int(cfg.train.batch_size)), weights, class_weights)
        if not (ckpt_dir / "last.pt").exists():
            save("last.pt", get_rng_state())
    return {**val_metrics, "interrupted": False}


def _result(cfg: DictConfig) -> float:
    return float(train(cfg).get("loss", float("nan")))  # Hydra sweepers read the return value


main = run_trainer(_result, config_name="bc", trainer="bc", prog="bc.py")

if __name__ == "__main__":
    main()
