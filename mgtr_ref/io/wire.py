"""Vectorised protobuf codec for small messages of fixed-width scalar fields.

A WOMD scene holds ~20,000 ``MapPoint`` and ~8,000 ``ObjectState`` messages. Turning each into
a Python object costs more than everything else in reading a scene, so the schema hands us
their serialized bytes (``womd_schema.FLAT_MESSAGES``) and this module decodes all of them at
once: one NumPy pass per field *position*, vectorised over the messages.

Protobuf wire format, as far as it is needed here: a message is a sequence of
``tag, value`` pairs, ``tag = (field_number << 3) | wire_type``; wire type 1 is 8 little-endian
bytes (double), 5 is 4 bytes (float), 0 is a varint (bool: one byte). Fields may come in any
order or be absent (then they take their default, 0). Tags of field numbers < 16 fit in one
byte; anything else (larger numbers, multi-byte varints, unknown fields) makes ``decode_flat``
raise ``NotFlat``, and the caller falls back to the protobuf parser.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from google.protobuf.message import DecodeError

# field kind -> (wire type, value width in bytes, little-endian NumPy dtype)
_KINDS = {"double": (1, 8, "<f8"), "float": (5, 4, "<f4"), "bool": (0, 1, "u1")}

# A layout: the message's fields as (field number, proto field name, kind).
Layout = Sequence[tuple[int, str, str]]

MAP_POINT_LAYOUT: Layout = ((1, "x", "double"), (2, "y", "double"), (3, "z", "double"))
OBJECT_STATE_LAYOUT: Layout = (
    (2, "center_x", "double"), (3, "center_y", "double"), (4, "center_z", "double"),
    (5, "length", "float"), (6, "width", "float"), (7, "height", "float"),
    (8, "heading", "float"), (9, "velocity_x", "float"), (10, "velocity_y", "float"),
    (11, "valid", "bool"))


class NotFlat(ValueError):
    """The bytes are not (or not only) the fixed-width fields of the layout."""


def decode_flat(blobs: Sequence[bytes], layout: Layout) -> dict[str, np.ndarray]:
    """Decode serialized messages into one column per field: name -> (M,) array.

    Absent fields are 0. Raises ``NotFlat`` on anything outside the layout.
    """
    count = len(blobs)
    lengths = np.fromiter(map(len, blobs), np.int64, count)  # (M,)
    buf = np.frombuffer(b"".join(blobs), np.uint8)  # all messages back to back
    ends = np.cumsum(lengths)  # (M,)
    cursor = ends - lengths  # (M,) read position inside each message
    columns = {name: np.zeros(count, np.dtype(_KINDS[kind][2]).newbyteorder("="))
               for _, name, kind in layout}
    by_tag = {(number << 3) | _KINDS[kind][0]: (name, kind) for number, name, kind in layout}
    while True:
        active = np.flatnonzero(cursor < ends)  # messages with fields left
        if active.size == 0:
            return columns
        pos = cursor[active]  # (M',)
        tags = buf[pos]  # (M',)
        step = np.zeros(active.size, np.int64)  # bytes consumed by this field, per message
        for tag in np.unique(tags):
            if int(tag) not in by_tag:
                raise NotFlat(f"unexpected tag byte 0x{int(tag):02x}")
            name, kind = by_tag[int(tag)]
            _, width, dtype = _KINDS[kind]
            sel = np.flatnonzero(tags == tag)
            start = pos[sel] + 1  # (m,) first value byte
            if np.any(start + width > ends[active[sel]]):
                raise NotFlat(f"field '{name}' runs past the end of its message")
            raw = buf[start[:, None] + np.arange(width)]  # (m, width)
            values = raw.copy().view(dtype)[:, 0]  # (m,)
            if kind == "bool" and np.any(values > 1):
                raise NotFlat(f"field '{name}' is not a one-byte bool")
            columns[name][active[sel]] = values
            step[sel] = 1 + width
        cursor[active] += step


def decode_flat_or_parse(blobs: Sequence[bytes], layout: Layout, message_class) -> dict:
    """``decode_flat``, falling back to the protobuf parser for messages it cannot take.

    Raises ``NotFlat`` only when the protobuf parser refuses the bytes too.
    """
    try:
        return decode_flat(blobs, layout)
    except NotFlat:
        try:
            messages = [message_class.FromString(blob) for blob in blobs]
        except DecodeError as error:
            raise NotFlat(f"corrupt {message_class.DESCRIPTOR.name} message ({error})") from None
        return {name: np.array([getattr(m, name) for m in messages],
                               np.dtype(_KINDS[kind][2]).newbyteorder("="))
                for _, name, kind in layout}


def encode_flat(columns: dict[str, np.ndarray], layout: Layout) -> list[bytes]:
    """Serialize M messages, every field written, from name -> (M,) arrays."""
    parts = []
    for number, name, kind in layout:
        wire_type, width, dtype = _KINDS[kind]
        parts += [(f"t{number}", "u1"), (name, dtype)]
    count = len(columns[layout[0][1]])
    records = np.zeros(count, np.dtype(parts))  # (M,) packed, no alignment padding
    for number, name, kind in layout:
        records[f"t{number}"] = (number << 3) | _KINDS[kind][0]
        records[name] = columns[name]
    size = records.dtype.itemsize
    data = records.tobytes()
    return [data[i:i + size] for i in range(0, len(data), size)]
