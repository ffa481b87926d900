"""Receive supervision of cyclic messages: alive counter, CRC, range, timeout (AUTOSAR E2E style).

A receiving ECU hands every frame it reads to `Supervision.receive` and calls `tick(dt)` once per
its own cycle of `dt` simulated seconds. A frame counts as fresh when its length and CRC are right
and its counter moved on; a fresh frame with a signal outside its DBC range is used no more than a
corrupt one (counted in `range_errors`). Each fresh, plausible frame's signals are decoded into
`values`, which so hold the last valid value of every signal. A message that brought no fresh frame
for `timeout_cycles` of its own cycle times (GenMsgCycleTime) is timed out; the receiver then uses
its safe state until a fresh frame arrives again. Time is counted in the receiver's cycles, i.e. in
simulated time whatever the time scale: a killed sender of a 10 ms message is detected at the
third 10 ms cycle without a frame.

`unheard` says more narrowly that no frame at all came (valid or not) for the same timeout: a
sender that is silent, as opposed to one whose frames are corrupt (the HCU's diagnostics tell
the two apart: lost communication vs. invalid data).

A whole batch of frames, as the embedded bus carries them (`isg_hil.bus.wire` records), is checked
and decoded in one compiled call, and all messages are ticked in another: an HCU reads about ten
frames per cycle, and frame by frame in Python (a CRC by table, a counter, a decode) that was the
largest part of its CPU time. The state lives in two arrays; `MessageSupervisor` is the view of one
message's row that the diagnostics and reports read.
"""

from __future__ import annotations

import numpy as np

from isg_hil.bus.e2e import COUNTER_MODULO
from isg_hil.bus.fields import FieldSlots, put_fields
from isg_hil.bus.packing import MAX_LENGTH, crc_tables
from isg_hil.bus.unpacking import SignalTable, unpack_signals
from isg_hil.bus.wire import FLAG_ERROR, FLAG_REMOTE, RECORD, RECORD_SIZE
from isg_hil.jit import compiled

# columns of a message's count row (int64)
(LAST_COUNTER, FRESH, HEARD, EVER_VALID, TIMED_OUT, TIMEOUTS, CRC_ERRORS, COUNTER_ERRORS, LOST_FRAMES,
 LENGTH_ERRORS, RANGE_ERRORS) = range(COUNT_COLUMNS := 11)
# columns of a message's time row (float64, simulated seconds)
TIMEOUT_S, SILENT_S, UNHEARD_S = range(TIME_COLUMNS := 3)
# columns of a message's frame row (int64)
LENGTH, CRC_BASE = range(2)
STANDARD_IDS = 1 << 11
# where a record's fields lie (`bus.wire.RECORD`)
ID_AT, FLAGS_AT, DLC_AT, DATA_AT = 8, 12, 13, 16
# a record's verdict (`Supervision.verdicts`): not a supervised data frame; length, CRC or counter wrong; all right
FOREIGN, FAILED, PASSED = -1, 0, 1


@compiled
def receive_records(records, slot_of_id, frames, crc_tables, first, end, layout, conversion, counts, values,
                    foreign, verdicts):
    """Check every record of `records` (bytes or uint8, whole `RECORD_SIZE` records) of a supervised message
    (`slot_of_id`: its row, or -1) and decode each fresh one into `values`; the index of each other
    record (another ID, a remote or error frame) goes to `foreign`. Returns how many went there.
    `verdicts[r]` says what record r was: PASSED (length, CRC and counter right), FAILED or FOREIGN."""
    n_foreign = 0
    for r in range(len(records) // RECORD_SIZE):
        at = r * RECORD_SIZE
        frame_id = np.int64(0)
        for i in range(4):
            frame_id |= np.int64(records[at + ID_AT + i]) << np.int64(8 * i)
        m = slot_of_id[frame_id] if frame_id < slot_of_id.size else -1
        if m < 0 or records[at + FLAGS_AT] & (FLAG_ERROR | FLAG_REMOTE):
            foreign[n_foreign] = r
            n_foreign += 1
            verdicts[r] = FOREIGN
            continue
        counts[m, HEARD] = 1
        verdicts[r] = FAILED
        length = np.int64(records[at + DLC_AT])
        if length != frames[m, LENGTH]:
            counts[m, LENGTH_ERRORS] += 1
            continue
        data = records[at + DATA_AT: at + DATA_AT + length]
        crc = frames[m, CRC_BASE]
        for position in range(1, length):
            crc ^= crc_tables[m, position - 1, data[position]]
        if data[0] != crc:
            counts[m, CRC_ERRORS] += 1
            continue
        counter = np.int64(data[1]) & (COUNTER_MODULO - 1)
        last = counts[m, LAST_COUNTER]
        if last >= 0:
            delta = (counter - last) % COUNTER_MODULO
            if delta == 0:
                counts[m, COUNTER_ERRORS] += 1
                continue
            counts[m, LOST_FRAMES] += delta - 1
        counts[m, LAST_COUNTER] = counter
        counts[m, FRESH] = 1
        verdicts[r] = PASSED
        if not unpack_signals(data, first[m], end[m], layout, conversion, True, values):
            counts[m, FRESH] = 0
            counts[m, RANGE_ERRORS] += 1
    return n_foreign


@compiled
def tick_messages(counts, times, dt, first, end, valid):
    """One receiver cycle of `dt` s for message rows `first`..`end`-1: `valid[m]` is whether
    message m is valid (not timed out) after it. Returns how many of them were ever valid."""
    ever = 0
    for m in range(first, end):
        times[m, UNHEARD_S] = 0.0 if counts[m, HEARD] else times[m, UNHEARD_S] + dt
        counts[m, HEARD] = 0
        if counts[m, FRESH]:
            times[m, SILENT_S] = 0.0
            counts[m, FRESH] = 0
            counts[m, EVER_VALID] = 1
            counts[m, TIMED_OUT] = 0
        else:
            times[m, SILENT_S] += dt
            if times[m, SILENT_S] >= times[m, TIMEOUT_S] and not counts[m, TIMED_OUT]:
                counts[m, TIMED_OUT] = 1
                if counts[m, EVER_VALID]:
                    counts[m, TIMEOUTS] += 1
        valid[m] = not counts[m, TIMED_OUT]
        ever += counts[m, EVER_VALID]
    return ever


@compiled
def applied_values(valid, hold_last, first, end, values, safe, out):
    """What a receiver applies, per signal row into `out`: the last valid value of a message that
    is valid (`valid[m]`) or holds its last value when timed out (`hold_last[m]`), else the safe
    value. Returns whether every message is valid."""
    all_valid = True
    for m in range(valid.size):
        received = valid[m] or hold_last[m]
        all_valid &= valid[m]
        for s in range(first[m], end[m]):
            out[s] = values[s] if received else safe[s]
    return all_valid


@compiled
def tick_and_apply(counts, times, dt, valid, hold_last, first, end, values, safe, applied, rows, table, floats,
                   ints, bools):
    """A receiver's cycle in one call: `tick_messages` by `dt`, `applied_values` into `applied`, and
    those values into a record's fields (`bus.fields.put_fields`: field i = `applied[rows[i]]`).
    Returns (every message valid, every message valid once)."""
    ever = tick_messages(counts, times, dt, 0, valid.size, valid)
    all_valid = applied_values(valid, hold_last, first, end, values, safe, applied)
    put_fields(applied, rows, table, floats, ints, bools)
    return all_valid, ever == valid.size


class Supervision:
    """The receive supervision of the messages `codecs` (`MessageCodec`s, each with its own ID):
    `supervisors[m]` is message m's `MessageSupervisor`, `values` (rows of `table`) the last valid
    value of each signal, the DBC start value until a frame brought one."""

    def __init__(self, codecs, timeout_cycles: int = 3, table: SignalTable | None = None):
        self.codecs = list(codecs)
        self.table = table if table is not None else SignalTable(self.codecs)
        n = len(self.codecs)
        self.slot_of_id = np.full(STANDARD_IDS, -1, dtype=np.int64)
        for m, codec in enumerate(self.codecs):
            self.slot_of_id[codec.frame_id] = m
        self.frames = np.array([(c.length, c.crc.base) for c in self.codecs], dtype=np.int64).reshape(-1, 2)
        self.crc_tables = crc_tables(self.codecs)
        self.first = np.array(self.table.first, dtype=np.int64)
        self.end = np.array(self.table.end, dtype=np.int64)
        self.counts = np.zeros((n, COUNT_COLUMNS), dtype=np.int64)
        self.counts[:, LAST_COUNTER] = -1
        self.counts[:, TIMED_OUT] = 1
        self.times = np.zeros((n, TIME_COLUMNS))
        self.times[:, TIMEOUT_S] = [timeout_cycles * c.cycle_s - 1e-9 for c in self.codecs]
        self.times[:, SILENT_S] = self.times[:, UNHEARD_S] = self.times[:, TIMEOUT_S]   # nothing yet: not valid
        self.values = self.table.safe_values.copy()
        self.valid = np.zeros(n, dtype=np.bool_)
        self.all_ever_valid = False
        # `receive_records`' outputs, with room for a cycle's records (grown when a batch needs more)
        self.foreign = np.zeros(64, dtype=np.int64)
        self.verdict_buffer = np.zeros(64, dtype=np.int8)
        self.verdicts = self.verdict_buffer[:0]     # of each record of the last `receive`: FOREIGN, FAILED or PASSED
        self.supervisors = [MessageSupervisor.row_of(self, m) for m in range(n)]
        self.receive(b"")                 # loads (or compiles) both calls now, not in a real-time cycle
        tick_messages(self.counts, self.times, 0.0, 0, 0, self.valid)
        applied_values(self.valid[:0], self.valid[:0], self.first, self.end, self.values, self.values, self.values)

    def receive(self, records: bytes) -> np.ndarray:
        """Check and decode these `bus.wire` records; the indices of those that are not a data frame
        of a supervised message, for the caller to deal with."""
        if type(records) is not bytes:     # one compiled signature: bytes (a bytearray would compile another)
            records = bytes(records)
        count = self.room_for(records)
        n = receive_records(records, self.slot_of_id, self.frames, self.crc_tables, self.first, self.end,
                            self.table.layout, self.table.conversion, self.counts, self.values, self.foreign,
                            self.verdict_buffer)
        self.verdicts = self.verdict_buffer[:count]
        return self.foreign[:n]

    def room_for(self, records: bytes) -> int:
        """Grow `foreign` and `verdict_buffer` to hold one entry per record of `records` (whole
        `bus.wire` records, as bytes: numba reads them without a numpy array made of them); how many
        records that is."""
        count = len(records) // RECORD_SIZE
        if self.foreign.size < count:
            self.foreign = np.zeros(max(count, 2 * self.foreign.size), dtype=np.int64)
            self.verdict_buffer = np.zeros(self.foreign.size, dtype=np.int8)
        return count

    def receive_payload(self, m: int, payload: bytes) -> None:
        """Check and decode one data frame of message m."""
        self.receive(RECORD.pack(0.0, self.codecs[m].frame_id, 0, len(payload), payload[:MAX_LENGTH]))

    def applied(self, hold_last: np.ndarray, out: np.ndarray) -> bool:
        """`applied_values` after this cycle's `tick`: into `out`, per signal row, the last valid
        value of each valid message (or timed-out one that `hold_last`), else the DBC start value;
        whether all messages are valid."""
        return bool(applied_values(self.valid, hold_last, self.first, self.end, self.values, self.table.safe_values,
                                   out))

    def tick_and_apply(self, dt: float, hold_last: np.ndarray, applied: np.ndarray, rows: np.ndarray,
                       slots: FieldSlots) -> bool:
        """`tick(dt)`, then `applied(hold_last, applied)`, then the applied values into the record of
        `slots` (field i = `applied[rows[i]]`), in one compiled call; whether all messages are valid."""
        valid, self.all_ever_valid = tick_and_apply(self.counts, self.times, dt, self.valid, hold_last, self.first,
                                                    self.end, self.values, self.table.safe_values, applied, rows,
                                                    *slots.views)
        return valid

    def tick(self, dt: float) -> np.ndarray:
        """One receiver cycle of `dt` s for every message: whether each is valid (not timed out).
        `all_ever_valid` then says whether every message has been valid at least once."""
        self.all_ever_valid = tick_messages(self.counts, self.times, dt, 0, len(self.codecs), self.valid) == len(self.codecs)
        return self.valid


def _column(column: int, kind: type, doc: str | None = None) -> property:
    """A `MessageSupervisor` property: its message's count in `column`, as `kind`."""
    return property(lambda view: kind(view._of.counts[view._m, column]), doc=doc)


class MessageSupervisor:
    """The receive supervision of one message: `MessageSupervisor(codec)` on its own, or row m of a
    `Supervision` (`Supervision.supervisors[m]`)."""

    def __init__(self, codec, timeout_cycles: int = 3):
        self._of, self._m = Supervision([codec], timeout_cycles), 0
        self.codec = codec

    @classmethod
    def row_of(cls, supervision: Supervision, m: int) -> "MessageSupervisor":
        view = cls.__new__(cls)
        view._of, view._m, view.codec = supervision, m, supervision.codecs[m]
        return view

    def frame(self, payload: bytes) -> bool:
        """Check one received frame (and decode it into the supervision's `values` if fresh and in
        range); True when its length, CRC and counter are right."""
        self._of.receive_payload(self._m, payload)
        return bool(self._of.verdicts[0] == PASSED)

    def tick(self, dt: float) -> bool:
        """Once per receiver cycle of `dt` s: True while the message is valid (not timed out)."""
        tick_messages(self._of.counts, self._of.times, dt, self._m, self._m + 1, self._of.valid)
        return bool(self._of.valid[self._m])

    @property
    def last_counter(self) -> int | None:
        counter = int(self._of.counts[self._m, LAST_COUNTER])
        return None if counter < 0 else counter

    ever_valid = _column(EVER_VALID, bool)
    timed_out = _column(TIMED_OUT, bool)
    timeouts = _column(TIMEOUTS, int, "Timeout events (valid -> timed out).")
    crc_errors = _column(CRC_ERRORS, int)
    counter_errors = _column(COUNTER_ERRORS, int, "Repeated counters (a frozen sender).")
    lost_frames = _column(LOST_FRAMES, int, "Counter jumps (frames lost in between).")
    length_errors = _column(LENGTH_ERRORS, int)
    range_errors = _column(RANGE_ERRORS, int, "E2E-valid frames with a signal outside its DBC range.")

    @property
    def e2e_errors(self) -> int:
        row = self._of.counts[self._m]
        return int(row[CRC_ERRORS] + row[COUNTER_ERRORS] + row[LENGTH_ERRORS])

    @property
    def silent_s(self) -> float:
        """Simulated time since the last fresh frame was used (0.0 in the cycle that used one)."""
        return float(self._of.times[self._m, SILENT_S])

    @property
    def unheard(self) -> bool:
        """No frame at all (valid or not) for the timeout."""
        times = self._of.times[self._m]
        return bool(times[UNHEARD_S] >= times[TIMEOUT_S])
