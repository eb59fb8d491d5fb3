"""The one exception type of a user's mistake, which the entry points answer in one line (``arma.utils.cli``).

:class:`UserError` is a config value that does not fit, a checkpoint of the wrong stage, an evaluation, variant,
scene or injection target that does not exist; :class:`MissingInputError` is a file or folder the user named (or a
command of arma should have made) that is not there. Each message starts with the key or the path at fault and,
where there is one, names the command that fixes it. ``UserError`` is a ``ValueError`` and ``MissingInputError``
also a ``FileNotFoundError``, so callers that catch those keep working.
"""

from __future__ import annotations


class UserError(ValueError):
    """A user's mistake; the message names the key or path at fault (and the command that fixes it, if any)."""


class MissingInputError(UserError, FileNotFoundError):
    """A checkpoint, cache, list or folder the user pointed to (or should have built) that is not there."""
