"""torch's intra-op thread count: set it for a block, and restore it afterwards."""

from __future__ import annotations

import contextlib
from typing import Iterator

import torch

__all__ = ["keeping_thread_count"]


@contextlib.contextmanager
def keeping_thread_count(threads: int = 0) -> Iterator[None]:
    """Run the block with `threads` intra-op threads (0: leave the count as it is), and restore the
    count found on entry when the block ends.

    Why restore: torchrl 0.14 raises the count to all cores (`min(torchrl._THREAD_POOL_INIT, threads +
    workers)`) when a SerialEnv closes and when a multi-process collector shuts down (see
    trainers/rl/learner.py `shutdown_collector` for what that cost), and a trainer called as a
    function (`bc.train(cfg)` from a script or a test) must not leave its caller on its own count.
    """
    before = torch.get_num_threads()
    if threads:
        torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)
