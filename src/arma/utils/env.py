"""Process environments for child processes."""

from __future__ import annotations

import os

# A leftover one of these makes any child process wait forever as a DDP worker.
DDP_ENV_VARS = frozenset({"LOCAL_RANK", "RANK", "WORLD_SIZE", "NODE_RANK", "GROUP_RANK", "LOCAL_WORLD_SIZE",
                          "MASTER_ADDR", "MASTER_PORT"})


def without_ddp_env(**extra: str) -> dict[str, str]:
    """The current environment without DDP variables, plus ``extra``."""
    return {**{k: v for k, v in os.environ.items() if k not in DDP_ENV_VARS}, **extra}
