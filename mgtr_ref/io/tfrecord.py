"""TFRecord files without TensorFlow: streaming, checksummed reading and atomic writing.

WOMD ships its scenes as TFRecord files. Each record is (all integers little-endian)::

    uint64 length | uint32 masked_crc32c(length bytes) | data[length] | uint32 masked_crc32c(data)

with CRC-32C (Castagnoli) and ``masked(c) = ((c >> 15) | (c << 17)) + 0xA282EAD8 (mod 2^32)``.
Reading is streaming: one record sits in memory at a time. Every failure names the file, the
record index and the byte offset where the record starts.

The checksum comes from ``google-crc32c`` (Google's C implementation, hardware accelerated):
a pure-Python CRC would run at a few MB/s, slower than parsing the scenes themselves.

Taught in notebook 01 (``notebooks/01_scenes.ipynb``).

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import os
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterator

import google_crc32c

from mgtr_ref.io.atomic import publish, temporary_beside

_HEADER = struct.Struct("<QI")  # length, masked crc of the length
_FOOTER = struct.Struct("<I")  # masked crc of the data
_MASK_DELTA = 0xA282EAD8


def masked_crc32c(data: bytes) -> int:
    """The TFRecord checksum of ``data``: CRC-32C, rotated right by 15 bits, plus a constant."""
    crc = google_crc32c.value(data)
    return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & 0xFFFFFFFF


class RecordError(ValueError):
    """A record that cannot be read. Names the file, the record index and its byte offset.

    ``framing_lost`` is True when the record's extent is unknown (broken header, truncation),
    so that no later record of the file can be located.
    """

    def __init__(self, path: str | os.PathLike, index: int, offset: int, reason: str,
                 framing_lost: bool = False):
        self.path, self.index, self.offset, self.reason = str(path), index, offset, reason
        self.framing_lost = framing_lost
        super().__init__(f"{self.path}: record {index} (byte offset {offset}): {reason}")


@dataclass
class Record:
    """One raw record: its position in the file and its payload."""
    index: int
    offset: int
    data: bytes


@dataclass
class SkipReport:
    """What an opt-in ``skip_corrupt`` read left out: one ``RecordError`` per skipped record."""
    records_read: int = 0
    skipped: list[RecordError] = field(default_factory=list)

    @property
    def num_skipped(self) -> int:
        return len(self.skipped)


def iter_records(path: str | os.PathLike, report: SkipReport | None = None) -> Iterator[Record]:
    """Yield the records of a TFRecord file one at a time, checking both CRCs.

    Raises ``FileNotFoundError`` for a missing file and ``RecordError`` for a truncated or
    corrupt record (after yielding every good record before it). With a ``report``, a record
    whose data checksum fails is skipped and noted in it instead; a broken header or a
    truncation is noted too and ends the read, since no later record can be located.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such TFRecord file")
    size = path.stat().st_size
    with open(path, "rb") as stream:
        index = offset = 0
        while offset < size:
            try:
                data = _read_one(stream, path, index, offset, size - offset)
            except RecordError as error:
                if report is None:
                    raise
                report.skipped.append(error)
                if error.framing_lost:
                    return  # nothing after this point can be located
                data = None
            if data is not None:
                yield Record(index, offset, data)
            index += 1
            offset = stream.tell()


def read_record_at(path: str | os.PathLike, index: int, offset: int) -> bytes:
    """The data of one record, found by the byte ``offset`` an ``iter_records`` pass gave
    (``index`` is only for error messages); both checksums are checked."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as stream:
        stream.seek(offset)
        return _read_one(stream, path, index, offset, size - offset)


def _read_one(stream: BinaryIO, path: Path, index: int, offset: int, remaining: int) -> bytes:
    """Read and check the record at the stream position (``remaining`` bytes are left)."""
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        raise RecordError(path, index, offset, f"truncated header: {len(header)} of "
                          f"{_HEADER.size} bytes before the end of the file", framing_lost=True)
    length, length_crc = _HEADER.unpack(header)
    if masked_crc32c(header[:8]) != length_crc:
        raise RecordError(path, index, offset, "length checksum mismatch (corrupt header, or "
                          "not a TFRecord file)", framing_lost=True)
    if length + _FOOTER.size > remaining - _HEADER.size:  # checked before allocating
        raise RecordError(path, index, offset, f"truncated record: {length} data bytes "
                          f"announced, {max(remaining - _HEADER.size - _FOOTER.size, 0)} present",
                          framing_lost=True)
    body = stream.read(length + _FOOTER.size)
    data, (data_crc,) = body[:length], _FOOTER.unpack(body[length:])
    if masked_crc32c(data) != data_crc:
        raise RecordError(path, index, offset, "data checksum mismatch (corrupt data)")
    return data


def frame_record(data: bytes) -> bytes:
    """The bytes of one TFRecord record holding ``data``."""
    length = struct.pack("<Q", len(data))
    return (length + struct.pack("<I", masked_crc32c(length)) + data
            + _FOOTER.pack(masked_crc32c(data)))


class TFRecordWriter:
    """Write records to ``path`` atomically: a temporary file, renamed into place on success.

    If anything fails before ``close()``, the temporary file is removed and a file already at
    ``path`` is left exactly as it was (``mgtr_ref.io.atomic``).

        with TFRecordWriter("scenes.tfrecord") as writer:
            writer.write(payload)
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp, self._target = temporary_beside(self.path)    # mgtr_ref.io.atomic
        self._tmp = Path(tmp)
        self._stream = os.fdopen(fd, "wb")
        self.num_records = 0

    def write(self, data: bytes) -> None:
        self._stream.write(frame_record(data))
        self.num_records += 1

    def close(self) -> None:
        self._stream.close()
        publish(self._tmp, self._target)

    def abort(self) -> None:
        self._stream.close()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "TFRecordWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def warn_skipped(report: SkipReport, path: str | os.PathLike) -> None:
    """Say loudly that records were skipped (used by the ``skip_corrupt`` readers)."""
    if report.skipped:
        first = report.skipped[0]
        warnings.warn(f"{path}: skipped {report.num_skipped} corrupt record(s), read "
                      f"{report.records_read}; first: {first}", stacklevel=3)
