"""Run several independent, start-up-bound subprocess checks side by side.

Most of a CLI error check's time is the interpreter importing torch / torchrl / highway-env (~5 s of
one core). The checks that only wait for a command to exit are therefore started a few at a time
(2 cores: 2-3 in flight) by a module-scoped fixture, and each test then asserts on its own result.
Every command still runs exactly as before, with its own timeout; an exception raised while running
one (a timeout, pytest.fail) is raised again in the test that reads its result.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

PARALLEL = 3  # in flight at once: import-bound, so a little over the 2 cores still overlaps I/O


class Results:
    """`results[key]`: what `jobs[key]()` returned (or raises what it raised)."""

    def __init__(self, futures: Mapping[Any, Future]):
        self._futures = dict(futures)

    def __getitem__(self, key):
        return self._futures[key].result()


def run_side_by_side(jobs: Mapping[Any, Callable[[], Any]], parallel: int = PARALLEL) -> Results:
    """Run every `jobs[key]()` (each starts and waits for one subprocess) `parallel` at a time and wait
    until all have ended, so nothing still runs while the next tests do."""
    with ThreadPoolExecutor(max_workers=parallel) as pool:
        futures = {key: pool.submit(job) for key, job in jobs.items()}
    return Results(futures)
