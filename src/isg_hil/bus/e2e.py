"""The AUTOSAR E2E profile 2 CRC of one message, at table speed, as cantools defines it.

`cantools.autosar.compute_profile2_crc` is the definition: CRC-8H2F over payload bytes 1..n-1
and the data ID, computed bit by bit in pure Python (crccheck), about 12 us a frame. The plant and
the HCU compute it for every frame they send and receive, which at a time scale of 10 was a
fifth of the HCU's CPU time.

A CRC over a fixed length is affine over GF(2): crc(x ^ y) = crc(x) ^ crc(y) ^ crc(0). So the
contribution of every single bit of every byte position is asked from cantools once, and a frame's
CRC is crc(0) XOR the contribution of each of its bytes: one table lookup per byte.
`tests/test_bus_contract.py` checks the tables against cantools on random payloads.
"""

from __future__ import annotations

COUNTER_MODULO = 16          # profile 2's alive counter: 4 bits


class Profile2Crc:
    """`crc(payload)` equals `compute_profile2_crc(payload, data_id)` for payloads of `length` bytes."""

    def __init__(self, data_id: int, length: int):
        if length < 2:
            raise ValueError("E2E profile 2 needs at least 2 bytes")
        from cantools.autosar.end_to_end import compute_profile2_crc   # (cantools imports python-can)

        self.data_id, self.length = data_id, length
        zero = bytes(length)
        self.base = compute_profile2_crc(zero, data_id)
        self.tables: list[list[int]] = []
        for position in range(1, length):          # byte 0 carries the CRC itself and is not covered
            bit_terms = []
            for bit in range(8):
                probe = bytearray(length)
                probe[position] = 1 << bit
                bit_terms.append(compute_profile2_crc(bytes(probe), data_id) ^ self.base)
            table = [0] * 256
            for value in range(1, 256):
                low = value & -value               # the lowest set bit: value = low | rest
                table[value] = table[value ^ low] ^ bit_terms[low.bit_length() - 1]
            self.tables.append(table)

    def __call__(self, payload: bytes) -> int:
        crc = self.base
        for table, byte in zip(self.tables, memoryview(payload)[1:]):
            crc ^= table[byte]
        return crc
