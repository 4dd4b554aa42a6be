"""PPO fine-tuning: the loss, the schedules, config validation and the trainer end to end."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torchrl.modules import MaskedCategorical, ProbabilisticActor

from policies import ACTOR_VALUE_KEY
from trainers.objectives.ppo import ExpertPPOLoss, categorical_kl, total_loss, value_from_actor_output

N_EXPERTS, TOP_K, N_ACTIONS, OBS = 4, 2, 5, 6


class TinyRouted(nn.Module):
    """A stand-in for Expert-ADS: a router picks TOP_K of N_EXPERTS linear experts per sample and
    writes the same routing outputs the real model does (docs/CONTRACTS.md)."""

    def __init__(self):
        super().__init__()
        self.router = nn.Linear(OBS, N_EXPERTS)
        self.experts = nn.ModuleList(nn.Linear(OBS, 16) for _ in range(N_EXPERTS))
        self.policy = nn.Linear(16, N_ACTIONS)
        self.value = nn.Linear(16, 1)

    def forward(self, obs, action_mask):
        probs = self.router(obs).softmax(-1)  # [B, E]
        top = probs.topk(TOP_K, dim=-1).indices
        mask = torch.zeros_like(probs).scatter(-1, top, 1.0)
        weights = probs * mask
        hidden = sum(weights[..., i : i + 1] * torch.tanh(e(obs)) for i, e in enumerate(self.experts))
        logits = self.policy(hidden).masked_fill(~action_mask, -1e9)
        return logits, self.value(hidden), probs, mask


def make_tiny_actor():
    module = TensorDictModule(
        TinyRouted(),
        in_keys=["obs", "action_mask"],
        out_keys=["logits", ACTOR_VALUE_KEY, "router_probs", "expert_mask"],
    )
    return ProbabilisticActor(
        module,
        in_keys={"logits": "logits", "mask": "action_mask"},
        out_keys=["action"],
        distribution_class=MaskedCategorical,
        return_log_prob=True,
        log_prob_key="action_log_prob",
        default_interaction_type=InteractionType.RANDOM,
    )


def random_batch(actor, n=32, seed=0):
    gen = torch.Generator().manual_seed(seed)
    mask = torch.ones(n, N_ACTIONS, dtype=torch.bool)
    mask[: n // 2, 0] = False  # some actions unavailable
    td = TensorDict({"obs": torch.randn(n, OBS, generator=gen), "action_mask": mask}, batch_size=[n])
    with torch.no_grad():
        actor(td)
    td["advantage"] = torch.randn(n, 1, generator=gen)
    td["value_target"] = torch.randn(n, 1, generator=gen)
    return td


def make_loss(actor, **kw):
    kw.setdefault("switch_coeff", 0.5)
    return ExpertPPOLoss(actor, value_from_actor_output(), clip_epsilon=0.2, entropy_coeff=0.01, **kw)


def test_switch_loss_is_in_the_total_and_its_gradient_reaches_the_router():
    torch.manual_seed(0)
    actor = make_tiny_actor()
    loss = make_loss(actor)
    out = loss(random_batch(actor))
    assert {"loss_objective", "loss_critic", "loss_entropy", "loss_switch"} <= set(out.keys())
    assert torch.allclose(out["loss_switch"], 0.5 * out["switch_loss"])
    assert out["expert_load"].shape == (N_EXPERTS,)
    # Only the switch term: the router gets a gradient from it (f is a count, P carries it).
    router = actor.module[0].module.router
    actor.zero_grad()
    out["loss_switch"].backward()
    assert router.weight.grad is not None and router.weight.grad.abs().sum() > 0
    # And it is part of the total the trainer minimises.
    out = loss(random_batch(actor))
    total = total_loss(out)
    expected = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"] + out["loss_switch"]
    assert torch.allclose(total, expected)


def test_value_std_puts_the_critic_loss_in_normalised_units():
    """With value_std (PopArt sigma) the critic term is the plain one divided by sigma^2; the other
    terms are untouched."""
    torch.manual_seed(0)
    actor = make_tiny_actor()
    batch = random_batch(actor)
    plain = make_loss(actor)(batch.clone())
    scaled = make_loss(actor, value_std=lambda: torch.tensor(4.0))(batch.clone())
    torch.testing.assert_close(scaled["loss_critic"], plain["loss_critic"] / 16.0)
    torch.testing.assert_close(scaled["loss_objective"], plain["loss_objective"])


def test_value_normalisation_statistics_follow_the_value_targets(tmp_path):
    """loss.value_norm: the fine-tune moves the value head's PopArt statistics off their initial
    (mu 0, sigma 1) toward the returns; value_norm=false leaves them as they were."""
    from trainers.ppo_finetune import train

    init = tmp_path / "bc.pt"
    write_bc_checkpoint(init)
    train(make_cfg(tmp_path / "on", f"init={init}"))
    on = model_tensors(tmp_path / "on" / "checkpoints" / "last.pt")
    assert int(on["value.target_updates"]) == 2 and float(on["value.target_mean"]) != 0.0
    train(make_cfg(tmp_path / "off", f"init={init}", "loss.value_norm=false"))
    off = model_tensors(tmp_path / "off" / "checkpoints" / "last.pt")
    assert int(off["value.target_updates"]) == 0 and float(off["value.target_mean"]) == 0.0


def test_switch_loss_comes_from_the_loss_own_forward(monkeypatch):
    """The routing outputs stored in the collected batch are detached; the loss must use the
    fresh ones from its own (single) actor pass."""
    torch.manual_seed(0)
    actor = make_tiny_actor()
    loss = make_loss(actor)
    batch = random_batch(actor)
    calls = []
    core = actor.module[0].module
    original = core.forward
    monkeypatch.setattr(core, "forward", lambda *a: calls.append(1) or original(*a))
    out = loss(batch)
    assert len(calls) == 1  # one model pass gives logits, value and routing
    assert out["loss_switch"].requires_grad


def test_kl_anchor_zero_at_init_and_positive_after_drift():
    torch.manual_seed(0)
    actor = make_tiny_actor()
    batch = random_batch(actor)
    batch["bc_logits"] = batch["logits"].clone()
    loss = make_loss(actor, kl_bc_coeff=1.0)
    out = loss(batch)
    assert out["kl_bc"].abs() < 1e-6
    with torch.no_grad():
        actor.module[0].module.policy.bias.add_(torch.tensor([0.0, 2.0, 0.0, -1.0, 0.0]))
    out = loss(batch)
    assert out["kl_bc"] > 1e-3 and torch.allclose(out["loss_kl_bc"], out["kl_bc"])
    loss.kl_bc_coeff.fill_(0.25)
    assert torch.allclose(loss(batch)["loss_kl_bc"], 0.25 * out["kl_bc"])


def test_kl_anchor_without_bc_logits_is_a_clear_error():
    actor = make_tiny_actor()
    with pytest.raises(KeyError, match="bc_logits"):
        make_loss(actor, kl_bc_coeff=0.1)(random_batch(actor))


def test_teacher_term_is_the_cross_entropy_to_the_labels_on_available_actions():
    torch.manual_seed(0)
    actor = make_tiny_actor()
    batch = random_batch(actor)
    labels = torch.randint(0, N_ACTIONS, (batch.shape[0],))
    labels[0] = 0  # row 0 masks action 0 (random_batch): this label must be left out
    batch["expert_action"] = labels
    loss = make_loss(actor, teacher_coeff=0.5)
    out = loss(batch)
    logits = batch["logits"]  # the collected logits: same weights, same inputs as the loss's pass
    keep = batch["action_mask"].gather(-1, labels[:, None]).squeeze(-1)
    assert not keep[0] and keep.sum() < batch.shape[0]
    expected = torch.nn.functional.cross_entropy(logits[keep], labels[keep])
    assert torch.isfinite(out["teacher_ce"]) and torch.allclose(out["teacher_ce"], expected, atol=1e-5)
    assert torch.allclose(out["loss_teacher"], 0.5 * expected, atol=1e-5)
    agreement = (logits[keep].argmax(-1) == labels[keep]).float().mean()
    assert torch.allclose(out["teacher_agreement"], agreement)
    # its gradient moves the policy towards the teacher: one step on it alone lowers the CE
    opt = torch.optim.SGD(actor.parameters(), lr=0.5)
    opt.zero_grad()
    out["loss_teacher"].backward()
    opt.step()
    assert loss(batch)["teacher_ce"] < out["teacher_ce"]
    # the trainer optimises total_loss: the term is part of it
    assert torch.allclose(total_loss(out) - total_loss(out.exclude("loss_teacher")), out["loss_teacher"], atol=1e-6)


def test_teacher_term_without_labels_is_a_clear_error_and_off_by_default():
    actor = make_tiny_actor()
    with pytest.raises(KeyError, match="expert_action"):
        make_loss(actor, teacher_coeff=0.1)(random_batch(actor))
    assert "loss_teacher" not in make_loss(actor)(random_batch(actor)).keys()


def test_categorical_kl_handles_masked_actions():
    p = torch.tensor([[0.0, 1.0, -1e9], [1.0, 1.0, float("-inf")]])
    q = torch.tensor([[1.0, 0.0, -1e9], [1.0, 1.0, float("-inf")]])
    kl = categorical_kl(p, q)
    assert torch.isfinite(kl).all() and kl[0] > 0 and kl[1].abs() < 1e-7


def test_dense_model_gets_no_switch_term():
    module = TensorDictModule(nn.Linear(OBS, N_ACTIONS), in_keys=["obs"], out_keys=["logits"])
    value = TensorDictModule(nn.Linear(OBS, 1), in_keys=["obs"], out_keys=["state_value"])
    actor = ProbabilisticActor(module, in_keys={"logits": "logits", "mask": "action_mask"}, out_keys=["action"],
                               distribution_class=MaskedCategorical, return_log_prob=True,
                               log_prob_key="action_log_prob")
    loss = ExpertPPOLoss(actor, value, switch_coeff=0.5)
    out = loss(random_batch(actor))
    assert "loss_switch" not in out.keys()


# ============================================================================================
# The trainer end to end (tiny model, tiny batches, short episodes; in-process collector)

import functools  # noqa: E402
from pathlib import Path  # noqa: E402

from torchrl.envs import Transform  # noqa: E402

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")
TINY_MODEL = {"kind": "expert", "d_model": 16, "heads": 2, "tau": 8, "planner_hidden": 32, "bev_hidden": 4,
              "top_k": 2}
FPB = 16


def make_cfg(run_dir, *overrides):
    from trainers.common.cli import compose_config

    base = [
        f"run_dir={run_dir}",
        "model.d_model=16", "model.heads=2", "model.tau=8", "model.planner_hidden=32", "model.bev_hidden=4",
        "model.top_k=2",
        f"train.total_frames={2 * FPB}", "train.warmup_frames=0", f"train.actor_ramp_frames={FPB}",
        f"collector.frames_per_batch={FPB}", "collector.asynchronous=false", "collector.envs_per_worker=1",
        "optim.mini_batch_size=8", "optim.num_epochs=2",
        "logger.eval_interval_frames=0", "logger.progress_bar=false", "logger.eval_episodes=1",
        f"checkpoint.interval_frames={FPB}",
        "+env.overrides.vehicles_count=8", "+env.overrides.duration=8",
    ]
    return compose_config("ppo_finetune", base + list(overrides))


def write_bc_checkpoint(path, obs_shapes=None):
    from policies import make_actor_critic_from_config, save_policy
    from expertad.contract import DEFAULT_OBS_SHAPES

    torch.manual_seed(123)
    actor, _ = make_actor_critic_from_config(TINY_MODEL, obs_shapes or DEFAULT_OBS_SHAPES)
    save_policy(path, actor, kind="bc", counters={"epochs": 1}, config={"note": "test"})
    return actor


def model_tensors(path):
    from policies.checkpoint import load_checkpoint

    return load_checkpoint(path)[0]["model"]


def test_two_iterations_end_to_end(tmp_path):
    from policies.checkpoint import load_checkpoint
    from trainers.ppo_finetune import train

    init = tmp_path / "bc.pt"
    write_bc_checkpoint(init)
    cfg = make_cfg(tmp_path / "run", f"init={init}", f"logger.eval_interval_frames={2 * FPB}",
                   "logger.eval_at_start=false", "loss.kl_bc_coeff=0.1")
    summary = train(cfg)
    assert summary["counters"]["frames"] == 2 * FPB and summary["counters"]["iterations"] == 2
    tensors, meta = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt", kind="ppo")
    assert {"model", "optim", "rng"} <= set(tensors) and meta["model_kind"] == "expert"
    _, best_meta = load_checkpoint(tmp_path / "run" / "checkpoints" / "best.pt", kind="ppo")
    assert best_meta["counters"]["frames"] == 2 * FPB
    metrics = summary["last_metrics"]
    for key in ("train/approx_kl", "train/clip_fraction", "train/explained_variance", "train/entropy",
                "train/switch", "train/loss", "train/routing_entropy", "train/explained_variance_rollout", "train/expert_load_0", "train/kl_bc",
                "train/env_reward_per_step", "train/collision_penalty_per_step", "time/fps", "eval/driving_score"):
        assert key in metrics, key
    scalars = tmp_path / "run" / "logs" / "ppo_finetune" / "scalars"
    assert (scalars / "train" / "approx_kl.csv").exists() and (scalars / "eval" / "driving_score.csv").exists()


def test_teacher_labels_reach_the_update_end_to_end(tmp_path):
    from trainers.ppo_finetune import train

    init = tmp_path / "bc.pt"
    write_bc_checkpoint(init)
    cfg = make_cfg(tmp_path / "run", f"init={init}", "loss.teacher_coeff=0.5", "loss.teacher_decay_frames=64",
                   "env.teacher=rule")
    metrics = train(cfg)["last_metrics"]
    assert 0.0 <= metrics["train/teacher_agreement"] <= 1.0 and metrics["train/teacher_ce"] > 0
    # second batch at frame 16 of a 64-frame decay after no warm-up: 0.5 * (1 - 16 / 64)
    assert metrics["train/teacher_coeff"] == pytest.approx(0.375)
    assert metrics["train/loss_teacher"] > 0


def test_actor_frozen_during_critic_warmup(tmp_path):
    from trainers.ppo_finetune import train

    init = tmp_path / "bc.pt"
    write_bc_checkpoint(init)
    before = model_tensors(init)
    train(make_cfg(tmp_path / "run", f"init={init}", "train.warmup_frames=1000"))
    after = model_tensors(tmp_path / "run" / "checkpoints" / "last.pt")
    changed = [k for k in before if not torch.equal(before[k], after[k])]
    assert changed, "the critic learned nothing during the warm-up"
    assert all(k.startswith("value.") for k in changed), f"non-critic parameters changed: {changed}"


def test_resume_repeats_an_uninterrupted_run(tmp_path):
    from policies.checkpoint import load_checkpoint
    from trainers.ppo_finetune import train

    extra = ["collector.reset_at_each_iter=true", "loss.entropy_coeff=0.01"]
    train(make_cfg(tmp_path / "straight", f"train.total_frames={3 * FPB}", *extra))
    train(make_cfg(tmp_path / "resumed", f"train.total_frames={2 * FPB}", *extra))
    summary = train(make_cfg(tmp_path / "resumed", f"train.total_frames={3 * FPB}", *extra))
    assert summary["counters"]["iterations"] == 3
    a, _ = load_checkpoint(tmp_path / "straight" / "checkpoints" / "last.pt")
    b, _ = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])


class _RaiseAfter(Transform):
    """Simulates a simulator crash on the (n+1)-th step."""

    def __init__(self, n: int):
        super().__init__()
        self.n, self.count = n, 0

    def _step(self, tensordict, next_tensordict):
        self.count += 1
        if self.count > self.n:
            raise RuntimeError("simulated simulator crash")
        return next_tensordict


def failing_env_factory(name, *, after, **kwargs):
    from envs.make import env_factory

    env = env_factory(name, **kwargs)
    env.append_transform(_RaiseAfter(after))
    return env


def test_failing_env_stops_training_and_keeps_the_last_checkpoint(tmp_path):
    from policies.checkpoint import load_checkpoint
    from trainers.ppo_finetune import train
    from trainers.rl.learner import EnvironmentFailure

    cfg = make_cfg(tmp_path / "run", f"train.total_frames={4 * FPB}")
    with pytest.raises(EnvironmentFailure, match="simulated simulator crash") as info:
        train(cfg, env_factory=functools.partial(failing_env_factory, after=FPB + 3))
    assert "last checkpoint left intact" in str(info.value)
    ckpt_dir = tmp_path / "run" / "checkpoints"
    _, meta = load_checkpoint(ckpt_dir / "last.pt", kind="ppo")
    assert meta["counters"]["frames"] == FPB  # the iteration before the failure
    assert not [p for p in ckpt_dir.iterdir() if p.suffix == ".tmp"]


def test_an_init_checkpoint_that_reads_the_turn_intent_gets_envs_that_build_it(tmp_path):
    from envs.observation import ObservationConfig
    from policies.checkpoint import load_checkpoint
    from trainers.ppo_finetune import train

    init = tmp_path / "bc.pt"
    write_bc_checkpoint(init, {**ObservationConfig(agent_intent=True).shapes, "action_mask": (5,)})
    summary = train(make_cfg(tmp_path / "run", f"init={init}", f"train.total_frames={FPB}"))
    assert summary["counters"]["frames"] == FPB
    _, meta = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert meta["obs_spec"]["agents"] == [8, 4, 10]


def test_a_rollout_failure_after_a_signal_is_the_interrupt(tmp_path):
    """Ctrl-C reaches the collector's workers too; a worker dying of it (or torchrl wrapping the
    KeyboardInterrupt) before the trainer's own handler raises is the interrupt: final last.pt."""
    import signal

    from envs.exits import interrupt_on_signals
    from policies.checkpoint import load_checkpoint
    from trainers.ppo_finetune import train

    cfg = make_cfg(tmp_path / "run", f"train.total_frames={4 * FPB}")
    with interrupt_on_signals() as seen:
        seen.signum = int(signal.SIGINT)  # as the handler records it; the env's error comes first
        summary = train(cfg, env_factory=functools.partial(failing_env_factory, after=FPB + 3))
    assert summary["interrupted"]
    _, meta = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt", kind="ppo")
    assert meta["counters"]["interrupted"] and meta["counters"]["frames"] == FPB


def _never_called(*args, **kwargs):
    raise AssertionError("an env was started before the config was validated")


@pytest.mark.parametrize("override, message", [
    ("model.top_k=9", "top_k"),
    ("collector.frames_per_batch=0", "collector.frames_per_batch=0"),
    ("collector.frames_per_batch=-4", "collector.frames_per_batch=-4"),
    ("optim.mini_batch_size=64", "optim.mini_batch_size=64"),
    ("env.scenarios=[nowhere]", "unknown scenario"),
    ("loss.clip_epsilon=0", "loss.clip_epsilon"),
    ("env.scenarios=[highway,merge]", "collector.num_workers=1"),
    ("collector.envs_per_worker=0", "collector.envs_per_worker=0"),
    ("collector.envs_per_worker=3", "expected a multiple of collector.envs_per_worker=3"),
    ("env.teacher=oracle", "env.teacher='oracle': expected rule"),
    ("loss.teacher_coeff=-1", "loss.teacher_coeff=-1"),
])
def test_invalid_config_rejected_before_any_env(tmp_path, override, message):
    from trainers.ppo_finetune import train
    from trainers.config import ConfigError

    with pytest.raises(ConfigError, match=message):
        train(make_cfg(tmp_path / "run", override), env_factory=_never_called)


def test_collision_penalty_on_exactly_the_crash_step(tmp_path):
    """Through the PPO pipeline's own factories (env fns, collector, actor)."""
    from policies import make_actor_critic_from_config
    from expertad.contract import DEFAULT_OBS_SHAPES
    from trainers.rl.diagnostics import episode_stats
    from trainers.rl.envs import make_env_fns
    from trainers.rl.learner import make_collector

    coef = 2.5
    cfg = make_cfg(tmp_path / "run", f"env.collision_penalty={coef}", "+env.overrides.vehicles_density=3",
                   "collector.frames_per_batch=48")
    torch.manual_seed(0)
    actor, _ = make_actor_critic_from_config(TINY_MODEL, DEFAULT_OBS_SHAPES)
    collector = make_collector(cfg, make_env_fns(cfg), actor, total_frames=48 * 4)
    crashes = 0
    try:
        for data in collector:
            nxt = data["next"]
            penalty, reward, env_reward = (nxt[k].reshape(-1) for k in ("collision_penalty", "reward", "env_reward"))
            new_crash = nxt["crashed"].reshape(-1) & ~data["crashed"].reshape(-1)
            assert torch.equal(penalty, torch.where(new_crash, -coef, 0.0))
            assert torch.allclose(reward, env_reward + penalty)
            # every crash ends its episode, and a crash step is exactly where the penalty is
            assert bool(nxt["done"].reshape(-1)[new_crash].all())
            stats = episode_stats(data)
            assert stats["train/crashes"] == float(new_crash.sum())
            crashes += int(new_crash.sum())
            if crashes >= 2:
                break
    finally:
        collector.shutdown()
    assert crashes >= 1, "no crash happened; the test did not exercise the penalty"


def test_envs_per_worker_batches_the_slots_of_a_worker(tmp_path):
    """A worker with envs_per_worker=2 steps a SerialEnv of 2 slots; each slot keeps its own scenario
    and seed, and a batch is [2 envs, T steps]."""
    from policies import make_actor_critic_from_config
    from expertad.contract import DEFAULT_OBS_SHAPES
    from trainers.rl.envs import make_env_fns, make_probe_env_fn
    from trainers.rl.learner import make_collector

    cfg = make_cfg(tmp_path / "run", "collector.envs_per_worker=2", "env.scenarios=[highway,highway-dense]")
    fns = make_env_fns(cfg)
    assert len(fns) == 1
    env = fns[0]()
    try:
        assert tuple(env.batch_size) == (2,)
        td = env.reset()
        # slot 0 drives highway (4 lanes), slot 1 highway-dense (more lanes): different lane maps
        assert not torch.equal(td["map"][0], td["map"][1])
    finally:
        env.close()
    probe = make_probe_env_fn(cfg)()
    assert tuple(probe.batch_size) == ()
    probe.close()
    torch.manual_seed(0)
    actor, _ = make_actor_critic_from_config(TINY_MODEL, DEFAULT_OBS_SHAPES)
    collector = make_collector(cfg, fns, actor, total_frames=FPB)
    try:
        data = next(iter(collector))
    finally:
        collector.shutdown()
    assert tuple(data.batch_size) == (2, FPB // 2)
    # the policy ran on both slots at every step
    assert data["action_log_prob"].shape == (2, FPB // 2)


def test_two_iterations_with_batched_envs(tmp_path):
    from trainers.ppo_finetune import train

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        summary = train(make_cfg(tmp_path / "run", "collector.envs_per_worker=2"))
        # the in-process collector's SerialEnv.close() raises torch's thread count to all cores
        # (torchrl 0.14); the trainer puts it back, so what runs next keeps 1 thread
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    assert summary["counters"]["frames"] == 2 * FPB and summary["counters"]["iterations"] == 2
    assert "train/approx_kl" in summary["last_metrics"]


@pytest.mark.parametrize("trunk_grad", [True, False])
def test_value_trunk_grad_switch(trunk_grad):
    """With the switch off, a value loss reaches the value head only; the outputs are unchanged."""
    from policies import make_actor_critic_from_config, model_of
    from expertad.contract import DEFAULT_OBS_SHAPES

    torch.manual_seed(0)
    actor, critic = make_actor_critic_from_config(TINY_MODEL, DEFAULT_OBS_SHAPES)
    model = model_of(actor).set_router_noise(False)
    from _model_obs import random_obs

    batch = random_obs((6,))
    before = critic(batch.clone())["state_value"]
    model.set_value_trunk_grad(trunk_grad)
    value = critic(batch.clone())["state_value"]
    assert torch.equal(before, value)
    value.pow(2).mean().backward()
    head = [p for n, p in model.named_parameters() if n.startswith("value.")]
    trunk = [p for n, p in model.named_parameters() if not n.startswith("value.")]
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in head)
    reached = [p for p in trunk if p.grad is not None and p.grad.abs().sum() > 0]
    assert bool(reached) == trunk_grad


def test_rollout_explained_variance():
    from trainers.rl.diagnostics import rollout_explained_variance

    targets = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert rollout_explained_variance(targets.clone(), targets) == 1.0
    assert rollout_explained_variance(torch.full((4,), 2.5), targets) == 0.0  # the mean explains nothing
    assert abs(rollout_explained_variance(targets + torch.tensor([0.5, -0.5, 0.5, -0.5]), targets) - 0.8) < 1e-9
    assert rollout_explained_variance(torch.zeros(3), torch.ones(3)) != rollout_explained_variance(torch.zeros(3), torch.ones(3))  # NaN


def test_shutdown_collector_keeps_the_thread_count():
    from trainers.rl.learner import shutdown_collector

    class RaisesThreads:  # what torchrl 0.14's multi-process collectors do in shutdown()
        def shutdown(self):
            torch.set_num_threads(torch.get_num_threads() + 1)

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        shutdown_collector(RaisesThreads())
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


def test_lane_shaping_reaches_the_training_envs(tmp_path):
    """env.lane_shaping > 0 builds every training slot with the exit lane shaping (its keys appear);
    0 leaves the envs' keys as they were."""
    from trainers.rl.envs import make_probe_env_fn

    shaped = make_probe_env_fn(make_cfg(tmp_path / "a", "env.scenarios=[exit]", "env.lane_shaping=0.5"))()
    plain = make_probe_env_fn(make_cfg(tmp_path / "b", "env.scenarios=[exit]"))()
    try:
        assert "lane_shaping" in shaped.observation_spec.keys() and "lanes_to_goal" in shaped.reset().keys()
        assert "lane_shaping" not in plain.observation_spec.keys()
    finally:
        shaped.close()
        plain.close()


def test_a_repeated_scenario_weights_the_slots_and_is_checked_once(tmp_path, monkeypatch):
    """env.scenarios=[highway, merge, merge, merge]: 3 of 4 slots drive merge; the periodic check
    evaluates each scenario once, in the listed order."""
    import trainers.rl.loop as loop
    from trainers.rl.envs import _env_slot_fns

    cfg = make_cfg(tmp_path / "run", "collector.num_workers=1", "collector.envs_per_worker=4",
                   "env.scenarios=[highway,merge,merge,merge]")
    assert [fn.args[0] for fn in _env_slot_fns(cfg, None, None)] == ["highway", "merge", "merge", "merge"]
    seen = {}

    def fake_evaluate(policies, scenarios, *args, **kwargs):
        seen["scenarios"] = list(scenarios)
        return {"policies": {policies[0].label: {"overall": {"driving_score": 1.0}}}}

    monkeypatch.setattr(loop, "evaluate_policies", fake_evaluate)
    loop.evaluate_checkpoint(tmp_path / "x.pt", "x", cfg)
    assert seen["scenarios"] == ["highway", "merge"]
