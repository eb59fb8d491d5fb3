"""Refuse checkpoints of another model shape, listing every mismatching key."""

from __future__ import annotations

from collections.abc import Mapping

from torch import Tensor

from arma.utils.errors import UserError


def check_state_shapes(expected: Mapping[str, Tensor], loaded: Mapping[str, Tensor], source: str) -> None:
    """Raise a user error (a ValueError) naming missing, unexpected and differently shaped keys."""
    missing = sorted(set(expected) - set(loaded))
    unexpected = sorted(set(loaded) - set(expected))
    shapes = [f"{k}: checkpoint {tuple(loaded[k].shape)} vs model {tuple(expected[k].shape)}"
              for k in sorted(set(expected) & set(loaded)) if tuple(expected[k].shape) != tuple(loaded[k].shape)]
    if missing or unexpected or shapes:
        lines = [f"{source}: checkpoint does not fit this model (another model.* config?)"]
        lines += [f"  shape mismatch {s}" for s in shapes]
        lines += [f"  missing in checkpoint: {k}" for k in missing]
        lines += [f"  unexpected in checkpoint: {k}" for k in unexpected]
        raise UserError("\n".join(lines))
