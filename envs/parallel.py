"""Independent tasks on this machine's process pool or on Ray, results in task order.

    results = map_tasks(fn, tasks)                                  # inline, in this process
    results = map_tasks(fn, tasks, workers=4)                       # 4 spawned processes
    results = map_tasks(fn, tasks, backend="ray", workers=4)        # a local Ray of 4 CPUs
    results = map_tasks(fn, tasks, backend="ray", ray_address="auto")   # an existing cluster

`fn(task)` (or `fn(task, shared)` when `shared` is given) must be a module-level function and return
plain data (numbers, strings, numpy arrays, dicts and lists of them): the results come back pickled,
and are the same whatever the backend, so a caller that makes its tasks deterministic (seeds in the
task) gets the same results inline, on the pool and on Ray. Nothing is printed here: callers keep
their progress bars through `on_result(index, result)`, called in this process as each task ends.

`shared` is sent once per worker (the pool's initializer; Ray's object store, `ray.put` once), not
once per task: a model's weights, say. `setup()` (module-level, idempotent) runs in a worker before
its tasks (pool: once per process; Ray: before each task, cheap when idempotent); it does not run
inline, so this process keeps its own settings.

Ray is an optional extra (`pip install -e ".[ray]"`), imported only when `backend="ray"`. With an
empty `ray_address` a local Ray of `workers` CPUs is started and stopped again at the end; with an
address (`auto`, `HOST:PORT`, `ray://HOST:10001`) the cluster is joined and left running (this
process disconnects at the end). When Ray is already initialised in this process it is used as it
is and left running. At most `workers` tasks are in flight, each asks for 1 CPU, and they are
submitted in task order. Every worker must be able to import the project (docs/scale-out.md).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from expertad.errors import InputError

__all__ = ["BACKENDS", "map_tasks", "import_ray", "check_backend", "add_backend_arguments"]

BACKENDS = ("local", "ray")
RAY_MISSING = 'the ray package is not installed (pip install -e ".[ray]")'

_NOTHING = object()
_SHARED: Any = _NOTHING  # a pool worker's copy of `shared` (set by _init_pool_worker)


def import_ray():
    """The `ray` module; InputError naming the extra when it is not installed."""
    try:
        import ray  # optional extra: imported only when the Ray backend is asked for
    except ImportError:
        raise InputError(f"backend 'ray': {RAY_MISSING}; expected backend local here") from None
    return ray


def add_backend_arguments(parser, *, same: str, address_note: str = "") -> None:
    """`--backend local|ray` and `--ray-address` of a command line (expertad-collect, expertad-eval-env);
    `same` says what the Ray backend leaves unchanged ("same dataset"), `address_note` adds to the
    address help (e.g. what every node must see)."""
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help=f"local: this machine's process pool; ray: Ray tasks (pip install -e '.[ray]'), {same}")
    parser.add_argument("--ray-address", default="",
                        help="with --backend ray: an existing cluster (auto, HOST:PORT, ray://HOST:10001"
                             f"{address_note}); empty: start a local Ray of --workers CPUs")


def check_backend(backend: str, workers: int) -> None:
    if backend not in BACKENDS:
        raise InputError(f"backend {backend!r}: expected {' | '.join(BACKENDS)}")
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers={workers!r}: expected an integer >= 1")


def _call(fn: Callable, task: Any, shared: Any) -> Any:
    return fn(task) if shared is _NOTHING else fn(task, shared)


def _init_pool_worker(setup: Callable[[], None] | None, has_shared: bool, shared: Any) -> None:
    global _SHARED
    _SHARED = shared if has_shared else _NOTHING  # this process's sentinel (pickling makes a new object)
    if setup is not None:
        setup()


def _pool_task(fn: Callable, task: Any) -> Any:
    return _call(fn, task, _SHARED)


def _ray_task(fn: Callable, task: Any, has_shared: bool, shared: Any, setup: Callable[[], None] | None) -> Any:
    if setup is not None:
        setup()
    return fn(task, shared) if has_shared else fn(task)


def map_tasks(
    fn: Callable, tasks: Sequence[Any], *, backend: str = "local", workers: int = 1, ray_address: str = "",
    shared: Any = _NOTHING, setup: Callable[[], None] | None = None,
    on_result: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """`[fn(t) for t in tasks]` (or `fn(t, shared)`), inline (local, workers=1), on a pool of
    `workers` spawned processes (local) or on Ray; see the module docstring."""
    check_backend(backend, workers)
    tasks = list(tasks)
    if backend == "ray":
        return _on_ray(fn, tasks, workers, ray_address, shared, setup, on_result)
    if workers == 1:
        results = []
        for i, task in enumerate(tasks):
            results.append(_call(fn, task, shared))
            if on_result is not None:
                on_result(i, results[-1])
        return results
    return _on_pool(fn, tasks, workers, shared, setup, on_result)


def _on_pool(fn, tasks, workers, shared, setup, on_result) -> list[Any]:
    results: dict[int, Any] = {}
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=_init_pool_worker,
                               initargs=(setup, shared is not _NOTHING, None if shared is _NOTHING else shared))
    try:
        futures: dict[Future, int] = {pool.submit(_pool_task, fn, task): i for i, task in enumerate(tasks)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=futures.__getitem__):
                i = futures[future]
                results[i] = future.result()
                if on_result is not None:
                    on_result(i, results[i])
    except BaseException:  # an error, Ctrl-C or SIGTERM: do not wait for the queued tasks
        for process in list((pool._processes or {}).values()):  # no public terminate before 3.14
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return [results[i] for i in range(len(tasks))]


def _on_ray(fn, tasks, workers, ray_address, shared, setup, on_result) -> list[Any]:
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        common = {"include_dashboard": False, "logging_level": logging.WARNING, "log_to_driver": True}
        if ray_address:
            ray.init(address=ray_address, **common)
        else:  # "local": a new local Ray, never one found on this machine
            ray.init(address="local", num_cpus=workers, **common)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        has_shared = shared is not _NOTHING  # the sentinel itself would not survive pickling
        shared_ref = ray.put(shared) if has_shared else None
        results: dict[int, Any] = {}
        in_flight: dict[Any, int] = {}
        queue = iter(enumerate(tasks))
        try:
            for i, task in queue:
                in_flight[remote.remote(fn, task, has_shared, shared_ref, setup)] = i
                if len(in_flight) >= workers:
                    break
            while in_flight:
                done, _ = ray.wait(list(in_flight), num_returns=1)
                for ref in done:
                    i = in_flight.pop(ref)
                    results[i] = ray.get(ref)
                    nxt = next(queue, None)
                    if nxt is not None:
                        in_flight[remote.remote(fn, nxt[1], has_shared, shared_ref, setup)] = nxt[0]
                    if on_result is not None:
                        on_result(i, results[i])
        except BaseException:
            for ref in in_flight:
                ray.cancel(ref, force=True)
            raise
        return [results[i] for i in range(len(tasks))]
    finally:
        if started:
            ray.shutdown()
