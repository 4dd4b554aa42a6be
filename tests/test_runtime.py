"""expertad/runtime.py: every thread that runs the model flushes denormal floats to zero."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import threading, torch
    from expertad import build_model
    from trainers.bench.latency import random_obs

    def denormal_survives():  # 1e-39 is a float32 denormal: kept by default, 0 when flushed
        return float(torch.tensor([1e-39]) * torch.tensor([1.0])) != 0.0

    torch.set_num_threads(1)
    model = build_model({"kind": "expert", "d_model": 32, "heads": 2, "tau": 16, "planner_hidden": 64, "bev_hidden": 8})
    model.eval()
    obs = random_obs(model.cfg, 2)
    seen = {}

    def worker():  # a thread started before any forward, like a collector's or an evaluator's
        seen["before"] = denormal_survives()
        with torch.no_grad():
            model(obs.clone())
        seen["after"] = denormal_survives()

    t = threading.Thread(target=worker)
    t.start(); t.join()
    print(seen["before"], seen["after"], denormal_survives())
""")


def test_model_forward_flushes_denormals_on_its_thread():
    out = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    before, after, main_thread = out.stdout.split()
    # denormals kept at first; flushed on the worker thread once it ran the model; the main
    # thread, which never ran it, keeps its own mode
    assert (before, after, main_thread) == ("True", "False", "True")
