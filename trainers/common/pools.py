"""Process pools of the trainers (evaluation episodes, experiment cells)."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

__all__ = ["stop_pool"]


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool at once after an error, Ctrl-C or SIGTERM: `with pool` / `shutdown()` would wait
    for every queued task. Python 3.11's executor has no public terminate (3.14 has
    terminate_workers), so its worker processes are terminated through `_processes`."""
    for process in list((pool._processes or {}).values()):
        process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
