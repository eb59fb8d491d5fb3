"""Vectorised protobuf wire codec for repeated sub-messages of fixed byte layout.

A ``MapPoint`` with x, y and z set serializes to the same 27 bytes every time (three
tag bytes, three doubles), and an ``ObjectState`` with all ten fields set to 59 bytes.
A repeated field of n such messages is then n fixed-size entries (``key | size | body``)
that numpy reads or writes at once, instead of n Python attribute lookups per field.
Decoding verifies every key, size and tag byte; a container whose entries differ (a
field unset, an unknown field) falls back to attribute access, so the result is the same.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from google.protobuf.message import Message

_WIRE_TYPE = {"d": 1, "f": 5, "b": 0}  # fixed64, fixed32, varint
_VALUE_DTYPE = {"d": "<f8", "f": "<f4", "b": "u1"}
_LEN = 2  # length-delimited wire type


@dataclass(frozen=True)
class Layout:
    """A message whose fields are all set: (name, field number, "d" double | "f" float | "b" bool)."""

    fields: tuple[tuple[str, int, str], ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _, _ in self.fields)

    @cached_property
    def entry_dtype(self) -> np.dtype:
        """One repeated-field entry: key byte, size byte, then tag and value per field."""
        parts: list[tuple[str, str]] = [("key", "u1"), ("size", "u1")]
        for i, (_, _, kind) in enumerate(self.fields):
            parts += [(f"t{i}", "u1"), (f"v{i}", _VALUE_DTYPE[kind])]
        dtype = np.dtype(parts)
        if dtype.itemsize - 2 >= 128:
            raise ValueError("fixed layouts need a one-byte size")
        return dtype

    @property
    def body_size(self) -> int:
        return self.entry_dtype.itemsize - 2

    @cached_property
    def check_columns(self) -> np.ndarray:
        """Byte offsets in an entry of the size and of every tag, int64 [F+1]."""
        return np.array([self.entry_dtype.fields["size"][1]]
                        + [self.entry_dtype.fields[f"t{i}"][1] for i in range(len(self.fields))])

    @cached_property
    def check_bytes(self) -> np.ndarray:
        """Expected bytes at :attr:`check_columns`, uint8 [F+1]."""
        return np.array([self.body_size] + [self.tag(i) for i in range(len(self.fields))], np.uint8)

    def tag(self, i: int) -> int:
        _, number, kind = self.fields[i]
        return number << 3 | _WIRE_TYPE[kind]


POINT = Layout((("x", 1, "d"), ("y", 2, "d"), ("z", 3, "d")))
STATE = Layout((("center_x", 2, "d"), ("center_y", 3, "d"), ("center_z", 4, "d"), ("length", 5, "f"),
                ("width", 6, "f"), ("height", 7, "f"), ("heading", 8, "f"), ("velocity_x", 9, "f"),
                ("velocity_y", 10, "f"), ("valid", 11, "b")))


def field_keys(field_numbers: np.ndarray | int) -> np.ndarray:
    """Key bytes of length-delimited fields (field numbers below 16), uint8 like the input."""
    numbers = np.asarray(field_numbers, np.int64)
    if np.any((numbers < 1) | (numbers > 15)):
        raise ValueError(f"field numbers {np.unique(numbers).tolist()} need one-byte keys (1..15)")
    return (numbers << 3 | _LEN).astype(np.uint8)


def encode(layout: Layout, field_numbers: np.ndarray | int, values: np.ndarray) -> bytes:
    """Serialized repeated-field entries; ``values`` [n, F] in layout order, ``field_numbers`` int or [n].

    ``container.MergeFromString(...)`` of (a slice of) the result appends the messages.
    """
    entries = np.zeros(values.shape[0], layout.entry_dtype)  # [n]
    entries["key"] = field_keys(field_numbers)
    entries["size"] = layout.body_size
    for i in range(len(layout.fields)):
        entries[f"t{i}"] = layout.tag(i)
        entries[f"v{i}"] = values[:, i]
    return entries.tobytes()


def decode(containers: Sequence[Message], field_numbers: Sequence[int],
           layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Values of repeated field ``field_numbers[k]`` of ``containers[k]``, concatenated.

    Returns ``values`` float64 [sum n_k, F] in layout order and ``counts`` int64 [K].
    """
    item_size = layout.entry_dtype.itemsize
    counts = np.zeros(len(containers), np.int64)  # [K]
    blocks: list[bytes] = []
    fast = np.zeros(len(containers), bool)  # [K] block found at the expected size
    for k, (msg, number) in enumerate(zip(containers, field_numbers, strict=True)):
        n = len(getattr(msg, _field_name(msg, number)))
        counts[k] = n
        block = _block(msg.SerializeToString(), number, n * item_size) if n else b""
        if block is not None:
            blocks.append(block)
            fast[k] = True
    starts = np.concatenate([[0], np.cumsum(counts)])  # [K+1]
    entries = np.frombuffer(b"".join(blocks), layout.entry_dtype)  # [P_fast]
    found = counts[fast]  # [K_fast] entries per block, in block order
    owner = np.repeat(np.flatnonzero(fast), found)  # [P_fast] container of each entry
    block_start = np.repeat(np.cumsum(found) - found, found)  # [P_fast] offset of each entry's block
    rows = starts[owner] + np.arange(entries.shape[0]) - block_start  # [P_fast] output row of each entry
    raw = entries.view(np.uint8).reshape(-1, item_size)  # [P_fast, item_size]
    good = np.all(raw[:, layout.check_columns] == layout.check_bytes, axis=1)  # [P_fast]
    good &= raw[:, 0] == field_keys(np.asarray(field_numbers))[owner]
    fast[owner[~good]] = False
    keep = fast[owner]  # [P_fast] entries of containers decoded here
    values = np.zeros((int(starts[-1]), len(layout.fields)), np.float64)  # [P, F]
    values[rows[keep]] = np.stack([entries[f"v{i}"][keep] for i in range(len(layout.fields))], axis=1)
    for k in np.flatnonzero(~fast):
        values[starts[k]:starts[k + 1]] = _decode_slow(containers[k], field_numbers[k], layout)
    return values, counts


_FIELD_NAMES: dict[tuple[str, int], str] = {}


def _field_name(msg: Message, number: int) -> str:
    key = (msg.DESCRIPTOR.full_name, number)
    if key not in _FIELD_NAMES:
        _FIELD_NAMES[key] = msg.DESCRIPTOR.fields_by_number[number].name
    return _FIELD_NAMES[key]


def _decode_slow(msg: Message, number: int, layout: Layout) -> np.ndarray:
    """Attribute access of each sub-message, float64 [n, F]."""
    items = getattr(msg, _field_name(msg, number))
    return np.array([[getattr(item, name) for name in layout.names] for item in items],
                    np.float64).reshape(len(items), len(layout.fields))


def _block(data: bytes, number: int, size: int) -> bytes | None:
    """``size`` bytes from the first entry of field ``number`` of a serialized message; None if short."""
    pos = _field_offset(data, number)
    if pos is None or pos + size > len(data):
        return None
    return data[pos:pos + size]


def _field_offset(data: bytes, number: int) -> int | None:
    """Offset of the first top-level key of field ``number``, walking the fields before it."""
    pos = 0
    while pos < len(data):
        key, after = _varint(data, pos)
        if key >> 3 == number:
            return pos
        wire = key & 7
        if wire == 0:
            _, pos = _varint(data, after)
        elif wire == 1:
            pos = after + 8
        elif wire == 5:
            pos = after + 4
        elif wire == _LEN:
            size, pos = _varint(data, after)
            pos += size
        else:
            return None
    return None


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    """Decode a varint at ``pos``; returns (value, offset after it)."""
    value = shift = 0
    while pos < len(data):
        byte = data[pos]
        value |= (byte & 0x7F) << shift
        pos += 1
        if byte < 0x80:
            return value, pos
        shift += 7
    return value, pos
