"""The signals of a received frame decoded in compiled code: the values `MessageCodec` defines.

The counterpart of `isg_hil.bus.packing`. Each signal of each message is one row of two tables: its
bits (`layout`: start bit, mask, sign bit or 0) and its conversion (`conversion`, columns below).
A raw value becomes the DBC's physical value as every cantools conversion of a numeric signal
computes it (raw * scale + offset; choices are not decoded), then the field's SI value (times the
unit factor), rounded to a whole number for an int or bool field. `unpack_signals` decodes one
message's rows of a payload; `isg_hil.bus.supervision` calls it for every fresh frame of a batch,
and `MessageCodec.decode_into` for one payload. `tests/test_bus_contract.py` holds it to
cantools' decode.
"""

from __future__ import annotations

import numpy as np

from isg_hil.jit import compiled

# columns of a signal's bit row (int64)
START, MASK, SIGN = range(3)
# columns of a signal's conversion row (float64)
SCALE, OFFSET, MINIMUM, MAXIMUM, TO_SI, WHOLE = range(6)


@compiled
def _physical(bits, layout, s):
    raw = (bits >> layout[s, START]) & layout[s, MASK]
    if raw & layout[s, SIGN]:
        raw -= layout[s, MASK] + 1
    return raw


@compiled
def unpack_signals(data, first, end, layout, conversion, check_range, out):
    """Decode signal rows `first`..`end`-1 of the little-endian payload `data` (uint8 array or bytes) into
    `out[first:end]`, in SI units. With `check_range`, nothing is written and False returned when a
    signal's physical value lies outside its DBC range."""
    bits = np.int64(0)                # int64 throughout (bit 63 wraps alike compiled and not)
    for i in range(len(data)):
        bits |= np.int64(data[i]) << np.int64(8 * i)
    if check_range:
        for s in range(first, end):
            physical = _physical(bits, layout, s) * conversion[s, SCALE] + conversion[s, OFFSET]
            if not conversion[s, MINIMUM] <= physical <= conversion[s, MAXIMUM]:
                return False
    for s in range(first, end):
        value = (_physical(bits, layout, s) * conversion[s, SCALE] + conversion[s, OFFSET]) * conversion[s, TO_SI]
        out[s] = round(value) if conversion[s, WHOLE] else value
    return True


class SignalTable:
    """The rows of every signal of the messages `codecs` (`MessageCodec`s), message after message:
    `first[m]`..`end[m]`-1 are message m's, `fields[s]` the dataclass field row s fills."""

    def __init__(self, codecs):
        layout, conversion, self.fields, self.kinds, self.first, self.end = [], [], [], [], [], []
        for codec in codecs:
            self.first.append(len(layout))
            for binding, conv, start, mask, sign in codec.layout:
                layout.append((start, mask, sign))
                conversion.append((float(conv.scale), float(conv.offset), binding.minimum, binding.maximum,
                                   binding.to_si, 0.0 if binding.kind is float else 1.0))
                self.fields.append(binding.field)
                self.kinds.append(binding.kind)
            self.end.append(len(layout))
        self.layout = np.array(layout, dtype=np.int64).reshape(-1, 3)
        self.conversion = np.array(conversion, dtype=np.float64).reshape(-1, 6)
        self.safe_values = np.array([b.safe_value if b.kind is float else round(b.safe_value)
                                     for codec in codecs for b in codec.bindings], dtype=np.float64)
        self.row_of = {field: s for s, field in enumerate(self.fields)}

    def reader(self, names):
        """`read(values) -> list`: the values of fields `names`, in that order, from `values` (one
        per row of this table), each as its field's type (float, int or bool)."""
        rows = np.array([self.row_of[n] for n in names], dtype=np.int64)
        whole = [(i, self.kinds[s]) for i, s in enumerate(rows) if self.kinds[s] is not float]

        def read(values: np.ndarray) -> list:
            out = values[rows].tolist()
            for i, kind in whole:
                out[i] = kind(out[i])
            return out

        return read

    def decode(self, m: int, payload: bytes, check_range: bool) -> list[tuple[str, object]] | None:
        """(field, SI value) of each signal of message m in `payload`; None when `check_range` and
        one lies outside its DBC range."""
        out = np.empty(self.layout.shape[0])
        first, end = self.first[m], self.end[m]
        if not unpack_signals(np.frombuffer(payload, dtype=np.uint8), first, end, self.layout, self.conversion,
                              check_range, out):
            return None
        return [(self.fields[s], self.kinds[s](out[s]) if self.kinds[s] is not float else float(out[s]))
                for s in range(first, end)]
