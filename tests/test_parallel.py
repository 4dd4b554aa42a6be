"""envs.parallel.map_tasks: results in task order on every backend; Ray optional, a one-line error when missing.

The Ray runs themselves (collection, evaluation, DAgger on a local Ray) are in tests/test_ray.py.
"""

from __future__ import annotations

import sys
import time

import pytest

from envs.collect import main as collect_main
from envs.parallel import map_tasks
from expertad.errors import InputError
from trainers.evaluate import main as eval_main


def _slow_square(x: int, shared: dict | None = None) -> int:
    time.sleep(0.05 * (3 - x % 4))  # later tasks finish first
    return x * x * (shared or {}).get("factor", 1)


def _scaled(x: int, shared: dict) -> int:
    return x * shared["factor"]


def test_inline_results_in_task_order_with_callbacks():
    seen = []
    assert map_tasks(_scaled, [3, 1, 2], shared={"factor": 10}, on_result=lambda i, r: seen.append((i, r))) == [30, 10, 20]
    assert seen == [(0, 30), (1, 10), (2, 20)]


def test_pool_results_in_task_order_whatever_finishes_first():
    seen = []
    tasks = list(range(6))
    results = map_tasks(_slow_square, tasks, workers=2, shared={"factor": 7}, on_result=lambda i, r: seen.append(i))
    assert results == [7 * x * x for x in tasks]  # `shared` reached every worker
    assert sorted(seen) == tasks


def test_bad_backend_and_workers_are_input_errors():
    with pytest.raises(InputError, match="backend 'spark': expected local | ray"):
        map_tasks(_slow_square, [1], backend="spark")
    with pytest.raises(InputError, match="workers=0"):
        map_tasks(_slow_square, [1], workers=0)


def test_missing_ray_is_a_one_line_error_naming_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(InputError, match=r'pip install -e "\.\[ray\]"'):
        map_tasks(_slow_square, [1], backend="ray")
    assert collect_main(["--scenario", "merge", "--episodes", "1", "--out", str(tmp_path / "d"),
                         "--backend", "ray"]) == 2
    assert eval_main(["--policy", "demonstrator", "--scenarios", "merge", "--episodes", "1", "--no-progress",
                      "--backend", "ray"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all('pip install -e ".[ray]"' in line for line in err), err
    assert not (tmp_path / "d").exists()  # refused before anything was collected


def test_dagger_backend_keys_are_validated(monkeypatch):
    from trainers.common.cli import compose_config
    from trainers.config import ConfigError, validate_config

    good = compose_config("bc", ["run_dir=/tmp/x", "dagger.rounds=1", "dagger.workers=2", "dagger.backend=local"])
    validate_config(good, "bc")
    assert (good.dagger.backend, good.dagger.workers, good.dagger.ray_address) == ("local", 2, "")
    bad = compose_config("bc", ["run_dir=/tmp/x", "dagger.rounds=1", "dagger.backend=spark", "dagger.workers=0"])
    with pytest.raises(ConfigError) as info:
        validate_config(bad, "bc")
    message = str(info.value)
    assert "\n" not in message
    assert "dagger.backend='spark': expected local | ray" in message and "dagger.workers=0: expected an integer >= 1" in message
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a))
    with pytest.raises(ConfigError, match=r"dagger.backend='ray': the ray package is not installed"):
        validate_config(compose_config("bc", ["run_dir=/tmp/x", "dagger.rounds=1", "dagger.backend=ray"]), "bc")
