"""The trainers' one config schema: renamed keys, every problem at once, one-line CLI errors (exit 2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from trainers.common.cli import compose_config
from trainers.config import RENAMED_KEYS, ConfigError, validate_config

ROOT = Path(__file__).resolve().parents[1]


def test_both_trainers_share_group_and_key_names():
    bc, ppo = compose_config("bc", ["run_dir=/tmp/x"]), compose_config("ppo_finetune")
    for key in ("seed", "run_dir", "resume", "num_threads"):
        assert key in bc and key in ppo, key
    for group, keys in {"optim": ("weight_decay", "max_grad_norm"), "logger": ("backend", "exp_name", "progress_bar"),
                        "loss": ("switch_coeff", "gamma")}.items():
        for key in keys:
            assert key in bc[group] and key in ppo[group], f"{group}.{key}"
    assert "checkpoint" in bc and "checkpoint" in ppo
    # the `model` group: the same file for both
    assert dict(bc.model) == dict(ppo.model)
    assert compose_config("ppo_finetune", ["model=dense"]).model.kind == "dense"


def test_validator_reports_every_problem_at_once():
    cfg = compose_config("bc", ["run_dir=/tmp/x", "optim.lr=0", "train.batch_size=0", "loss.gamma=2",
                                "logger.backend=nonsense"])
    with pytest.raises(ConfigError) as info:
        validate_config(cfg, "bc")
    message = str(info.value)
    assert "\n" not in message
    for part in ("optim.lr=0: expected a number > 0", "train.batch_size=0: expected an integer >= 1",
                 "loss.gamma=2: expected a discount in [0, 1]", "logger.backend='nonsense': expected csv"):
        assert part in message, message
    ppo = compose_config("ppo_finetune", ["optim.actor_lr=0", "collector.frames_per_batch=10",
                                          "env.scenarios=[nowhere]", "env.goal_bonus=-1",
                                          "env.lane_shaping=-0.5"])
    with pytest.raises(ConfigError) as info:
        validate_config(ppo, "ppo", ppo.model)
    message = str(info.value)
    assert "optim.actor_lr=0: expected a number > 0" in message
    assert "collector.frames_per_batch=10: expected a multiple of collector.envs_per_worker=4" in message
    assert "env.scenarios: unknown scenario 'nowhere'" in message
    assert "env.goal_bonus=-1" in message and "expected a number >= 0" in message
    assert "env.lane_shaping=-0.5: expected a number >= 0" in message


def test_renamed_keys_in_a_loaded_config_name_the_new_key():
    from omegaconf import OmegaConf

    cfg = compose_config("bc", ["run_dir=/tmp/x"])
    old = OmegaConf.merge(OmegaConf.to_container(cfg), {"train": {"grad_clip": 1.0}})
    with pytest.raises(ConfigError, match="train.grad_clip was renamed to optim.max_grad_norm"):
        validate_config(old, "bc")


SCRIPTS = {"bc": "bc.py", "ppo": "ppo_finetune.py"}


@pytest.fixture(scope="module")
def renamed_key_runs(tmp_path_factory):
    """Each trainer's command line with a renamed key, as subprocesses run side by side (tests/_concurrent.py)."""
    from _concurrent import run_side_by_side

    def job(trainer):
        old, _new = next(iter(RENAMED_KEYS[trainer].items()))
        cmd = [sys.executable, str(ROOT / "trainers" / SCRIPTS[trainer]), f"run_dir={tmp_path_factory.mktemp(trainer)}",
               f"{old}=1"]
        return lambda: subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)

    return run_side_by_side({trainer: job(trainer) for trainer in SCRIPTS})


@pytest.mark.parametrize("script, trainer", [("bc.py", "bc"), ("ppo_finetune.py", "ppo")])
def test_cli_user_errors_are_one_line_with_exit_2(script, trainer, tmp_path, renamed_key_runs, monkeypatch, capsys):
    """The real command in a subprocess (the exit status, and nothing else on stderr: no import-time
    warning); the other bad command lines through the same `main()` in this process (the same checks
    before Hydra runs, without another ~5 s interpreter start-up each)."""
    import importlib

    old, new = next(iter(RENAMED_KEYS[trainer].items()))
    proc = renamed_key_runs[trainer]
    assert proc.returncode == 2, proc.stderr
    assert f"{old} was renamed to {new}" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    main = importlib.import_module(f"trainers.{script.removesuffix('.py')}").main

    def run(*args):
        monkeypatch.setattr(sys, "argv", [script, f"run_dir={tmp_path}", *args])
        capsys.readouterr()
        with pytest.raises(SystemExit) as exit_info:
            main()
        return SimpleNamespace(returncode=exit_info.value.code, stderr=capsys.readouterr().err)

    proc = run("seed=abc")  # a value of the wrong type, caught by the schema
    assert proc.returncode == 2 and "seed" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    proc = run("no_such_key=1")
    assert proc.returncode == 2 and "no_such_key" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("recipe", sorted(p.stem for p in (ROOT / "configs" / "recipe").glob("*.yaml")))
def test_every_shipped_recipe_composes_and_validates(recipe):
    trainer = "bc" if recipe.startswith("bc_") else "ppo"
    cfg = compose_config("bc" if trainer == "bc" else "ppo_finetune", ["run_dir=/tmp/x", f"recipe={recipe}"])
    validate_config(cfg, trainer)
    if recipe == "ppo_all_scenarios_kickstart":  # over ppo_all_scenarios_teacher, with the teacher term
        assert cfg.loss.teacher_coeff > 0 and cfg.env.teacher == "rule" and cfg.env.goal_bonus == 5.0
