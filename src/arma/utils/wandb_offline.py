"""Read an offline wandb run file (``offline-run-*/run-*.wandb``) without the wandb service: history rows,
summary and config, so tests and the tables can use wandb runs as a source.

The file is wandb's transaction log: a 7-byte header (``:W&B``, magic 0xBEE1, version 0), then LevelDB log
records in 32 KiB blocks (4-byte CRC-32 (zlib's, of the type byte and the payload), 2-byte length, 1-byte type:
full / first / middle / last), each payload a serialized ``wandb_internal_pb2.Record``.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

HEADER = b":W&B" + struct.pack("<HB", 0xBEE1, 0)
BLOCK = 32768
RECORD_HEADER = 7
FULL, FIRST, MIDDLE, LAST = 1, 2, 3, 4


@dataclass
class OfflineRun:
    """What a wandb run logged: one dict per history step, the last summary values, the config, and the exit code
    of a finished run (None: the run was never finished)."""

    history: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    exit_code: int | None = None


def iter_payloads(path: str | Path) -> list[bytes]:
    """The record payloads of a wandb transaction log; a bad header, CRC or framing fails naming the offset."""
    data = Path(path).read_bytes()
    if not data.startswith(HEADER):
        raise ValueError(f"{path}: not a wandb run file (header {data[:7]!r})")
    payloads, parts, pos = [], [], len(HEADER)
    while pos + RECORD_HEADER <= len(data):
        left = BLOCK - pos % BLOCK
        if left < RECORD_HEADER:  # block trailer: zero padding
            pos += left
            continue
        crc, length, kind = struct.unpack_from("<IHB", data, pos)
        if crc == 0 and length == 0 and kind == 0:  # zero-filled rest of a block
            pos += left
            continue
        chunk = data[pos + RECORD_HEADER:pos + RECORD_HEADER + length]
        if len(chunk) < length or zlib.crc32(bytes([kind]) + chunk) != crc:
            raise ValueError(f"{path}: corrupt record at byte {pos} (truncated or CRC mismatch)")
        parts.append(chunk)
        if kind in (FULL, LAST):
            payloads.append(b"".join(parts))
            parts = []
        pos += RECORD_HEADER + length
    return payloads


def _items(items: Any) -> dict[str, Any]:
    return {item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in items}


def read_offline_run(path: str | Path) -> OfflineRun:
    """History, summary, config and exit code of one offline run file."""
    from wandb.proto import wandb_internal_pb2

    run = OfflineRun()
    for payload in iter_payloads(path):
        record = wandb_internal_pb2.Record()
        record.ParseFromString(payload)
        kind = record.WhichOneof("record_type")
        if kind == "history":
            run.history.append(_items(record.history.item))
        elif kind == "summary":
            run.summary.update(_items(record.summary.update))
        elif kind == "config":
            run.config.update(_items(record.config.update))
        elif kind == "exit":
            run.exit_code = record.exit.exit_code
    return run
