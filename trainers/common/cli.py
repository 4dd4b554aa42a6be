"""The command-line entry of a Hydra trainer: user errors in one line with exit status 2.

    run_trainer(train_fn, config_name="bc", trainer="bc", prog="bc.py")

Ctrl-C and SIGTERM raise KeyboardInterrupt (envs/exits.py): the trainer writes last.pt, its
collectors and envs shut down in `finally`, and the process exits 130 (SIGINT) or 143 (SIGTERM).

Before Hydra runs: an old (renamed) key on the command line, or an override Hydra cannot apply
(an unknown key, a value of the wrong type), is reported in one line and exits 2. During the run,
an `expertad.errors.InputError` (bad config value, missing or wrong file) does the same. Any other
exception is a bug: it keeps its traceback (Hydra prints it in full with HYDRA_FULL_ERROR=1).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import hydra
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.types import RunMode
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from envs.exits import run_interruptible, signals_seen
from expertad.errors import EXIT_BAD_INPUT, InputError
from trainers.config.renames import renamed_key_problems
from trainers.config.schema import register_schemas

__all__ = ["CONFIG_DIR", "compose_config", "run_trainer", "resolve_run_dir"]

CONFIG_DIR = str(Path(__file__).resolve().parents[2] / "configs")
_HYDRA_FLAGS = ("-m", "--multirun", "-h", "--help", "--hydra-help", "-c", "--cfg", "--info", "-p", "--package",
                "--resolve", "-cp", "--config-path", "-cn", "--config-name", "-cd", "--config-dir",
                "--shell-completion", "-sc", "--version")


def compose_config(config_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The composed config of configs/<config_name>.yaml with `overrides` (tests, benchmarks)."""
    register_schemas()
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base=None):
        return compose(config_name, overrides=list(overrides))


def _fail(prog: str, message: str) -> None:
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(EXIT_BAD_INPUT)


def _one_line(err: BaseException) -> str:
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    keep = [line for line in lines if not line.startswith(("object_type", "Set the environment variable"))]
    return " | ".join(keep) or type(err).__name__


def _precheck(argv: Sequence[str], config_name: str, trainer: str, prog: str) -> None:
    """Renamed keys always; a trial composition of plain `key=value` overrides outside multirun."""
    overrides = [a for a in argv if not a.startswith("-") and "=" in a]
    problems = renamed_key_problems(trainer, overrides)
    if problems:
        _fail(prog, f"{trainer} config: " + "; ".join(problems))
    if any(a in _HYDRA_FLAGS or a.split("=", 1)[0] in _HYDRA_FLAGS for a in argv if a.startswith("-")):
        return  # Hydra's own modes (sweeps, --cfg job, --help) parse these themselves
    plain = [a for a in overrides if not a.lstrip("+~").startswith("hydra.")]
    try:
        compose_config(config_name, plain)
    except (HydraException, OmegaConfBaseException) as err:
        _fail(prog, _one_line(err))


def run_trainer(train_fn: Callable[[DictConfig], Any], *, config_name: str, trainer: str, prog: str,
                before: Callable[[DictConfig], None] | None = None) -> Callable[[], Any]:
    """A `main()` that checks the command line, then runs `train_fn(cfg)` under Hydra."""
    register_schemas()

    @hydra.main(version_base=None, config_path=CONFIG_DIR, config_name=config_name)
    def _hydra_main(cfg: DictConfig) -> Any:
        if before is not None:
            before(cfg)
        try:
            return train_fn(cfg)
        except InputError as err:
            _fail(prog, str(err))

    def main() -> Any:
        _precheck(sys.argv[1:], config_name, trainer, prog)
        result: list[Any] = []
        # A KeyboardInterrupt before (or outside) the trainer's own Ctrl-C handling, or an error a
        # signal caused (Hydra reports it and exits 1), ends with the signal's status too.
        status = run_interruptible(lambda: _exit_status(lambda: result.append(_hydra_main())), prog)
        if status:
            raise SystemExit(status)
        return result[0] if result else None

    return main


def _exit_status(fn: Callable[[], Any]) -> int:
    """0 after `fn()`; its SystemExit status; 128 + the signal number if a signal arrived meanwhile
    (the trainer checkpointed and returned, or Hydra turned the interrupt's fallout into exit 1)."""
    try:
        fn()
        code = 0
    except SystemExit as err:
        code = err.code if isinstance(err.code, int) else (0 if err.code is None else 1)
    if code == EXIT_BAD_INPUT:
        return code
    return signals_seen().exit_status or code


def resolve_run_dir(cfg: DictConfig) -> Path:
    """cfg.run_dir; in a Hydra multirun with a run_dir given on the command line, RUN_DIR/<job number>."""
    run_dir = Path(str(cfg.run_dir))
    if HydraConfig.initialized():
        hc = HydraConfig.get()
        if hc.mode == RunMode.MULTIRUN and Path(hc.runtime.output_dir).resolve() != run_dir.resolve():
            run_dir = run_dir / str(hc.job.num)
    return run_dir
