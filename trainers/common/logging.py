"""One logger factory for both trainers (torchrl `get_logger`), and named timing sections."""

from __future__ import annotations

import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from torchrl.record.loggers import Logger, get_logger

__all__ = ["make_logger", "close_logger", "Timer"]


def make_logger(logger_cfg, run_dir: Path) -> Logger | None:
    """The torchrl logger of `logger.backend` (csv | tensorboard | wandb) under RUN_DIR/logs, or None for `none`."""
    backend = str(logger_cfg.backend)
    if backend == "none":
        return None
    return get_logger(backend, logger_name=str(Path(run_dir) / "logs"), experiment_name=str(logger_cfg.exp_name))


def close_logger(logger: Logger | None) -> None:
    """Flush and close what a logger holds open (the CSV logger keeps one file per metric)."""
    experiment = getattr(logger, "experiment", None)
    for f in getattr(experiment, "files", {}).values():
        f.close()


class Timer:
    """Named timing sections, summed until `pop()` (logged as time/<name>)."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}

    @contextmanager
    def section(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.totals[name] = self.totals.get(name, 0.0) + time.perf_counter() - t0

    def pop(self) -> dict[str, float]:
        out, self.totals = self.totals, {}
        return out
