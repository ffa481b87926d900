"""The frames of several messages encoded in one compiled call: the bytes `MessageCodec.encode` defines.

A plant cycle encodes up to eleven status frames and an HCU cycle four command frames. Done signal
by signal in Python (a cantools conversion call, a clamp and a shift each, then a CRC by table)
that is the largest piece of Python either process runs per event apart from decoding, and a
process woken from a sleep runs it several times slower than the same code in a hot loop
(BENCHMARKS.md). Here one numba call packs them all; Python only gathers the values from the
dataclass (one `attrgetter`) and slices the bytes apart.

Each signal of each message is one row of `signals` (columns below): a value is divided by its
unit factor, clamped into the DBC range (a value out of range saturates instead of wrapping),
turned into the raw integer as the signal's cantools conversion does it (`ROUND`: an identity
conversion; `LINEAR`: `round((value - offset) / scale)`; `LINEAR_INTEGER`: cantools'
`LinearIntegerConversion`, which divides only where `divmod` leaves a remainder), masked and
shifted into place. Bits 8..11 carry the alive counter, byte 0 the E2E profile 2 CRC
(`isg_hil.bus.e2e`, one table lookup per byte). `tests/test_bus_contract.py` holds the result to
cantools' own encode.
"""

from __future__ import annotations

import operator

import numpy as np

from isg_hil.bus.e2e import COUNTER_MODULO
from isg_hil.jit import compiled

# columns of a signal row
TO_SI, MINIMUM, MAXIMUM, SCALE, OFFSET, RULE, START, MASK = range(8)
# how a physical value becomes the raw one: cantools' conversion classes
ROUND, LINEAR, LINEAR_INTEGER = 0.0, 1.0, 2.0
# columns of a message row
FIRST, END, LENGTH, CRC_BASE = range(4)
MAX_LENGTH = 8                     # classic CAN


@compiled
def pack_frames(values, signals, messages, crc_tables, chosen, counters, out):
    """Encode message `chosen[k]` with alive counter `counters[k]` into `out[k]` (zero-padded to 8
    bytes), for every k. Returns -1, or the row of the first signal whose value is not finite
    (nothing sensible can be sent for it)."""
    for k in range(chosen.size):
        m = chosen[k]
        bits = int(counters[k] % COUNTER_MODULO) << 8
        for s in range(messages[m, FIRST], messages[m, END]):
            value = values[s] / signals[s, TO_SI]
            if not np.isfinite(value):
                return s
            low, high = signals[s, MINIMUM], signals[s, MAXIMUM]
            value = low if value < low else high if value > high else value
            rule, scale, offset = signals[s, RULE], signals[s, SCALE], signals[s, OFFSET]
            if rule == ROUND:
                raw = round(value)
            elif rule == LINEAR:
                raw = round((value - offset) / scale)
            else:
                shifted = value - offset
                quotient, remainder = divmod(shifted, scale)
                raw = round(quotient) if remainder == 0 else round(shifted / scale)
            bits |= (raw & int(signals[s, MASK])) << int(signals[s, START])
        length = messages[m, LENGTH]
        for i in range(MAX_LENGTH):
            out[k, i] = (bits >> (8 * i)) & 0xFF if i < length else 0
        crc = messages[m, CRC_BASE]
        for position in range(1, length):
            crc ^= crc_tables[m, position - 1, out[k, position]]
        out[k, 0] = crc
    return -1


def crc_tables(codecs) -> np.ndarray:
    """[m, position - 1, byte]: the CRC term of `byte` at payload `position` of message m (`Profile2Crc`)."""
    tables = np.zeros((len(codecs), MAX_LENGTH - 1, 256), dtype=np.int64)
    for m, codec in enumerate(codecs):
        for position, table in enumerate(codec.crc.tables):
            tables[m, position] = table
    return tables


class FramePacker:
    """The messages `codecs` (`MessageCodec`s whose fields all belong to one dataclass), encoded by
    `encode(source, chosen, counters)` in one call."""

    def __init__(self, codecs):
        self.codecs = list(codecs)
        rows, message_rows, names = [], [], []
        for codec in self.codecs:
            first = len(rows)
            for binding, conversion, start, mask, _ in codec.layout:
                rule = _rule(conversion)
                rows.append((binding.to_si, binding.minimum, binding.maximum, float(conversion.scale),
                             float(conversion.offset), rule, start, mask))
                names.append((codec.name, binding.signal, binding.field))
            message_rows.append((first, len(rows), codec.length, codec.crc.base))
        self.signals = np.array(rows, dtype=np.float64).reshape(-1, 8)
        self.messages = np.array(message_rows, dtype=np.int64).reshape(-1, 4)
        self.crc_tables = crc_tables(self.codecs)
        self.names = names
        self.lengths = [codec.length for codec in self.codecs]
        fields = [field for _, _, field in names]
        getter = operator.attrgetter(*fields) if fields else (lambda source: ())
        self.values_of = getter if len(fields) != 1 else (lambda source: (getter(source),))
        self.out = np.zeros((len(self.codecs), MAX_LENGTH), dtype=np.uint8)
        nothing = np.zeros(0, dtype=np.int64)     # loads (or compiles) the packing now, not in a real-time cycle
        pack_frames(np.zeros(len(rows)), self.signals, self.messages, self.crc_tables, nothing, nothing, self.out)

    def encode(self, source, chosen: list[int], counters: list[int]) -> list[bytes]:
        """The payloads of messages `chosen` (indices into `codecs`), each with its counter."""
        values = np.array(self.values_of(source), dtype=np.float64)
        bad = pack_frames(values, self.signals, self.messages, self.crc_tables, np.array(chosen, dtype=np.int64),
                          np.array(counters, dtype=np.int64), self.out)
        if bad >= 0:
            message, signal, field = self.names[bad]
            raise ValueError(f"{message}.{signal}: {field} = {float(values[bad])!r} is not a finite value")
        data = self.out.tobytes()
        lengths = self.lengths
        return [data[MAX_LENGTH * k: MAX_LENGTH * k + lengths[m]] for k, m in enumerate(chosen)]


def _rule(conversion) -> float:
    """Which of cantools' conversions turns this signal's physical values into raw ones."""
    inner = getattr(conversion, "_conversion", conversion)       # a signal with choices wraps one
    if conversion.is_float:
        raise ValueError("float signals are not packed here (the contract refuses them)")
    kind = type(inner).__name__
    if kind == "IdentityConversion":
        return ROUND
    if kind == "LinearIntegerConversion":
        return LINEAR_INTEGER
    if kind == "LinearConversion":
        return LINEAR
    raise ValueError(f"no packing for cantools' {kind}")
