"""One-line answers to user errors in the entry points: ``error: <message>`` on stderr and exit status 2.

A user error is a config that does not fit its schema or a package's own checks (``ConfigError``,
``ModelConfigError``, ``SpeedConfigError``), a checkpoint that is not a trained stage (``CheckpointError``), or a
file the user named that is not there (a ``FileNotFoundError`` raised by arma with its message; one raised by the
operating system carries an errno and is a bug). Anything else is a bug and keeps its traceback;
``HYDRA_FULL_ERROR=1`` shows the traceback of a user error too.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

EXIT_USER_ERROR = 2


def is_user_error(err: BaseException) -> bool:
    """Whether ``err`` answers a user's mistake (see the module docstring) rather than a bug."""
    from arma.config import ConfigError
    from arma.models.checkpoint import CheckpointError
    from arma.models.config import ModelConfigError
    from arma.models.fast import SpeedConfigError

    if isinstance(err, FileNotFoundError):
        return err.errno is None
    return isinstance(err, ConfigError | ModelConfigError | SpeedConfigError | CheckpointError)


@contextmanager
def user_errors() -> Iterator[None]:
    """Around an entry point's work: a user error prints ``error: <message>`` and exits with status 2."""
    try:
        yield
    except Exception as err:
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or not is_user_error(err):
            raise
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None
