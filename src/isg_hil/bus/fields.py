"""The fields of a status or commands record as the codecs' values, in compiled code.

A bus node keeps what its frames carry in a one-element record array (`records.STATUS`,
`records.COMMANDS`): the record the compiled core reads and writes. Every field of these records
lies in its own aligned 8-byte slot (float64, int64, or a bool in the slot's first byte), so three
views of the record's bytes reach any field by its slot: `FieldSlots` says which view and which
slot for each field a packer or a decoder row names. `put_fields` writes decoded values into the
record, `pack_fields` encodes frames straight from it (`packing.pack_frames`), each one compiled
call instead of a Python call per field and a dataclass in between.
"""

from __future__ import annotations

import numpy as np

from isg_hil.bus.packing import pack_frames
from isg_hil.jit import compiled

FLOAT, INT, BOOL = 0, 1, 2                     # a field's type in its slot


class FieldSlots:
    """Where fields `names` of a one-element aligned record array lie: `table[i]` = (type, slot) of
    name i, the slot an index into `floats`, `ints` (8-byte words) or `bools` (bytes), three views
    of the record's bytes."""

    def __init__(self, array: np.ndarray, names):
        if not isinstance(array, np.ndarray) or array.shape != (1,) or not array.dtype.isalignedstruct:
            raise TypeError("FieldSlots needs a one-element aligned structured array")
        self.bools = array.view(np.uint8)
        self.floats, self.ints = self.bools.view(np.float64), self.bools.view(np.int64)
        rows = []
        for name in names:
            field_type, offset = array.dtype.fields[name][:2]
            kind = {"f": FLOAT, "i": INT, "b": BOOL}.get(field_type.kind)
            if kind is None or field_type.shape or field_type.itemsize != (1 if kind == BOOL else 8) or offset % 8:
                raise TypeError(f"{name}: not a scalar field in its own 8-byte slot")
            rows.append((kind, offset if kind == BOOL else offset // 8))
        self.table = np.array(rows, dtype=np.int64).reshape(-1, 2)

    @property
    def views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(table, floats, ints, bools): the arguments of the compiled functions here."""
        return self.table, self.floats, self.ints, self.bools

    def put(self, values: np.ndarray, rows: np.ndarray) -> None:
        """Field i = `values[rows[i]]` (`put_fields`)."""
        put_fields(values, rows, *self.views)


@compiled
def put_fields(values, rows, table, floats, ints, bools):
    """Field i = `values[rows[i]]`, as its type (an int cut towards zero, a bool True unless zero)."""
    for i in range(rows.size):
        value, slot = values[rows[i]], table[i, 1]
        if table[i, 0] == FLOAT:
            floats[slot] = value
        elif table[i, 0] == INT:
            ints[slot] = np.int64(value)
        else:
            bools[slot] = value != 0.0


@compiled
def get_fields(table, floats, ints, bools, out):
    """`out[i]` = field i as a float (an int as its value, a bool as 1.0 or 0.0)."""
    for i in range(out.size):
        slot = table[i, 1]
        if table[i, 0] == FLOAT:
            out[i] = floats[slot]
        elif table[i, 0] == INT:
            out[i] = ints[slot]
        else:
            out[i] = 1.0 if bools[slot] else 0.0


@compiled
def pack_fields(table, floats, ints, bools, values, signals, messages, crc_tables, chosen, counters, out):
    """Encode messages `chosen` (message `chosen[k]` into `out[k]`) from the record's fields (`table`
    names one per packer signal row; `values` is scratch, one per row), message m with alive counter
    `counters[m]`, which then moves on. Returns -1, or the signal row whose value is not finite
    (nothing is then packed and no counter moves)."""
    get_fields(table, floats, ints, bools, values)
    aligned = np.empty(chosen.size, dtype=np.int64)
    for k in range(chosen.size):
        aligned[k] = counters[chosen[k]]
    bad = pack_frames(values, signals, messages, crc_tables, chosen, aligned, out)
    if bad < 0:
        for k in range(chosen.size):
            counters[chosen[k]] += 1
    return bad
