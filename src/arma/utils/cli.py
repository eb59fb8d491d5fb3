"""One-line answers to user errors in the entry points: ``error: <message>`` on stderr and exit status 2.

A user error is an :class:`arma.utils.errors.UserError` (a config or checkpoint error, a missing input, an unknown
scene or injection target), raised directly or by a class that Hydra instantiates (Hydra wraps it in an
``InstantiationException``). Anything else is a bug and keeps its traceback; ``HYDRA_FULL_ERROR=1`` shows the
traceback of a user error too.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from hydra.errors import InstantiationException

from arma.utils.errors import UserError

EXIT_USER_ERROR = 2


def user_error(err: BaseException) -> UserError | None:
    """The user error ``err`` is, or that Hydra's instantiation wrapped in it; None for a bug."""
    if isinstance(err, InstantiationException):
        err = err.__cause__
    return err if isinstance(err, UserError) else None


@contextmanager
def user_errors() -> Iterator[None]:
    """Around an entry point's work: a user error prints ``error: <message>`` and exits with status 2."""
    try:
        yield
    except Exception as err:
        found = user_error(err)
        if found is None or os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        print(f"error: {found}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None
