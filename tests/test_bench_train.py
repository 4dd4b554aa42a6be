"""`expertad-bench train`: a bad option exits 2 in one line; a tiny run prints both rows and writes JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _bench(*args, timeout=600):
    code = "import sys; from trainers.bench import main; raise SystemExit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, "train", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_bad_option_is_one_line_exit_2():
    out = _bench("--repeats", "0", timeout=120)
    assert out.returncode == 2
    assert "--repeats must be >= 1, got 0" in out.stderr
    assert "Traceback" not in out.stderr


def test_tiny_run_prints_ppo_rows_and_writes_json(tmp_path):
    js = tmp_path / "train.json"
    out = _bench("--skip", "bc", "--batches", "1", "--repeats", "1", "--frames-per-batch", "16",
                 "--mini-batch-size", "8", "--epochs", "1", "--json", str(js))
    assert out.returncode == 0, out.stderr
    assert "PPO update [ms per frame]" in out.stdout and "of which GAE" in out.stdout
    result = json.loads(js.read_text())
    for name in ("previous", "current"):
        assert result["ppo"][name]["update_ms"] > result["ppo"][name]["gae_ms"] > 0
