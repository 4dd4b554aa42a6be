"""The one base class of errors a user can make (bad config, missing or wrong file, bad argument).

Command-line entry points catch `InputError` only: they print its one-line message and exit with
status 2. Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = ["InputError", "EXIT_BAD_INPUT"]

EXIT_BAD_INPUT = 2  # exit status of every CLI on an InputError


class InputError(ValueError):
    """A mistake in what the user gave: the message names the value and what was expected."""
