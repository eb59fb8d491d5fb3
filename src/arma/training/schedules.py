"""Learning-rate schedules for ``stage.scheduler``: linear warm-up, optionally a hold at the peak, then cosine decay
to a floor over the rest of the run.

A factory that takes ``total_steps`` gets the run's optimizer steps from the stage when the config leaves it null
(``trainer.max_steps``, else ``max_epochs`` × batches per epoch: Lightning's ``estimated_stepping_batches``).
"""

from __future__ import annotations

import math

from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR

from arma.utils.errors import UserError


def warmup_cosine_factor(step: int, total_steps: int, warmup_steps: int, final_ratio: float,
                         hold_ratio: float = 0.0) -> float:
    """The lr multiplier after ``step`` optimizer steps: (step + 1) / warmup during warm-up, 1 for the next
    ``hold_ratio`` of the steps after it, then a half cosine from 1 to ``final_ratio`` at ``total_steps``, held there
    after."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    start = warmup_steps + round(hold_ratio * (total_steps - warmup_steps))
    progress = min(max(step - start, 0) / max(total_steps - start, 1), 1.0)
    return final_ratio + (1.0 - final_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def warmup_cosine(optimizer: Optimizer, total_steps: int | None = None, warmup_steps: int = 0,
                  final_ratio: float = 0.1, hold_ratio: float = 0.0) -> LambdaLR:
    """Step-wise warm-up + hold + cosine schedule (``stage.scheduler_interval=step``) over ``total_steps`` steps."""
    if total_steps is None or total_steps < 1:
        raise UserError(f"stage.scheduler.total_steps={total_steps!r}: must be a positive number of optimizer steps "
                        "(null takes the run's trainer.max_steps, or max_epochs × batches per epoch)")
    if not 0 <= warmup_steps < total_steps:
        raise UserError(f"stage.scheduler.warmup_steps={warmup_steps!r}: must be in [0, total_steps={total_steps})")
    if not 0.0 <= hold_ratio < 1.0:
        raise UserError(f"stage.scheduler.hold_ratio={hold_ratio!r}: must be in [0, 1)")
    if not 0.0 <= final_ratio <= 1.0:
        raise UserError(f"stage.scheduler.final_ratio={final_ratio!r}: must be in [0, 1]")
    return LambdaLR(optimizer,
                    lambda step: warmup_cosine_factor(step, total_steps, warmup_steps, final_ratio, hold_ratio))
