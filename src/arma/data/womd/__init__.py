"""Waymo Open Motion Dataset: Scenario TFRecords <-> Scene, and sim-agents submissions, without TensorFlow."""

from __future__ import annotations

import importlib
from typing import Any

# Imported on first use, so that ``python -m arma.data.womd.proto.compile`` runs without generated code.
_LAZY = {
    "read_scenarios": "arma.data.womd.reader",
    "ReadReport": "arma.data.womd.reader",
    "write_scenarios": "arma.data.womd.writer",
    "RecordError": "arma.data.womd.tfrecord",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_LAZY[name]), name)
