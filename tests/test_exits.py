"""Every command ends, with its status: success, a user error, an env that raises, Ctrl-C, SIGTERM.

Each case runs the command as a user would, in a subprocess with a timeout: a hang fails the test
(the process group is killed). Ctrl-C is sent to the whole process group, as a terminal does (the
collector workers get it too); SIGTERM only to the main process, as a job scheduler does. The
signals are sent while the multiprocess collector's / pool's workers are running.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent  # the console scripts of the installed project
TIMEOUT = 180  # [s] far above what any case needs on a loaded 2-core machine; reaching it = a hang
PPO_SMALL = [
    "model.d_model=16", "model.heads=2", "model.tau=8", "model.planner_hidden=32", "model.bev_hidden=4",
    "model.top_k=2", "train.warmup_frames=0", "train.actor_ramp_frames=0",
    "collector.frames_per_batch=16", "collector.envs_per_worker=1", "collector.num_workers=2",
    "optim.mini_batch_size=8", "optim.num_epochs=1", "logger.eval_interval_frames=0", "logger.progress_bar=false",
    "logger.backend=none", "checkpoint.interval_frames=16", "+env.overrides.vehicles_count=8",
    "+env.overrides.duration=8", "resume=false",
]
# train_ppo with tests/test_ppo.py's env that raises on its 20th step, in every collector worker
PPO_FAILING_ENV = (
    "import functools, sys; sys.path.insert(0, {tests!r}); import test_ppo, trainers.rl.envs as e; "
    "e.default_env_factory = functools.partial(test_ppo.failing_env_factory, after=19); "
    "sys.argv = ['ppo_finetune.py'] + sys.argv[1:]; from trainers.ppo_finetune import main; main()"
)


def start(cmd: list[str], cwd: Path = ROOT) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "SDL_VIDEODRIVER": "dummy"}
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    """(exit status, stdout, stderr); a process still running after TIMEOUT fails the test."""
    try:
        out, err = proc.communicate(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"{proc.args} did not exit within {TIMEOUT} s (hang); stderr tail: {err[-2000:]}")
    return proc.returncode, out, err


def run(cmd: list[str]) -> tuple[int, str, str]:
    return finish(start(cmd))


def workers(pid: int) -> list[int]:
    """The spawned worker processes (collector / pool workers) of `pid`, not its resource tracker."""
    try:
        kids = [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []
    out = []
    for kid in kids:
        try:
            if b"multiprocessing.spawn" in Path(f"/proc/{kid}/cmdline").read_bytes():
                out.append(kid)
        except OSError:
            pass
    return out


def signal_when(proc: subprocess.Popen, sig: int, ready, *, group: bool, settle: float = 2.0) -> None:
    """Wait until `ready()` (workers running, a batch trained), then send `sig` (to the process
    group: Ctrl-C in a terminal; else to proc only)."""
    deadline = time.monotonic() + TIMEOUT
    while not ready():
        if proc.poll() is not None or time.monotonic() > deadline:
            return  # finish() reports what happened
        time.sleep(0.2)
    time.sleep(settle)
    if proc.poll() is None:
        os.killpg(proc.pid, sig) if group else proc.send_signal(sig)


def one_line_error(err: str, *needles: str) -> None:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], err


# ----------------------------------------------------------------------------- PPO fine-tune


def ppo(run_dir: Path, *extra: str) -> list[str]:
    return [sys.executable, str(ROOT / "trainers" / "ppo_finetune.py"), f"run_dir={run_dir}", *PPO_SMALL, *extra]


@pytest.fixture(scope="module")
def ppo_runs(tmp_path_factory):
    """The two PPO runs that end on their own (success; an env that raises), side by side
    (tests/_concurrent.py), each with its 2 collector workers and under finish()'s TIMEOUT."""
    from _concurrent import run_side_by_side

    dirs = {name: tmp_path_factory.mktemp(name) for name in ("success", "env_raises")}
    commands = {
        "success": ppo(dirs["success"], "train.total_frames=32", "collector.asynchronous=false"),
        "env_raises": [sys.executable, "-c", PPO_FAILING_ENV.format(tests=str(ROOT / "tests")),
                       f"run_dir={dirs['env_raises']}", *PPO_SMALL, "train.total_frames=64"],
    }
    results = run_side_by_side({name: (lambda cmd=cmd: run(cmd)) for name, cmd in commands.items()}, parallel=2)
    return dirs, results


def test_ppo_success_with_two_sync_workers(ppo_runs):
    dirs, results = ppo_runs
    code, out, err = results["success"]
    assert code == 0, err[-3000:]
    assert "32 frames" in out and (dirs["success"] / "checkpoints" / "last.pt").exists()


@pytest.fixture(scope="module")
def quick_runs(tmp_path_factory):
    """The commands below that end on their own within seconds (user errors, exit 2), run side by side
    (tests/_concurrent.py) before the first of their tests: each is mostly an interpreter start-up.
    Each still runs under finish()'s TIMEOUT; a hang fails the test that reads its result."""
    from _concurrent import run_side_by_side

    tmp = tmp_path_factory.mktemp("quick")
    commands = {
        "ppo_user_error": ppo(tmp / "ppo", "+env.overrides.lanes_count=abc"),
        "eval_env_override": [str(BIN / "expertad-eval-env"), "--policy", "demonstrator", "--scenarios", "highway",
                              "--override", "lanes_count=abc", "--no-progress"],
        "collect_user_error": [str(BIN / "expertad-collect"), "--scenario", "moon-base", "--episodes", "1",
                               "--out", str(tmp / "d")],
        "bench_bad_option": [str(BIN / "expertad-bench"), "throughput", "--repeats", "1", "--no-sb3", "--light",
                             "--env-steps", "2", "--frames", "64", "--frames-per-batch", "32",
                             "--mini-batch-size", "64"],
    }
    return run_side_by_side({name: (lambda cmd=cmd: run(cmd)) for name, cmd in commands.items()})


def test_ppo_user_error_in_env_overrides_is_one_line_exit_2(quick_runs):
    code, _, err = quick_runs["ppo_user_error"]
    assert code == 2
    one_line_error(err, "env.overrides", "lanes_count='abc'", "expected a number", "defaults to")


def test_ppo_env_that_raises_exits_1(ppo_runs):
    code, _, err = ppo_runs[1]["env_raises"]
    assert code == 1, err[-3000:]
    assert "environment failed during a rollout" in err and "simulated simulator crash" in err, err[-3000:]


@pytest.mark.parametrize("sig, status, group", [(signal.SIGINT, 130, True), (signal.SIGTERM, 143, False)])
def test_ppo_interrupted_with_async_workers_checkpoints_and_exits(tmp_path, sig, status, group):
    proc = start(ppo(tmp_path, "train.total_frames=100000", "collector.asynchronous=true", "logger.backend=csv"))
    fps_log = tmp_path / "logs" / "ppo_finetune" / "scalars" / "time" / "fps.csv"
    # signalled once a batch was trained, while both async workers keep collecting
    signal_when(proc, sig, lambda: fps_log.exists() and len(workers(proc.pid)) == 2, group=group, settle=1.0)
    code, _, err = finish(proc)
    assert code == status, err[-3000:]
    assert "interrupted: final checkpoint" in err
    assert (tmp_path / "checkpoints" / "last.pt").exists()


# ----------------------------------------------------------------------------- evaluation, collection, bench


def test_eval_env_override_of_the_wrong_type_is_one_line_exit_2(quick_runs):
    code, _, err = quick_runs["eval_env_override"]
    assert code == 2
    one_line_error(err, "--override lanes_count='abc'", "expected a number", "defaults to 3")


def test_eval_env_sigterm_with_a_worker_pool_exits_143(tmp_path):
    proc = start([str(BIN / "expertad-eval-env"), "--policy", "demonstrator", "--scenarios", "highway",
                  "--episodes", "40", "--workers", "2", "--no-progress", "--json", str(tmp_path / "e.json")])
    signal_when(proc, signal.SIGTERM, lambda: len(workers(proc.pid)) == 2, group=False, settle=6.0)
    code, _, err = finish(proc)
    assert code == 143, err[-3000:]
    assert not (tmp_path / "e.json").exists()


def test_collect_ctrl_c_with_a_worker_pool_exits_130_and_writes_nothing(tmp_path):
    out = tmp_path / "data"
    proc = start([str(BIN / "expertad-collect"), "--scenario", "highway", "--episodes", "40",
                  "--workers", "2", "--out", str(out)])
    signal_when(proc, signal.SIGINT, lambda: len(workers(proc.pid)) == 2, group=True, settle=6.0)
    code, _, err = finish(proc)
    assert code == 130, err[-3000:]
    assert not out.exists() or not any(out.iterdir())


def test_collect_user_error_exit_2(quick_runs):
    code, _, err = quick_runs["collect_user_error"]
    assert code == 2
    one_line_error(err, "moon-base")


def test_bench_throughput_sigterm_during_ppo_exits_143():
    proc = start([str(BIN / "expertad-bench"), "throughput", "--repeats", "1", "--no-sb3", "--light",
                  "--env-steps", "10", "--frames", "100000", "--frames-per-batch", "32",
                  "--mini-batch-size", "16"])
    # the raw and torchrl env rows run in-process; the PPO rows start a collector worker
    signal_when(proc, signal.SIGTERM, lambda: len(workers(proc.pid)) >= 1, group=False, settle=4.0)
    code, _, err = finish(proc)
    assert code == 143, err[-3000:]


def test_bench_throughput_bad_option_is_one_line_exit_2(quick_runs):
    code, _, err = quick_runs["bench_bad_option"]
    assert code == 2
    one_line_error(err, "optim.mini_batch_size=64")


HANGING_CLEANUP = """
import time
from envs.exits import run_interruptible

def body():
    try:
        print("ready", flush=True)
        while True:
            time.sleep(0.1)
    finally:
        while True:  # a clean-up that never ends (a queue waiting on a dead worker)
            time.sleep(0.1)

raise SystemExit(run_interruptible(body, "hang-test"))
"""


@pytest.mark.parametrize("second_signal", [False, True])
def test_a_hanging_cleanup_still_exits_with_the_signal_status(tmp_path, second_signal):
    script = tmp_path / "hang.py"
    script.write_text(HANGING_CLEANUP)
    env = {**os.environ, "EXPERTAD_EXIT_GRACE_S": "2" if not second_signal else "600"}
    proc = subprocess.Popen([sys.executable, str(script)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGTERM)
    if second_signal:  # the grace period is long: only the second signal can end it in time
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
    code, _, err = finish(proc)
    assert code == 143, err
    assert ("second signal" if second_signal else "clean-up took over 2 s") in err


# ----------------------------------------------------------------------------- experiments


def test_experiments_sigterm_with_cell_workers_exits_143_and_keeps_whole_lines(tmp_path):
    """SIGTERM while two cell processes run: exit 143, cells.jsonl holds only complete lines (a
    rerun skips those cells, tests/test_experiments.py)."""
    res = tmp_path / "res"
    proc = start([sys.executable, str(ROOT / "trainers" / "experiments.py"), "experiment=table1", "size=smoke",
                  "workers=2", f"out_dir={res}", f"work_dir={tmp_path / 'work'}",
                  f"recipe.data.collect.out={tmp_path / 'data'}", "recipe.eval.splits.heldout.episodes=20",
                  "progress_bar=false"])
    signal_when(proc, signal.SIGTERM, lambda: len(workers(proc.pid)) == 2, group=False, settle=3.0)
    code, _, err = finish(proc)
    assert code == 143, err[-3000:]
    import json

    lines = (res / "cells.jsonl").read_text().splitlines() if (res / "cells.jsonl").exists() else []
    assert len(lines) < 3 and all(json.loads(line)["variant"] for line in lines)
