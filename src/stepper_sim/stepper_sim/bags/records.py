"""The records of an MCAP chunk, walked in compiled code."""

from __future__ import annotations

import numpy as np

from stepper_control.jit import njit

__all__ = ["message_records"]


@njit(cache=True)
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
