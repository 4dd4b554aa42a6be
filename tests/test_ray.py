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


def test_ppo_on_local_ray_trains_and_shuts_down(tmp_path):
    proc = start([sys.executable, str(ROOT / "trainers" / "ppo_finetune.py"), f"run_dir={tmp_path}", *PPO_SMALL,
                  "collector.backend=ray", "collector.ray_num_cpus=2", "collector.asynchronous=false",
                  "train.total_frames=96", "logger.backend=csv"])
    code, out, err = finish(proc)  # a hang (Ray not shut down) fails here
    assert code == 0, err[-3000:]
    assert "96 frames" in out
    assert (tmp_path / "checkpoints" / "last.pt").exists()
    fps = tmp_path / "logs" / "ppo_finetune" / "scalars" / "time" / "fps.csv"
    assert fps.exists() and fps.read_text().strip()


def test_ray_backend_is_validated_before_any_env(tmp_path):
    code, _, err = finish(start([sys.executable, str(ROOT / "trainers" / "ppo_finetune.py"), f"run_dir={tmp_path}",
                                 "collector.backend=spark"]))
    assert code == 2 and "collector.backend='spark': expected local | ray" in err, err
