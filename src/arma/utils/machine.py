"""What a figure or a model was measured or trained on: the CPU model, the flags that decide its speed, cores, the
torch version, and a short kind that names machines of the same speed class."""

from __future__ import annotations

import os
import platform
import re
from pathlib import Path
from typing import Any

SPEED_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")  # in rising order: the last one present names the kind


def cpuinfo() -> tuple[str, set[str]]:
    """The CPU model name and its flags, from /proc/cpuinfo (Linux); else the platform's processor name."""
    path = Path("/proc/cpuinfo")
    if not path.is_file():
        return platform.processor() or platform.machine(), set()
    text = path.read_text()
    model = re.search(r"^model name\s*:\s*(.+)$", text, re.MULTILINE)
    flags = re.search(r"^flags\s*:\s*(.+)$", text, re.MULTILINE)
    return (model.group(1).strip() if model else platform.machine()), set(flags.group(1).split() if flags else ())


def machine() -> dict[str, Any]:
    """CPU model, speed flags, logical cores, torch version, and the machine kind (``<cores>cpu-<top flag>``)."""
    import torch

    model, flags = cpuinfo()
    present = [f for f in SPEED_FLAGS if f in flags]
    cores = os.cpu_count() or 1
    kind = f"{cores}cpu-{present[-1].replace('_', '') if present else platform.machine().lower()}"
    return {"kind": kind, "cpu": model, "flags": present, "cores": cores, "torch": torch.__version__}
