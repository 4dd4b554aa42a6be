"""How every command of the project ends on Ctrl-C and SIGTERM (the trainers, evaluation, collection).

    return run_interruptible(body, "expertad-collect")   # body() -> exit status; 130 / 143 on a signal

    with interrupt_on_signals() as seen:   # SIGINT and SIGTERM raise Interrupted in the main thread
        ...                                # `finally` blocks shut collectors, pools and envs down
    # code that caught the interrupt itself (a trainer: checkpoint, return): seen.exit_status

Python's default SIGTERM action kills the process at once: no `finally` runs, so worker processes
(collectors, pools) are left to notice on their own, and nothing is checkpointed. Raising instead
lets the command clean up and exit with the shell's convention, 128 + the signal number. Here
(envs/), not under trainers/, because `expertad-collect` needs it too and envs never import trainers.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
from contextlib import contextmanager
from typing import Callable, Iterator

__all__ = ["Interrupted", "SignalsSeen", "interrupt_on_signals", "signals_seen", "exit_status_of", "run_interruptible",
           "EXIT_INTERRUPTED"]

EXIT_INTERRUPTED = 128 + signal.SIGINT  # 130: Ctrl-C
# After a signal, the command has this long to clean up (checkpoint, shut collectors and pools down)
# before a watchdog kills its worker processes and ends it with the signal's status; a second
# signal ends it at once. A clean-up that hangs (a torchrl weight-sync queue waiting on a dead
# worker, a pool that never joins) then still ends the process.
GRACE_S = float(os.environ.get("EXPERTAD_EXIT_GRACE_S", "60"))


def _force_exit(signum: int, why: str) -> None:
    print(f"interrupted (signal {signal.Signals(signum).name}): {why}; killing worker processes and exiting",
          file=sys.stderr, flush=True)
    for child in multiprocessing.active_children():
        try:
            child.kill()
        except Exception:  # noqa: BLE001 - already gone; nothing else to do on the way out
            pass
    os._exit(128 + signum)


def _arm_watchdog(signum: int, seen: "SignalsSeen") -> None:
    if seen.watchdog is not None:  # a second signal: do not wait for the clean-up
        _force_exit(signum, "second signal")
    seen.watchdog = threading.Timer(GRACE_S, _force_exit, args=(signum, f"clean-up took over {GRACE_S:.0f} s"))
    seen.watchdog.daemon = True
    seen.watchdog.start()


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM, raised in the main thread; `exit_status` is 128 + the signal number.
    A KeyboardInterrupt, so code that handles Ctrl-C (checkpoint, then stop) handles SIGTERM too."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        super().__init__(f"signal {signal.Signals(signum).name}")
        self.signum = int(signum)

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


def exit_status_of(err: KeyboardInterrupt) -> int:
    """130 for a plain Ctrl-C, 128 + the signal number for an Interrupted."""
    return err.exit_status if isinstance(err, Interrupted) else EXIT_INTERRUPTED


class SignalsSeen:
    """What `interrupt_on_signals` saw: `signum` of the last signal (None: none), `exit_status`."""

    signum: int | None = None
    watchdog: threading.Timer | None = None  # armed by the first signal (GRACE_S)

    @property
    def exit_status(self) -> int | None:
        return None if self.signum is None else 128 + self.signum


_current = SignalsSeen()


@contextmanager
def interrupt_on_signals() -> Iterator[SignalsSeen]:
    """SIGINT and SIGTERM raise Interrupted while inside (main thread only; elsewhere only the
    default handlers). The yielded SignalsSeen tells a caller whose code caught the interrupt (a
    trainer that checkpoints and returns) which exit status to end with."""
    global _current
    seen = SignalsSeen()
    if threading.current_thread() is not threading.main_thread():
        yield seen
        return
    outer, _current = _current, seen

    def _raise(signum, frame):
        seen.signum = int(signum)
        _arm_watchdog(int(signum), seen)
        raise Interrupted(signum)

    previous = {s: signal.signal(s, _raise) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield seen
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _current = outer


def signals_seen() -> SignalsSeen:
    """The SignalsSeen of the innermost active `interrupt_on_signals` (an empty one outside)."""
    return _current


def run_interruptible(fn: Callable[[], int], prog: str) -> int:
    """`fn()` (a command's body, returning its exit status) with SIGINT / SIGTERM raising
    Interrupted; an interrupt ends it with 130 / 143 and one line on stderr. An exception that a
    signal caused on its way out (torchrl's collector start-up turns a KeyboardInterrupt into a
    RuntimeError) counts as the interrupt; any other exception keeps its traceback."""
    with interrupt_on_signals() as seen:
        try:
            return fn()
        except KeyboardInterrupt as err:
            print(f"{prog}: interrupted ({err or 'Ctrl-C'})", file=sys.stderr)
            return exit_status_of(err)
        except Exception as err:
            if seen.exit_status is None:
                raise
            print(f"{prog}: interrupted (signal {signal.Signals(seen.signum).name}; then "
                  f"{type(err).__name__}: {' '.join(str(err).split())[:200]})", file=sys.stderr)
            return seen.exit_status
