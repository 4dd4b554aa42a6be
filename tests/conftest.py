"""Session-wide test settings.

torch runs single-threaded in the test process. The model tests already did (tests/_model_obs.py
`one_thread`); the rest of the suite ran with torch's default of one intra-op thread per core, and
on a 2-core machine that is also running the suite's own subprocesses and collector workers (or
anything else) a small-tensor op then waits for a descheduled thread: forwards and PPO updates of the
tiny test models ran 10-30x slower (trainers/rl/learner.py `shutdown_collector` measures the same).
A test that cares about the thread count sets it itself (tests/test_ppo.py). Subprocesses the tests
start are not affected: they run as a user's command would.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
