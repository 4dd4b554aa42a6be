"""`collector.backend=ray`: the same PPO fine-tune on torchrl's RayCollector, local Ray of 2 CPUs.

Skipped when the optional `ray` extra is not installed (`pip install -e '.[ray]'`; .ci/run installs it).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_exits import PPO_SMALL, finish, start  # noqa: E402  (the same small run as the exit tests)


@pytest.fixture(scope="module")
def ppo_commands(tmp_path_factory):
    """The PPO fine-tune on a local Ray, and the bad backend name (exit 2, a ~5 s interpreter start-up),
    side by side (tests/_concurrent.py), each under finish()'s TIMEOUT."""
    from _concurrent import run_side_by_side

    run_dir = tmp_path_factory.mktemp("ray_ppo")
    commands = {
        "ray": [sys.executable, str(ROOT / "trainers" / "ppo_finetune.py"), f"run_dir={run_dir}", *PPO_SMALL,
                "collector.backend=ray", "collector.ray_num_cpus=2", "collector.asynchronous=false",
                "train.total_frames=32", "logger.backend=csv"],
        "spark": [sys.executable, str(ROOT / "trainers" / "ppo_finetune.py"),
                  f"run_dir={tmp_path_factory.mktemp('spark')}", "collector.backend=spark"],
    }
    return run_dir, run_side_by_side({name: (lambda cmd=cmd: finish(start(cmd))) for name, cmd in commands.items()},
                                     parallel=2)


def test_ppo_on_local_ray_trains_and_shuts_down(ppo_commands):
    tmp_path, results = ppo_commands
    code, out, err = results["ray"]  # a hang (Ray not shut down) fails in finish()
    assert code == 0, err[-3000:]
    assert "32 frames, 2 iterations" in out  # 2 batches of 16: the weights went out to the remote collectors
    assert (tmp_path / "checkpoints" / "last.pt").exists()
    fps = tmp_path / "logs" / "ppo_finetune" / "scalars" / "time" / "fps.csv"
    assert fps.exists() and fps.read_text().strip()


def test_ray_backend_is_validated_before_any_env(ppo_commands):
    code, _, err = ppo_commands[1]["spark"]
    assert code == 2 and "collector.backend='spark': expected local | ray" in err, err


# ------------------------------------------------ collection, evaluation and DAgger on Ray (envs/parallel.py)

def _assert_same_tensordicts(a, b):
    import torch

    keys = sorted(a.keys(True, True), key=str)
    assert keys == sorted(b.keys(True, True), key=str)
    assert a.batch_size == b.batch_size
    for key in keys:
        assert torch.equal(a[key], b[key]), key


def test_collection_on_a_local_ray_equals_the_local_one(tmp_path):
    """map_tasks starts its own local Ray (2 CPUs) and stops it again; the dataset is the same, tensor
    for tensor and byte for byte (the manifest holds the files' checksums)."""
    import ray

    from envs.collect import collect
    from envs.dataset import load_dataset

    collect(["intersection"], 2, 5, str(tmp_path / "local"), workers=1, progress=False, demonstrator="rule")
    collect(["intersection"], 2, 5, str(tmp_path / "ray"), workers=2, progress=False, demonstrator="rule", backend="ray")
    assert not ray.is_initialized()  # the Ray it started is shut down
    _assert_same_tensordicts(load_dataset(tmp_path / "local", val_fraction=0.0).train,
                             load_dataset(tmp_path / "ray", val_fraction=0.0).train)
    assert (tmp_path / "local" / "manifest.json").read_bytes() == (tmp_path / "ray" / "manifest.json").read_bytes()


@pytest.fixture(scope="module")
def local_ray():
    """One local 2-CPU Ray for the tests below (map_tasks uses a Ray it finds initialised, and leaves it)."""
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False)
    try:
        yield ray
    finally:
        ray.shutdown()


def test_map_tasks_on_ray_keeps_task_order(local_ray):
    import time

    from envs.parallel import map_tasks

    def slow(x, shared):  # later tasks finish first
        time.sleep(0.05 * (3 - x % 4))
        return x * shared

    seen = []
    assert map_tasks(slow, list(range(6)), backend="ray", workers=2, shared=3,
                     on_result=lambda i, r: seen.append(i)) == [3 * x for x in range(6)]
    assert sorted(seen) == list(range(6)) and local_ray.is_initialized()


def test_demonstrator_evaluation_on_ray_equals_local(local_ray):
    from trainers.evaluation.runner import PolicySpec, evaluate_policies

    spec = [PolicySpec("demo", "demonstrator")]
    local = evaluate_policies(spec, ["merge"], 2, 1000, {}, progress=False)
    remote = evaluate_policies(spec, ["merge"], 2, 1000, {}, workers=2, progress=False, backend="ray")
    a, b = (r["policies"]["demo"]["episode_records"] for r in (local, remote))
    for record in a + b:
        record.pop("latencies_ms")  # wall time, the one thing that differs
    assert a == b and len(a) == 2
    assert remote["config"]["backend"] == "ray" and "backend" not in local["config"]


def test_dagger_rollouts_on_ray_equal_the_sequential_ones(local_ray):
    import torch

    from policies import make_actor_critic_from_config, obs_shapes_of_config
    from policies.models import model_config
    from trainers.imitation.dagger import dagger_rollouts

    config = model_config({"kind": "expert", "d_model": 32, "heads": 2, "tau": 16, "planner_hidden": 64,
                           "bev_hidden": 8})
    torch.manual_seed(0)
    actor, _ = make_actor_critic_from_config(config.to_dict(), obs_shapes_of_config(config))
    actor.train()
    args = (actor, ["highway", "merge"], 1, 50000, 3, 0.99, 10_000_000)
    part, stats = dagger_rollouts(*args)
    part_ray, stats_ray = dagger_rollouts(*args, backend="ray", workers=2)
    _assert_same_tensordicts(part, part_ray)
    assert stats == stats_ray and stats["episodes"] == 2
    assert actor.training  # left as it was
