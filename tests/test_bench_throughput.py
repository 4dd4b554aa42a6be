"""The throughput bench's per-frame cost model (the bounds its report prints)."""

from types import SimpleNamespace

import pytest


def test_frame_costs_bounds(monkeypatch):
    import os

    from trainers.bench.throughput import frame_costs

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    args = SimpleNamespace(envs_per_worker=4, frames_per_batch=100)
    # the worker is what the collector-alone row measures: 1000 / 22 frames/s -> 22 ms a frame, of which
    # torchrl env 50 frames/s -> 20 ms, forward 6 ms per batch of 4 -> 1.5 ms, the collector's own 0.5 ms;
    # update 1 s / 100 -> 10 ms/frame
    costs = frame_costs({"raw": 60.0, "torchrl": 50.0, "collector": 1e3 / 22.0}, update_s=1.0, forward_ms=6.0,
                        args=args)
    assert costs["cores"] == 2
    assert costs["worker_ms"] == pytest.approx(22.0)
    assert costs["collector_overhead_ms"] == pytest.approx(0.5)
    assert costs["update_ms"] == pytest.approx(10.0)
    # 1 worker: worker-bound (22 ms > 10 ms, and 2 cores cover 32 ms of work per frame in 16 ms)
    assert costs["ppo1_bound"] == pytest.approx(1e3 / 22.0)
    # 2 workers on 2 cores: 32 ms of work per frame on 2 cores -> 62.5 frames/s, below 2 / 22 ms
    assert costs["ppo2_bound"] == pytest.approx(2e3 / 32.0)


def test_frame_costs_trainer_bound(monkeypatch):
    import os

    from trainers.bench.throughput import frame_costs

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(16)), raising=False)
    args = SimpleNamespace(envs_per_worker=1, frames_per_batch=10)
    costs = frame_costs({"raw": 100.0, "torchrl": 100.0, "collector": 100.0}, update_s=0.5, forward_ms=0.0, args=args)
    # update 50 ms/frame > worker 10 ms/frame: the single-threaded trainer bounds both
    assert costs["ppo1_bound"] == pytest.approx(20.0)
    assert costs["ppo2_bound"] == pytest.approx(20.0)


def test_bad_options_are_refused_before_any_row_runs(monkeypatch, capsys):
    """A PPO option the trainer would refuse, or an unknown scenario, ends the bench with exit 2 and
    the value named, before the first (slow) measurement row."""
    import trainers.bench.throughput as throughput

    def row_ran(*args, **kwargs):
        raise AssertionError("a measurement row ran before the options were checked")

    for name in ("policy_forward_ms", "raw_env_rate", "torchrl_env_rate", "collector_rate", "ppo_rate", "sb3_rate"):
        monkeypatch.setattr(throughput, name, row_ran)
    bad_batch = ["--no-sb3", "--frames", "64", "--frames-per-batch", "32", "--mini-batch-size", "64"]
    assert throughput.main(bad_batch) == 2
    assert "optim.mini_batch_size=64" in capsys.readouterr().err
    assert throughput.main(["--scenario", "moon-base", "--no-sb3"]) == 2
    assert "moon-base" in capsys.readouterr().err


def test_ratios_are_taken_per_repeat_from_that_repeats_rows(monkeypatch):
    """A slow repeat (every row at half speed) leaves the per-repeat ratios as they were; ratios of
    medians over repeats would mix a fast repeat's PPO with a slow repeat's collector."""
    import os

    from trainers.bench.throughput import repeat_ratios

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    args = SimpleNamespace(envs_per_worker=4, frames_per_batch=100)
    rows = {"raw": [200.0, 100.0], "torchrl": [100.0, 50.0], "collector": [80.0, 40.0],
            "ppo1": [72.0, 36.0], "ppo2": [90.0, 45.0], "sb3": [40.0, 20.0]}
    # update 0.5 s / 100 frames = 5 ms/frame (fast repeat), 10 ms/frame (slow repeat)
    ratios = repeat_ratios(rows, {"ppo1": [0.5, 1.0], "ppo2": [0.5, 1.0]}, [4.0, 8.0], args)
    # fast repeat: worker 12.5 ms -> bound min(80, 200, 2000 / 17.5 = 114) = 80 frames/s
    assert ratios["ppo1 / its bound"] == pytest.approx([0.9, 0.9])
    assert ratios["ppo2 / sb3"] == pytest.approx([2.25, 2.25])
    assert ratios["ppo1 / collector alone"] == pytest.approx([0.9, 0.9])
    assert "ppo1 / sb3" in ratios and len(ratios["ppo2 / ppo1"]) == 2
