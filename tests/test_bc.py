"""Behaviour cloning: learning, checkpoints, exact resume, DAgger, CLI and the early errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import trainers.bc as bc
import trainers.imitation.step as bc_step_module
from envs.dataset import DatasetError
from policies import load_policy
from trainers.common.cli import compose_config
from trainers.imitation.dagger import load_part
from trainers.imitation.data import epoch_batches
from trainers.imitation.validation import validate_open_loop
from trainers.objectives.bc import action_class_weights, bc_loss, bc_view, returns_to_go
from policies.checkpoint import CheckpointError, load_checkpoint
from trainers.evaluation.open_loop import OpenLoopMetrics, planned_collisions

ROOT = Path(__file__).resolve().parents[1]
TINY = ["model.d_model=16", "model.heads=2", "model.tau=8", "model.planner_hidden=32", "model.bev_hidden=4",
        "logger.progress_bar=false", "logger.backend=csv", "num_threads=1"]
TINY_DENSE = ["model.d_model=16", "model.heads=2", "model.tau=8", "model.planner_hidden=32", "model.bev_hidden=4",
              "logger.progress_bar=false", "num_threads=1"]


def make_cfg(*overrides):
    return compose_config("bc", overrides)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    """2 highway + 2 merge demonstrator episodes (~90 transitions)."""
    from envs.collect import collect

    out = tmp_path_factory.mktemp("data") / "tiny"
    collect(["highway", "merge"], episodes=2, seed=0, out=str(out), progress=False)
    return out


def test_returns_to_go_restart_at_episode_boundaries():
    r = torch.tensor([1.0, 1.0, 1.0, 2.0, 2.0])
    ep = torch.tensor([0, 0, 0, 1, 1])
    torch.testing.assert_close(returns_to_go(r, ep, 0.5), torch.tensor([1.75, 1.5, 1.0, 3.0, 2.0]))


def test_epoch_batches_depend_only_on_seed_and_epoch():
    a = epoch_batches(10, 4, seed=1, epoch=3)
    b = epoch_batches(10, 4, seed=1, epoch=3)
    c = epoch_batches(10, 4, seed=1, epoch=4)
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    assert not all(torch.equal(x, y) for x, y in zip(a, c))
    assert sorted(torch.cat(a).tolist()) == list(range(10)) and [len(x) for x in a] == [4, 4, 2]


def test_open_loop_metrics():
    wp = torch.tensor([[[5.0, 0.0], [10.0, 0.0], [15.0, 0.0]]])
    future = torch.tensor([[[5.0, 0.0], [10.0, 3.0], [15.0, 4.0]]])
    agents = torch.tensor([[[[50.0, 0.0], [50.0, 0.0], [16.0, 1.0]]]])  # overlaps the ego box only at 3 s
    coll = planned_collisions(wp, agents, torch.ones(1, 1, 3, dtype=torch.bool))
    assert coll.tolist() == [[False, False, True]]
    assert not planned_collisions(wp, agents, torch.zeros(1, 1, 3, dtype=torch.bool)).any()
    m = OpenLoopMetrics()
    m.update({"logits": torch.tensor([[0.0, 1.0, 0.0, 0.0, 0.0]]), "waypoints": wp}, torch.tensor([1]), future,
             torch.tensor([[True, True, False]]), agents, torch.ones(1, 1, 3, dtype=torch.bool))
    res = m.compute()
    assert res["action_accuracy"] == 1.0 and res["l2_1s"] == 0.0 and res["l2_2s"] == 3.0
    assert res["l2_3s"] == 0.0  # masked horizon: no sample, reported as 0 over no counts
    assert res["collision_3s"] == 1.0 and res["collision_1s"] == 0.0


def test_open_loop_metrics_report_the_recall_of_every_logged_action():
    m = OpenLoopMetrics()
    logits = torch.eye(5)[[1, 1, 1, 4]] * 3.0  # argmax IDLE, IDLE, IDLE, SLOWER
    m.update({"logits": logits}, torch.tensor([1, 0, 1, 4]))  # logged IDLE, LANE_LEFT, IDLE, SLOWER
    m.update({"logits": torch.eye(5)[[0]] * 3.0}, torch.tensor([0]))  # a second batch: LANE_LEFT right
    res = m.compute()
    assert res["action_recall_idle"] == 1.0 and res["action_recall_slower"] == 1.0
    assert res["action_recall_lane_left"] == 0.5  # one of two over both batches
    assert "action_recall_faster" not in res and "action_recall_lane_right" not in res  # never logged
    assert res["action_accuracy"] == 4 / 5


def test_action_class_weights_are_inverse_frequency_and_weight_the_cross_entropy():
    actions = torch.tensor([1] * 7 + [0] * 1 + [4] * 2)  # N = 10: IDLE 7, LANE_LEFT 1, SLOWER 2, two absent
    assert action_class_weights(actions, 5, "none") is None
    w = action_class_weights(actions, 5, "balanced")
    expected = torch.tensor([10 / (5 * 2), 10 / (5 * 8), 10 / (5 * 1), 10 / (5 * 1), 10 / (5 * 3)])
    torch.testing.assert_close(w, expected)
    torch.testing.assert_close(action_class_weights(actions, 5, "balanced", power=0.5), expected.sqrt())
    assert torch.equal(action_class_weights(actions, 5, "balanced", power=0.0), torch.ones(5))
    with pytest.raises(ValueError, match=r"loss.action_weighting='inverse'; expected one of \('none', 'balanced'\)"):
        action_class_weights(actions, 5, "inverse")
    # the loss's CE is the weighted mean sum_i w_{a_i} CE_i / sum_i w_{a_i}; the plain CE is logged beside it
    torch.manual_seed(0)
    logits = torch.randn(10, 5)
    out = {"logits": logits, "waypoints": torch.zeros(10, 3, 2)}
    batch = {"action": actions, "future_ego": torch.zeros(10, 3, 2), "future_ego_mask": torch.zeros(10, 3, dtype=torch.bool)}
    per_sample = torch.nn.functional.cross_entropy(logits, actions, reduction="none")
    _, parts = bc_loss(out, batch, {"action": 1.0, "waypoint": 0.0, "switch": 0.0, "value": 0.0}, w)
    torch.testing.assert_close(parts["ce"], (w[actions] * per_sample).sum() / w[actions].sum())
    torch.testing.assert_close(parts["ce_unweighted"], per_sample.mean())
    _, plain = bc_loss(out, batch, {"action": 1.0, "waypoint": 0.0, "switch": 0.0, "value": 0.0})
    torch.testing.assert_close(plain["ce"], per_sample.mean())
    assert "ce_unweighted" not in plain


def test_overfits_a_tiny_dataset(tiny_data, tmp_path):
    # last.pt at the end only (not after each of the 120 epochs: a third of the run's time); the
    # per-epoch checkpoint is exercised by test_resume_equals_uninterrupted
    cfg = make_cfg(f"data.path={tiny_data}", f"run_dir={tmp_path}", "train.epochs=120", "train.batch_size=64",
                   "data.val_fraction=0.5", "optim.lr=5e-3", "loss.waypoint_coeff=0.01",
                   "checkpoint.interval_epochs=120", *TINY)
    res = bc.train(cfg)
    assert res["interrupted"] is False
    actor, _, meta = load_policy(tmp_path / "checkpoints" / "last.pt", model_kind="expert")
    from envs.dataset import load_dataset

    loaded = load_dataset(tiny_data, val_fraction=0.5, seed=0)
    train_view = bc_view(loaded.train, 0.99)
    metrics = validate_open_loop(actor, train_view, 256, {"action": 1.0, "waypoint": 0.1, "switch": 0.0, "value": 0.0})
    assert metrics["action_accuracy"] >= 0.95, metrics
    assert meta["counters"]["epoch"] == 120
    assert (tmp_path / "checkpoints" / "best.pt").is_file()
    assert (tmp_path / "logs" / "bc" / "scalars" / "val" / "action_accuracy.csv").is_file()
    assert (tmp_path / "logs" / "bc" / "scalars" / "val" / "collision_3s.csv").is_file()
    for name in ("pred_ade", "pred_fde", "perc_occ_mae", "pred", "perc"):  # the auxiliary heads' metrics
        assert (tmp_path / "logs" / "bc" / "scalars" / "val" / f"{name}.csv").is_file(), name
    assert metrics["pred_fde"] >= 0 and 0 <= metrics["perc_occ_mae"] <= 1
    assert (tmp_path / "logs" / "bc" / "scalars" / "train" / "expert_load_0.csv").is_file()
    # weights_only=True loads the training checkpoint with plain torch
    raw = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert {"model", "optimizer", "rng"} <= set(raw["tensors"])


def _weights(path):
    tensors, meta = load_checkpoint(path)
    return tensors["model"], tensors["optimizer"], meta


def _assert_same_state(a, b):
    (ma, oa, meta_a), (mb, ob, meta_b) = a, b
    assert ma.keys() == mb.keys()
    for k in ma:
        assert torch.equal(ma[k], mb[k]), k
    for pid, state in oa["state"].items():
        for name, value in state.items():
            assert torch.equal(torch.as_tensor(value), torch.as_tensor(ob["state"][pid][name])), (pid, name)
    for key in ("epoch", "global_step", "best_val_loss"):
        assert meta_a["counters"][key] == meta_b["counters"][key]


def test_resume_equals_uninterrupted(tiny_data, tmp_path, monkeypatch):
    common = [f"data.path={tiny_data}", "train.batch_size=32", *TINY]
    bc.train(make_cfg(*common, f"run_dir={tmp_path / 'full'}", "train.epochs=2"))
    bc.train(make_cfg(*common, f"run_dir={tmp_path / 'split'}", "train.epochs=1"))
    bc.train(make_cfg(*common, f"run_dir={tmp_path / 'split'}", "train.epochs=2", "resume=true"))
    full = _weights(tmp_path / "full" / "checkpoints" / "last.pt")
    _assert_same_state(full, _weights(tmp_path / "split" / "checkpoints" / "last.pt"))

    # Ctrl-C in the middle of an epoch: a final checkpoint, then an exact continuation
    calls = {"n": 0}
    real_loss = bc_step_module.bc_loss

    def interrupting_loss(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 4:  # the second training step of epoch 2 (2 steps an epoch; validation not counted)
            raise KeyboardInterrupt
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(bc_step_module, "bc_loss", interrupting_loss)
    res = bc.train(make_cfg(*common, f"run_dir={tmp_path / 'ctrlc'}", "train.epochs=2"))
    assert res["interrupted"] is True
    meta = load_checkpoint(tmp_path / "ctrlc" / "checkpoints" / "last.pt")[1]
    assert meta["counters"]["interrupted"] and (meta["counters"]["epoch"], meta["counters"]["step_in_epoch"]) == (1, 1)
    monkeypatch.setattr(bc_step_module, "bc_loss", real_loss)
    bc.train(make_cfg(*common, f"run_dir={tmp_path / 'ctrlc'}", "train.epochs=2", "resume=true"))
    _assert_same_state(full, _weights(tmp_path / "ctrlc" / "checkpoints" / "last.pt"))


def test_balanced_action_weighting_trains_on_the_weighted_cross_entropy(tiny_data, tmp_path):
    common = [f"data.path={tiny_data}", "train.batch_size=32", "train.epochs=1", *TINY]
    bc.train(make_cfg(*common, f"run_dir={tmp_path / 'plain'}"))
    bc.train(make_cfg(*common, f"run_dir={tmp_path / 'balanced'}", "loss.action_weighting=balanced"))
    plain, balanced = _weights(tmp_path / "plain" / "checkpoints" / "last.pt"), _weights(
        tmp_path / "balanced" / "checkpoints" / "last.pt")
    assert "action_class_weights" not in plain[2]
    from envs.dataset import load_dataset

    train_actions = bc_view(load_dataset(tiny_data, val_fraction=0.15, seed=0).train, 0.99)["action"]
    torch.testing.assert_close(torch.tensor(balanced[2]["action_class_weights"]),
                               action_class_weights(train_actions, 5, "balanced"))
    # the same seed, data and batches: only the weights differ, and they change what is learnt
    assert any(not torch.equal(plain[0][k], balanced[0][k]) for k in plain[0])
    logs = tmp_path / "balanced" / "logs" / "bc" / "scalars"
    assert (logs / "val" / "ce_unweighted.csv").is_file() and (logs / "val" / "action_recall_idle.csv").is_file()
    assert not (tmp_path / "plain" / "logs" / "bc" / "scalars" / "val" / "ce_unweighted.csv").exists()


def test_resume_with_wrong_model_kind_is_rejected(tiny_data, tmp_path):
    threads = torch.get_num_threads()
    # (also: a run on its own thread count leaves the caller's as it was)
    bc.train(make_cfg(f"data.path={tiny_data}", f"run_dir={tmp_path}", "train.epochs=0", f"num_threads={threads + 1}",
                      *TINY))
    assert torch.get_num_threads() == threads
    cfg = make_cfg(f"data.path={tiny_data}", f"run_dir={tmp_path}", "model=dense", "resume=true",
                   *TINY_DENSE)
    with pytest.raises(CheckpointError, match=r"last.pt: checkpoint holds model_kind='expert', expected 'dense'"):
        bc.train(cfg)
    with pytest.raises(CheckpointError, match="checkpoint file not found"):
        bc.train(make_cfg(f"data.path={tiny_data}", f"run_dir={tmp_path / 'none'}", "resume=true", *TINY))


def test_missing_dataset_and_mismatched_shapes(tiny_data, tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        bc.train(make_cfg(f"data.path={tmp_path / 'nowhere'}", f"run_dir={tmp_path}", *TINY))
    with pytest.raises(DatasetError, match=r"field 'agents' has shape \[8, 4, 7\], the model expects \[4, 4, 7\]"):
        bc.train(make_cfg(f"data.path={tiny_data}", f"run_dir={tmp_path}", "+model.num_agents=4", *TINY))


def test_stale_scenarios_are_refused_or_left_out(tiny_data, tmp_path):
    """A dataset whose merge episodes were collected under another merge config than the registry's
    now: refused by default (naming the path and scenario), left out with data.drop_stale_scenarios."""
    import json
    import shutil

    from policies.models import model_config, obs_shapes_of_config
    from trainers.imitation.data import make_bc_data

    stale = tmp_path / "stale"
    shutil.copytree(tiny_data, stale)
    manifest = json.loads((stale / "manifest.json").read_text())
    manifest["scenarios"]["merge"]["config"]["duration"] = 99  # not merge's duration now
    (stale / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"stale: merge\).*drop_stale_scenarios=true"):
        bc.train(make_cfg(f"data.path={stale}", f"run_dir={tmp_path / 'run'}", *TINY))
    assert not (tmp_path / "run" / "checkpoints").exists()

    cfg = make_cfg(f"data.path={stale}", f"run_dir={tmp_path / 'run'}", "data.drop_stale_scenarios=true", *TINY)
    train, val, _ = make_bc_data(cfg, obs_shapes_of_config(model_config(cfg.model)))
    merge_eps = {e["episode"] for e in manifest["episode_index"] if e["scenario"] == "merge"}
    kept = set(train[torch.arange(len(train))]["episode"].tolist()) | set(val["episode"].tolist())
    assert kept and not kept & merge_eps  # the highway episodes stay, no merge one
    full, full_val, _ = make_bc_data(make_cfg(f"data.path={tiny_data}", *TINY),
                                     obs_shapes_of_config(model_config(cfg.model)))
    assert len(train) + val.batch_size[0] < len(full) + full_val.batch_size[0]


def test_stale_default_dataset_is_collected_again(tmp_path):
    """The default dataset is this config's cache: labelled by another driver, it is collected again."""
    import json

    from envs.collect import stale_scenarios
    from trainers.imitation.data import ensure_default_dataset

    cfg = make_cfg(f"data.default.out={tmp_path / 'demo'}", "data.default.scenarios=[highway]",
                   "data.default.episodes=1", *TINY)
    out = ensure_default_dataset(cfg)
    path = out / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["driver_params"]["highway"]["horizon"] = 9.0  # as if labelled by another rule driver
    path.write_text(json.dumps(manifest))
    assert stale_scenarios(json.loads(path.read_text())) == ["highway"]
    assert ensure_default_dataset(cfg) == out
    assert stale_scenarios(json.loads(path.read_text())) == []


def test_pipeline_refuses_a_stale_demo_dataset(tiny_data, tmp_path, capsys):
    """The README's main job reuses its folder; demo data of an older scenario definition is refused
    (its BC and PPO runs came from it), with what to do, before anything runs."""
    import json
    import shutil

    from trainers.pipeline import main as pipeline_main

    shutil.copytree(tiny_data, tmp_path / "qs" / "demo_data")
    path = tmp_path / "qs" / "demo_data" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["scenarios"]["merge"]["config"]["duration"] = 99
    path.write_text(json.dumps(manifest))
    assert pipeline_main(["--out", str(tmp_path / "qs")]) == 2
    err = capsys.readouterr().err
    assert "holds episodes of merge as defined before" in err and f"remove {tmp_path / 'qs'}" in err
    assert not (tmp_path / "qs" / "bc").exists()


@pytest.mark.parametrize("override, message", [
    ("optim.lr=0", r"optim.lr=0: expected a number > 0"),
    ("optim.lr=-1e-3", r"optim.lr=-0.001: expected a number > 0"),
    ("train.batch_size=0", r"train.batch_size=0: expected an integer >= 1"),
    ("train.epochs=-1", r"train.epochs=-1: expected an integer >= 0"),
    ("loss.gamma=1.5", r"loss.gamma=1.5: expected a discount in \[0, 1\]"),
    ("data.val_fraction=0", r"data.val_fraction=0: expected a share in \(0, 1\)"),
    ("model.top_k=9", r"ModelConfig.top_k=9: expected <= num_experts=8"),
    ("loss.prediction_coeff=-1", r"loss.prediction_coeff=-1: expected a weight >= 0"),
    ("loss.perception_coeff=-0.5", r"loss.perception_coeff=-0.5: expected a weight >= 0"),
    ("model.pa_regularizer=tsallis", r"ModelConfig.pa_regularizer='tsallis'"),
    ("loss.action_weighting=inverse", r"loss.action_weighting='inverse': expected one of none, balanced"),
    ("loss.action_weighting_power=-1", r"loss.action_weighting_power=-1: expected a number >= 0"),
])
def test_invalid_config_values_fail_early(override, message, tmp_path):
    # data.path does not exist: the config error must come first
    with pytest.raises(ValueError, match=message):
        bc.train(make_cfg(f"data.path={tmp_path / 'nowhere'}", f"run_dir={tmp_path}", override, *TINY))


def test_default_dataset_and_dagger(tmp_path):
    """No data.path: the default demo set is collected; then one DAgger round is aggregated."""
    cfg = make_cfg(f"run_dir={tmp_path / 'run'}", f"data.default.out={tmp_path / 'demo'}",
                   "data.default.scenarios=[highway]", "data.default.episodes=2", "train.epochs=1",
                   "dagger.rounds=1", "dagger.episodes=1", "dagger.epochs=1", "dagger.max_steps=4", *TINY)
    bc.train(cfg)
    assert (tmp_path / "demo" / "manifest.json").is_file()
    part = load_part(tmp_path / "run" / "dagger" / "round_0.pt")
    assert 1 <= part.batch_size[0] <= 4
    assert part["action"].dtype == torch.int64
    meta = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")[1]
    assert meta["counters"]["epoch"] == 2 and meta["counters"]["dagger_round"] == 1


def test_cli_multirun_gives_each_job_its_own_run_dir(tiny_data, tmp_path):
    from _concurrent import run_side_by_side

    cmd = [sys.executable, str(ROOT / "trainers" / "bc.py"), "-m", f"data.path={tiny_data}",
           f"run_dir={tmp_path / 'sweep'}", "train.epochs=1", "model.top_k=1,2", *TINY,
           f"hydra.sweep.dir={tmp_path / 'hydra'}"]
    bad_cmd = [sys.executable, str(ROOT / "trainers" / "bc.py"), f"data.path={tiny_data}",
               f"run_dir={tmp_path / 'bad'}", "optim.lr=0"]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    # the two commands are independent: run side by side (tests/_concurrent.py)
    runs = run_side_by_side({
        name: (lambda c=c: subprocess.run(c, cwd=ROOT, capture_output=True, text=True, env=env, timeout=300))
        for name, c in (("sweep", cmd), ("bad", bad_cmd))
    })
    proc = runs["sweep"]
    assert proc.returncode == 0, proc.stderr[-3000:]
    for job, top_k in ((0, 1), (1, 2)):
        meta = load_checkpoint(tmp_path / "sweep" / str(job) / "checkpoints" / "last.pt")[1]
        assert meta["model_cfg"]["top_k"] == top_k
    bad = runs["bad"]
    assert bad.returncode == 2 and "optim.lr=0: expected a number > 0" in bad.stderr


def test_dagger_parts_round_trip_through_the_safe_loader(tmp_path):
    from tensordict import TensorDict

    from trainers.imitation.dagger import save_part

    part = TensorDict({"action": torch.arange(3), "nav": TensorDict({"command": torch.eye(3)}, [3])}, [3])
    save_part(part, tmp_path / "round_0.pt")
    back = load_part(tmp_path / "round_0.pt")
    assert back.batch_size == part.batch_size and (back == part).all()
    torch.save(part, tmp_path / "pickled.pt")  # the old format: a pickled TensorDict object
    with pytest.raises(CheckpointError, match="pickled.pt: not loadable with weights_only=True"):
        load_part(tmp_path / "pickled.pt")


def test_prediction_and_perception_terms_of_the_bc_loss():
    from _model_obs import random_obs
    from expertad import build_model
    from expertad.heads import perception_targets
    from trainers.objectives.bc import bc_loss

    torch.manual_seed(0)
    model = build_model({"d_model": 16, "heads": 2, "tau": 8, "planner_hidden": 32, "bev_hidden": 4})
    batch = random_obs((6,), seed=1)
    batch["action"] = torch.ones(6, dtype=torch.long)
    batch["future_ego"] = torch.randn(6, 3, 2)
    batch["future_ego_mask"] = torch.ones(6, 3, dtype=torch.bool)
    batch["future_agents"] = torch.randn(6, 8, 3, 2) * 10
    mask = torch.rand(6, 8, 3) > 0.4
    batch["future_agents_mask"] = mask
    out = model(batch.clone())
    w = {"action": 1.0, "waypoint": 0.1, "switch": 0.0, "value": 0.0, "perception": 0.0, "prediction": 0.0}
    base, parts = bc_loss(out, batch, w)
    # L_pred: mean Euclidean error over the valid (sample, agent, horizon) triples only
    dist = (out["pred_agents"] - batch["future_agents"]).norm(dim=-1)
    torch.testing.assert_close(parts["pred"], dist[mask].mean().detach(), atol=1e-4, rtol=1e-4)
    moved = batch.clone()
    moved["future_agents"] = torch.where(mask[..., None], batch["future_agents"], batch["future_agents"] + 100.0)
    torch.testing.assert_close(bc_loss(out, moved, w)[1]["pred"], parts["pred"])  # masked targets are ignored
    # L_perc: BCE on the current frame's occupied / drivable share per BEV token
    target = perception_targets(batch["bev"])
    assert target.shape == (6, 2, 8, 8) and 0 <= target.min() and target.max() <= 1
    ref = torch.nn.functional.binary_cross_entropy_with_logits(out["perc_bev"], target)
    torch.testing.assert_close(parts["perc"], ref.detach())
    # the weights add the terms, and L_perc trains the Perception Adapter's task weights
    total, _ = bc_loss(out, batch, {**w, "perception": 0.5, "prediction": 0.2})
    torch.testing.assert_close(total.detach(), base.detach() + 0.5 * parts["perc"] + 0.2 * parts["pred"])
    (g,) = torch.autograd.grad(0.5 * ref, model.adapter.task_weights)
    assert g.abs().sum() > 0


def test_dagger_closed_loop_check_after_bc_and_each_round(tiny_data, tmp_path):
    """One command, two rounds: check 0 after the BC epochs, checks 1-2 after each round's epochs,
    one JSON line each; best.pt is the checked policy with the best driving score; a resume of the
    finished run reruns nothing."""
    from trainers.imitation.closed_loop import check_epochs, read_checks

    assert check_epochs(3, 2, 2) == [3, 5, 7] and check_epochs(0, 2, 1) == [1, 2]
    run = tmp_path / "run"
    args = [f"data.path={tiny_data}", f"run_dir={run}", "train.epochs=1", "dagger.rounds=2", "dagger.episodes=1",
            "dagger.epochs=1", "dagger.max_steps=3", "dagger.eval_episodes=1", "dagger.scenarios=[highway]", *TINY]
    bc.train(make_cfg(*args))
    checks = read_checks(run / "dagger" / "closed_loop.jsonl")
    assert [c["check"] for c in checks] == [0, 1, 2]
    assert [c["dagger_rounds"] for c in checks] == [0, 1, 2] and [c["epoch"] for c in checks] == [1, 2, 3]
    for c in checks:
        assert c["episodes"] == 1 and set(c["scenarios"]) == {"highway"} and 0 <= c["driving_score"] <= 1
        assert (run / "checkpoints" / f"dagger_check_{c['check']}.pt").is_file()
    scores = [c["driving_score"] for c in checks]
    best = max(i for i, s in enumerate(scores) if s == max(scores))  # ties: the later check
    assert [c["best"] for c in checks][best]
    best_weights = load_checkpoint(run / "checkpoints" / "best.pt")[0]["model"]
    check_tensors = load_checkpoint(run / "checkpoints" / f"dagger_check_{best}.pt")[0]
    assert all(torch.equal(best_weights[k], check_tensors["model"][k]) for k in best_weights)
    assert set(check_tensors) == {"model"}  # check files hold the weights only (best.pt / last.pt resume)
    bc.train(make_cfg(*args, "resume=true"))
    assert len(read_checks(run / "dagger" / "closed_loop.jsonl")) == 3


def test_dagger_backend_keys_reach_the_rollouts(tiny_data, tmp_path, monkeypatch):
    """dagger.backend / workers / ray_address are handed to dagger_rollouts (the backends themselves:
    tests/test_ray.py and tests/test_parallel.py)."""
    seen = {}
    real = bc.dagger_rollouts

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return real(*args, **{**kwargs, "backend": "local", "workers": 1, "ray_address": ""})

    monkeypatch.setattr(bc, "dagger_rollouts", spy)
    bc.train(make_cfg(f"data.path={tiny_data}", f"run_dir={tmp_path / 'run'}", "train.epochs=1", "dagger.rounds=1",
                      "dagger.episodes=1", "dagger.epochs=1", "dagger.max_steps=2", "dagger.scenarios=[highway]",
                      "dagger.workers=2", "dagger.ray_address=auto", *TINY))
    assert seen["backend"] == "local" and seen["workers"] == 2 and seen["ray_address"] == "auto"


def test_a_dataset_with_the_turn_intent_trains_a_model_that_reads_it_and_evaluates(tmp_path, tiny_data):
    """expertad-collect --agent-intent -> BC sizes its model from the data (agents [K, T, 10]), DAgger's
    roll-outs and the closed-loop check build envs with that observation, and so does evaluation."""
    from envs.collect import collect
    from trainers.evaluation.rollout import EpisodeTask, PolicySpec, run_episode

    data = tmp_path / "intent"
    manifest = collect(["highway"], episodes=2, seed=0, out=str(data), progress=False, agent_intent=True)
    assert manifest["fields"]["agents"]["shape"] == [8, 4, 10] and manifest["agent_intent"] is True
    run = tmp_path / "run"
    bc.train(make_cfg(f"data.path={data}", f"run_dir={run}", "train.epochs=1", "dagger.rounds=1", "dagger.episodes=1",
                      "dagger.max_steps=3", "dagger.epochs=1", "dagger.scenarios=[highway]", "dagger.eval_episodes=1",
                      "+env.overrides.duration=3", *TINY))
    _, meta = load_checkpoint(run / "checkpoints" / "last.pt")
    assert meta["obs_spec"]["agents"] == [8, 4, 10] and meta["model_cfg"]["agent_features"] == 10
    record = run_episode(EpisodeTask(PolicySpec("intent", "checkpoint", str(run / "checkpoints" / "last.pt")),
                                     "highway", 5, (("duration", 2),)))
    assert record.steps >= 1
    # a model config that sets the sizes keeps them, and the data must fit
    with pytest.raises(DatasetError, match=r"field 'agents' has shape \[8, 4, 10\], the model expects \[8, 4, 7\]"):
        bc.train(make_cfg(f"data.path={data}", f"run_dir={tmp_path / 'other'}", "+model.agent_features=7", *TINY))
    # datasets of two observations are not mixed, and one without an observation field is named
    with pytest.raises(DatasetError, match=r"hold different observations: agents \[8, 4, 7\] / \[8, 4, 10\]"):
        bc.train(make_cfg(f"data.path=[{tiny_data},{data}]", f"run_dir={tmp_path / 'mixed'}", *TINY))
    import json
    import shutil

    broken = tmp_path / "no_map"
    shutil.copytree(data, broken)
    manifest = json.loads((broken / "manifest.json").read_text())
    del manifest["fields"]["map"]
    (broken / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"field 'map' \(an observation the model reads\) is missing"):
        bc.train(make_cfg(f"data.path={broken}", f"run_dir={tmp_path / 'broken'}", *TINY))
