"""CPU floating-point mode for the model: denormal floats flushed to zero.

Why: on x86 CPUs an arithmetic op that reads or produces a denormal float (|x| < 1.2e-38 in
float32) takes a slow microcode path, many times the normal cost. Expert-ADS meets them on real
observations inside its ops (intermediate values such as exponentials of strongly negative
scores; no module's output held a denormal when we checked, so they live within the ops).
Measured on one thread, interleaved in one process: a batch-128 forward of a freshly initialised
Expert-ADS on observations collected from highway took 2.6-2.7 s with denormals and 0.18-0.25 s
flushed, random observations about 0.13 s either way; `expertad-bench train` shows the effect on
a whole PPO update and on BC. Flushing changes only values below 1.2e-38 (to 0), far under
anything the model's outputs resolve.

The mode (FTZ and DAZ bits of the SSE control register) belongs to a thread; threads started
afterwards inherit it. `ensure_flush_denormals()` is called by every model forward, so each thread
that runs the model (a trainer, a collector or evaluation worker, a Ray task) sets it once; the
trainers' entry points also call it before torch starts its intra-op threads.
"""

from __future__ import annotations

import threading

import torch

__all__ = ["flush_denormals", "ensure_flush_denormals"]

_thread = threading.local()


def flush_denormals() -> bool:
    """Flush denormals to zero on the calling thread (and the threads it starts from now on).
    Returns False where the CPU has no such mode (then nothing changes)."""
    _thread.done = True
    return bool(torch.set_flush_denormal(True))


def ensure_flush_denormals() -> None:
    """`flush_denormals()` once per thread (cheap to call on every forward)."""
    if not getattr(_thread, "done", False):
        flush_denormals()
