"""`expertad-bench train`: a bad option exits 2 in one line; a tiny run prints both rows and writes JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _bench(*args, timeout=600):
    code = "import sys; from trainers.bench import main; raise SystemExit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, "train", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def bench_runs(tmp_path_factory):
    """Both commands below, side by side (tests/_concurrent.py): each starts a fresh interpreter."""
    from _concurrent import run_side_by_side

    js = tmp_path_factory.mktemp("bench") / "train.json"
    jobs = {
        "bad": lambda: _bench("--repeats", "0", timeout=120),
        "tiny": lambda: _bench("--skip", "bc", "--batches", "1", "--repeats", "1", "--frames-per-batch", "16",
                               "--mini-batch-size", "8", "--epochs", "1", "--json", str(js)),
    }
    return js, run_side_by_side(jobs, parallel=2)


def test_bad_option_is_one_line_exit_2(bench_runs):
    out = bench_runs[1]["bad"]
    assert out.returncode == 2
    assert "--repeats must be >= 1, got 0" in out.stderr
    assert "Traceback" not in out.stderr


def test_tiny_run_prints_ppo_rows_and_writes_json(bench_runs):
    js, runs = bench_runs
    out = runs["tiny"]
    assert out.returncode == 0, out.stderr
    assert "PPO update [ms per frame]" in out.stdout and "of which GAE" in out.stdout
    result = json.loads(js.read_text())
    for name in ("previous", "same_model", "current", "no_ffn"):
        assert result["ppo"][name]["update_ms"] > result["ppo"][name]["gae_ms"] > 0
