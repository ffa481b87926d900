"""The embedded bus's record: one classic CAN frame in 24 bytes, as the relay carries it, and the
record of a python-can frame and back (`msg` is a `can.Message`).

Record (little endian): timestamp (float64, the sender's `time.time()`), arbitration ID (uint32),
flags (uint8: extended, remote, error), DLC (uint8), 2 pad bytes, 8 data bytes.
"""

from __future__ import annotations

import struct

RECORD = struct.Struct("<dIBB2x8s")
RECORD_SIZE = RECORD.size            # 24
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR = 1, 2, 4


def flags_of(msg) -> int:
    """The record flags of a python-can frame."""
    return ((FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_REMOTE if msg.is_remote_frame else 0)
            | (FLAG_ERROR if msg.is_error_frame else 0))


def record_of(msg, stamp: float) -> bytes:
    """The record of a classic python-can frame, stamped `stamp` (a remote frame: its DLC, zero data)."""
    return RECORD.pack(stamp, msg.arbitration_id, flags_of(msg), msg.dlc, bytes(msg.data))


def message_of(stamp: float, frame_id: int, flags: int, data: bytes, rx: bool = True):
    """The `can.Message` of one frame given by its record's fields (`data`: its DLC bytes)."""
    import can          # here, not at the top: the relay process reads records without python-can

    return can.Message(timestamp=stamp, arbitration_id=frame_id, is_extended_id=bool(flags & FLAG_EXTENDED),
                       is_remote_frame=bool(flags & FLAG_REMOTE), is_error_frame=bool(flags & FLAG_ERROR),
                       dlc=len(data), data=None if flags & FLAG_REMOTE else data, is_rx=rx, check=False)
