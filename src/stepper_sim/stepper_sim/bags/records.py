"""The records of an MCAP chunk, walked and written in compiled code."""

from __future__ import annotations

import numpy as np

from stepper_control.jit import njit

__all__ = ["MESSAGE_HEADER", "message_records", "put_messages"]

MESSAGE_HEADER = np.dtype(
    [
        ("op", "u1"),
        ("length", "<u8"),
        ("channel", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)
"""The header of an MCAP Message record as a packed numpy record (31 bytes): opcode 0x05,
record length, channel id, sequence, log time and publish time [ns]."""


@njit(cache=True, _nrt=True)  # allocates
def message_records(buf):
    """(channel id, data offset, data length) of each Message record (opcode 0x05) among the
    records of an uncompressed MCAP chunk ``buf`` (uint8), in their order."""
    n = len(buf)
    out = np.empty((n // 31 + 1, 3), np.int64)
    i, count = 0, 0
    while i + 9 <= n:
        length = np.int64(0)
        for b in range(8):
            length |= np.int64(buf[i + 1 + b]) << (8 * b)
        if buf[i] == 5:
            out[count, 0] = np.int64(buf[i + 9]) | (np.int64(buf[i + 10]) << 8)
            out[count, 1] = i + 9 + 22
            out[count, 2] = length - 22
            count += 1
        i += 9 + length
    return out[:count]


@njit(cache=True, _nrt=True)  # slices
def put_messages(head, lengths, src, payload, out, at):
    """Message records into ``out`` (uint8) from byte ``at`` on, one after another: record i
    is its header ``head[i]`` (a :data:`MESSAGE_HEADER` as bytes) and the ``lengths[i]``
    bytes of ``payload`` from ``src[i]`` on (its CDR bytes). Returns the offset past the
    last record."""
    w = head.shape[1]
    for i in range(len(lengths)):
        n, p = lengths[i], src[i]
        out[at : at + w] = head[i]
        out[at + w : at + w + n] = payload[p : p + n]
        at += w + n
    return at
