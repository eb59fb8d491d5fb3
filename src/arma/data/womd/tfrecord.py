"""TFRecord framing without TensorFlow: read and write length-prefixed, CRC-checked records.

A record is ``uint64 length | uint32 masked_crc(length) | data | uint32 masked_crc(data)``
(little endian), with CRC-32C masked as ``((crc >> 15) | (crc << 17)) + 0xa282ead8``.
Gzip-compressed files (``.gz`` or TensorFlow's ``GZIP`` option) are detected by their
magic bytes and read transparently.
"""

from __future__ import annotations

import gzip as _gzip
import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import BinaryIO

import google_crc32c

_MASK_DELTA = 0xA282EAD8
_GZIP_MAGIC = b"\x1f\x8b"
_HEADER = struct.Struct("<QI")  # length, masked crc of the 8 length bytes
_CRC = struct.Struct("<I")


class RecordError(ValueError):
    """A record is unusable; names the file, the record index (0-based) and the reason.

    ``recoverable`` is False when the framing is lost (bad length, truncation, broken
    gzip stream): no later record of the file can be read.
    """

    def __init__(self, path: str | os.PathLike, index: int, reason: str, field: str | None = None,
                 recoverable: bool = True):
        self.path = str(path)
        self.index = index
        self.reason = reason
        self.field = field
        self.recoverable = recoverable
        where = f", field {field!r}" if field else ""
        super().__init__(f"{self.path}: record {index}{where}: {reason}")

    def __reduce__(self) -> tuple[type, tuple[object, ...]]:
        return RecordError, (self.path, self.index, self.reason, self.field, self.recoverable)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready description (for prepare summaries)."""
        return {"file": self.path, "record": self.index, "field": self.field, "reason": self.reason}


ErrorHandler = Callable[[RecordError], None]


def masked_crc(data: bytes) -> int:
    """TFRecord's masked CRC-32C of ``data``."""
    crc = google_crc32c.value(data)
    return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & 0xFFFFFFFF


@contextmanager
def _open(path: Path) -> Iterator[BinaryIO]:
    """The file's record stream, decompressed when it starts with the gzip magic."""
    with open(path, "rb") as raw:
        compressed = raw.read(2) == _GZIP_MAGIC
        raw.seek(0)
        if not compressed:
            yield raw
            return
        with _gzip.GzipFile(fileobj=raw, mode="rb") as stream:
            yield stream  # type: ignore[misc]


def iter_records(path: str | os.PathLike,
                 on_error: ErrorHandler | None = None) -> Iterator[tuple[int, bytes]]:
    """Yield ``(record index, data)`` for every record of a TFRecord file, CRCs verified.

    A bad record raises :class:`RecordError`, or, when ``on_error`` is given, is passed to it
    and skipped; after an unrecoverable error (lost framing) the file ends there.
    A zero-length record is valid framing and is yielded as ``b""``.
    """
    path = Path(path)
    with _open(path) as f:
        index = 0
        while True:
            try:
                data = _read_one(f, path, index)
            except RecordError as err:
                if on_error is None:
                    raise
                on_error(err)
                if not err.recoverable:
                    return
                index += 1
                continue
            if data is None:
                return
            yield index, data
            index += 1


def read_records(path: str | os.PathLike, on_error: ErrorHandler | None = None) -> Iterator[bytes]:
    """The data of every record (see :func:`iter_records`)."""
    for _, data in iter_records(path, on_error):
        yield data


def _read_one(f: BinaryIO, path: Path, index: int) -> bytes | None:
    """The next record's data, None at a clean end of file."""
    try:
        header = f.read(_HEADER.size)
        if not header:
            return None
        if len(header) < _HEADER.size:
            raise RecordError(path, index, f"truncated header ({len(header)} of {_HEADER.size} bytes)",
                              recoverable=False)
        length, length_crc = _HEADER.unpack(header)
        if masked_crc(header[:8]) != length_crc:
            raise RecordError(path, index, "length CRC mismatch (corrupt header)", recoverable=False)
        body = f.read(length + _CRC.size)
    except (EOFError, OSError, zlib.error) as err:
        raise RecordError(path, index, f"broken gzip stream: {err}", recoverable=False) from err
    if len(body) < length + _CRC.size:
        raise RecordError(path, index, f"truncated record (expected {length} data bytes + 4 CRC bytes, "
                                       f"got {len(body)} bytes)", recoverable=False)
    data = body[:length]
    if masked_crc(data) != _CRC.unpack_from(body, length)[0]:
        raise RecordError(path, index, "data CRC mismatch (corrupt record)")
    return data


def frame(data: bytes) -> bytes:
    """One record's bytes: header, data and CRC."""
    length = struct.pack("<Q", len(data))
    return length + _CRC.pack(masked_crc(length)) + data + _CRC.pack(masked_crc(data))


def write_records(path: str | os.PathLike, records: Iterable[bytes], gzip: bool = False) -> int:
    """Write ``records`` as a TFRecord file, atomically (gzip with a fixed header if asked); returns count."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as raw:
            count = _write_stream(raw, records, gzip)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return count


def _write_stream(raw: BinaryIO, records: Iterable[bytes], gzip: bool) -> int:
    with ExitStack() as stack:
        out = raw if not gzip else stack.enter_context(_gzip.GzipFile(fileobj=raw, mode="wb", mtime=0,
                                                                       filename=""))
        count = 0
        for data in records:
            out.write(frame(data))
            count += 1
    return count
