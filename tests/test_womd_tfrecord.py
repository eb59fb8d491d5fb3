"""TFRecord framing: CRCs, gzip detection, and every kind of broken file."""

from __future__ import annotations

import gzip
import pickle
import struct
from pathlib import Path

import google_crc32c
import pytest

from arma.data.womd.tfrecord import RecordError, frame, iter_records, masked_crc, read_records, write_records

RECORDS = [b"first", b"", bytes(range(256)) * 300, b"last"]


def test_masked_crc_matches_the_published_check_value() -> None:
    crc = 0xE3069283  # CRC-32C of b"123456789" (the standard check value)
    assert google_crc32c.value(b"123456789") == crc
    assert masked_crc(b"123456789") == (((crc >> 15) | (crc << 17)) + 0xA282EAD8) % 2**32
    assert frame(b"")[-4:] == struct.pack("<I", 0xA282EAD8)  # CRC of no bytes is 0: only the mask delta


def test_frame_layout() -> None:
    data = b"payload"
    rec = frame(data)
    assert struct.unpack_from("<Q", rec)[0] == len(data)
    assert struct.unpack_from("<I", rec, 8)[0] == masked_crc(rec[:8])
    assert rec[12:12 + len(data)] == data
    assert struct.unpack_from("<I", rec, 12 + len(data))[0] == masked_crc(data)


@pytest.mark.parametrize("compress", [False, True])
def test_round_trip_plain_and_gzip(tmp_path: Path, compress: bool) -> None:
    path = tmp_path / "records.bin"  # no .gz suffix: detection is by magic bytes
    assert write_records(path, RECORDS, gzip=compress) == len(RECORDS)
    assert (path.read_bytes()[:2] == b"\x1f\x8b") is compress
    out = list(read_records(path))
    assert out == RECORDS
    assert all(type(r) is bytes for r in out)
    assert [i for i, _ in iter_records(path)] == [0, 1, 2, 3]


def test_gzip_written_by_the_standard_library_is_read(tmp_path: Path) -> None:
    path = tmp_path / "std.tfrecord.gz"
    path.write_bytes(gzip.compress(b"".join(frame(r) for r in RECORDS)))
    assert list(read_records(path)) == RECORDS


def test_gzip_output_is_deterministic(tmp_path: Path) -> None:
    """Equal records give equal bytes: the gzip header holds no clock (mtime 0) and no file name."""
    write_records(tmp_path / "a", RECORDS, gzip=True)
    write_records(tmp_path / "b", RECORDS, gzip=True)
    data = (tmp_path / "a").read_bytes()
    assert data == (tmp_path / "b").read_bytes()
    assert data[:3] == b"\x1f\x8b\x08"  # magic, deflate
    assert data[3] == 0, f"header flags {data[3]:#04x} (0x08: a file name is stored)"
    assert data[4:8] == b"\0\0\0\0", f"header mtime {struct.unpack('<I', data[4:8])[0]} is not 0"
    assert gzip.decompress(data) == b"".join(frame(r) for r in RECORDS)


def _corrupt(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def _offset(record: int) -> int:
    """Byte offset of a record of RECORDS in an uncompressed file."""
    return sum(len(frame(r)) for r in RECORDS[:record])


def test_data_crc_mismatch_names_file_and_record_and_can_be_skipped(tmp_path: Path) -> None:
    path = tmp_path / "bad.tfrecord"
    write_records(path, RECORDS)
    _corrupt(path, _offset(2) + 12 + 100)  # inside record 2's data
    with pytest.raises(RecordError, match=r"bad\.tfrecord: record 2: data CRC mismatch") as info:
        list(read_records(path))
    assert info.value.index == 2 and info.value.recoverable
    errors: list[RecordError] = []
    assert list(read_records(path, on_error=errors.append)) == [RECORDS[0], RECORDS[1], RECORDS[3]]
    assert [e.index for e in errors] == [2]


def test_length_crc_mismatch_ends_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.tfrecord"
    write_records(path, RECORDS)
    _corrupt(path, _offset(1) + 3)  # record 1's length bytes
    with pytest.raises(RecordError, match="record 1: length CRC mismatch"):
        list(read_records(path))
    errors: list[RecordError] = []
    assert list(read_records(path, on_error=errors.append)) == [RECORDS[0]]
    assert len(errors) == 1 and not errors[0].recoverable


@pytest.mark.parametrize(("cut", "reason"), [(5, "truncated header"), (12 + 7, "truncated record")])
def test_truncated_file(tmp_path: Path, cut: int, reason: str) -> None:
    path = tmp_path / "short.tfrecord"
    write_records(path, RECORDS)
    path.write_bytes(path.read_bytes()[:_offset(2) + cut])
    with pytest.raises(RecordError, match=f"short.tfrecord: record 2: {reason}"):
        list(read_records(path))
    errors: list[RecordError] = []
    assert list(read_records(path, on_error=errors.append)) == RECORDS[:2]
    assert [(e.index, e.recoverable) for e in errors] == [(2, False)]


def test_truncated_gzip_stream(tmp_path: Path) -> None:
    path = tmp_path / "short.tfrecord.gz"
    write_records(path, RECORDS, gzip=True)
    path.write_bytes(path.read_bytes()[:-30])
    with pytest.raises(RecordError, match="short.tfrecord.gz: record .*(broken gzip|truncated)"):
        list(read_records(path))


def test_record_error_survives_pickling() -> None:
    err = pickle.loads(pickle.dumps(RecordError("f.tfrecord", 4, "why", field="tracks", recoverable=False)))
    assert (err.path, err.index, err.reason, err.field) == ("f.tfrecord", 4, "why", "tracks")
    assert not err.recoverable
    assert str(err) == "f.tfrecord: record 4, field 'tracks': why"
