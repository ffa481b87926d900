"""The embedded bus's record: one classic CAN frame in 24 bytes, as the relay carries it.

Record (little endian): timestamp (float64, the sender's `time.time()`), arbitration ID (uint32),
flags (uint8: extended, remote, error), DLC (uint8), 2 pad bytes, 8 data bytes.
"""

from __future__ import annotations

import struct

RECORD = struct.Struct("<dIBB2x8s")
RECORD_SIZE = RECORD.size            # 24
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR = 1, 2, 4
