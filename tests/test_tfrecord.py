"""TFRecord framing: checksums, streaming reads, corrupt input, atomic writes."""
import struct

import pytest

from mgtr_ref.io.tfrecord import (RecordError, SkipReport, TFRecordWriter, frame_record,
                                  iter_records, masked_crc32c)


def crc32c_reference(data: bytes) -> int:
    """Bitwise CRC-32C (Castagnoli, reflected 0x82F63B78): slow, but independent."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 if crc & 1 else 0)
    return crc ^ 0xFFFFFFFF


def test_crc32c_check_value_and_mask():
    assert crc32c_reference(b"123456789") == 0xE3069283
    for data in (b"", b"a", b"123456789", bytes(range(256)) * 3):
        crc = crc32c_reference(data)
        expected = (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF
        assert masked_crc32c(data) == expected


def _write(path, payloads):
    with TFRecordWriter(path) as writer:
        for p in payloads:
            writer.write(p)


def test_records_round_trip_with_offsets(tmp_path):
    payloads = [b"first", b"", b"x" * 10_000]
    _write(tmp_path / "a.tfrecord", payloads)
    records = list(iter_records(tmp_path / "a.tfrecord"))
    assert [r.data for r in records] == payloads
    assert [r.offset for r in records] == [0, 16 + 5, 16 + 5 + 16]


def test_missing_file_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.tfrecord"):
        list(iter_records(tmp_path / "nope.tfrecord"))


@pytest.mark.parametrize("cut", [3, 14, 30])
def test_truncated_file_names_record_and_offset(tmp_path, cut):
    data = frame_record(b"A" * 20) + frame_record(b"B" * 20)
    path = tmp_path / "t.tfrecord"
    path.write_bytes(data[:36 + cut])  # the second record starts at byte 36
    reader = iter_records(path)
    assert next(reader).data == b"A" * 20  # the good record before it still comes
    with pytest.raises(RecordError, match="truncated") as info:
        next(reader)
    assert (info.value.index, info.value.offset, info.value.path) == (1, 36, str(path))


def test_flipped_data_byte_is_a_checksum_error(tmp_path):
    data = bytearray(frame_record(b"hello world") * 2)
    data[27 + 12 + 3] ^= 0x01  # inside the second record's data
    path = tmp_path / "f.tfrecord"
    path.write_bytes(bytes(data))
    with pytest.raises(RecordError, match=r"record 1 \(byte offset 27\).*data checksum"):
        list(iter_records(path))


def test_flipped_length_byte_is_a_header_error(tmp_path):
    data = bytearray(frame_record(b"hello"))
    data[0] ^= 0x04
    path = tmp_path / "h.tfrecord"
    path.write_bytes(bytes(data))
    with pytest.raises(RecordError, match="record 0 .*length checksum"):
        list(iter_records(path))


def test_skip_mode_skips_corrupt_data_and_reports(tmp_path):
    frames = [frame_record(p) for p in (b"one", b"two", b"three")]
    broken = bytearray(frames[1])
    broken[13] ^= 0xFF
    path = tmp_path / "s.tfrecord"
    path.write_bytes(frames[0] + bytes(broken) + frames[2])
    report = SkipReport()
    assert [r.data for r in iter_records(path, report)] == [b"one", b"three"]
    assert report.num_skipped == 1 and report.skipped[0].index == 1


def test_skip_mode_stops_where_framing_is_lost(tmp_path):
    path = tmp_path / "s.tfrecord"
    path.write_bytes(frame_record(b"one") + frame_record(b"two")[:10])
    report = SkipReport()
    assert [r.data for r in iter_records(path, report)] == [b"one"]
    assert report.num_skipped == 1 and "truncated" in report.skipped[0].reason


def test_failed_write_leaves_existing_file_untouched(tmp_path):
    path = tmp_path / "keep.tfrecord"
    _write(path, [b"precious"])
    before = path.read_bytes()
    with pytest.raises(RuntimeError):
        with TFRecordWriter(path) as writer:
            writer.write(b"new")
            raise RuntimeError("simulated crash")
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]  # no partial file left behind


def test_header_layout_is_little_endian_length():
    framed = frame_record(b"abc")
    assert struct.unpack("<Q", framed[:8])[0] == 3 and framed[12:15] == b"abc"
