"""A decoded, supervised view of the bus for tests: what a CANoe test module sees.

A reader thread files every frame on the view's own bus connection, in batches (the embedded bus's
records as they came, `shell.common.drain_records`; any other bus's frames packed alike), and a
query decodes what came since the last one, in order, once each: checked like a receiving ECU
would check it (length, E2E CRC, alive counter: `bus.supervision`'s compiled receive, one call for
the batch) and decoded with the DBC, all signals of a message at once with numpy. A `can.Notifier`
with a Python call and a cantools decode per frame cost the test process more CPU than the plant
(about 40 us a frame, 4,400 frames/s at 3x), beside the real-time processes on two cores. Values
are in the DBC's physical units (km/h, rpm, %, N m), as cantools decodes them (`decode_choices`
off), times in simulated seconds of the bench (wall time × time scale, from the start of the cycle).

`cantools.tester` has the idea but matches exact values only and ignores send types; here every
wait has a tolerance or a predicate and a timeout, and cycle times are judged against the DBC's
`GenMsgCycleTime` as CANoe's cycle-time checks do.
"""

from __future__ import annotations

import operator
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from isg_hil.bus.codec import BusContract, MessageCodec
from isg_hil.bus.supervision import FOREIGN, PASSED, MessageSupervisor, Supervision
from isg_hil.bus.wire import RECORD_SIZE, record_of
from isg_hil.shell.common import drain_records


CATCH_UP_S = 3.0        # at most this long a query waits for the view to catch up with the bus
LATE_DELIVERY_MS = 1.0  # frames received this late (wall ms) are kept as late deliveries
POLL_S = 0.05           # the reader thread looks at its stop flag this often
# `bus.wire.RECORD` as numpy reads it: the payload's 8 bytes as one little-endian integer
RECORDS = np.dtype([("stamp", "<f8"), ("id", "<u4"), ("flags", "u1"), ("dlc", "u1"), ("pad", "V2"), ("data", "<u8")])


def _gaps(times: np.ndarray, min_ms: float) -> np.ndarray:
    """The indices i of sorted `times` (simulated s) after which a gap of `min_ms` or more follows."""
    return np.nonzero(np.diff(times) * 1000.0 >= min_ms)[0]


class ConditionTimeout(AssertionError):
    """A waited-for signal condition did not come true in time."""


@dataclass
class PeriodCheck:
    """The measured period of a message against its DBC cycle time (simulated milliseconds)."""

    message: str
    cycle_ms: float
    frames: int
    median_ms: float | None
    p99_ms: float | None
    max_ms: float | None
    times: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)    # the frames' simulated s

    def within(self, tolerance: float) -> bool:
        return self.median_ms is not None and abs(self.median_ms / self.cycle_ms - 1.0) <= tolerance

    def first_gap_seen(self, limit_ms: float) -> float | None:
        """The simulated instant at which the first gap of `limit_ms` or more had lasted that long (the
        frame before it plus `limit_ms`): by then the gap was on the bus. None: no such gap."""
        gaps = _gaps(self.times, limit_ms)
        return float(self.times[gaps[0]]) + limit_ms / 1000.0 if gaps.size else None

    def __str__(self) -> str:
        if self.median_ms is None:
            return f"{self.message}: {self.frames} frames, no period (DBC {self.cycle_ms:g} ms)"
        return (f"{self.message}: median {self.median_ms:.2f} ms, p99 {self.p99_ms:.2f} ms, max {self.max_ms:.2f} ms "
                f"over {self.frames} frames (DBC {self.cycle_ms:g} ms)")


class _Track:
    """Everything seen of one message: per frame its send time (wall), whether its values could be
    decoded (long enough), whether it was valid (length, CRC and counter all right), its values."""

    def __init__(self, codec: MessageCodec):
        self.codec = codec
        signals = codec.message.signals
        self.names = [s.name for s in signals]
        for s in signals:
            if s.byte_order != "little_endian" or s.is_float or s.multiplexer_ids:
                raise ValueError(f"{codec.name}: signal {s.name} is not an Intel integer signal")
        self.start = np.array([s.start for s in signals], dtype=np.uint64)
        self.mask = np.array([(1 << s.length) - 1 for s in signals], dtype=np.uint64)
        self.sign = np.array([1 << (s.length - 1) if s.is_signed else 0 for s in signals], dtype=np.uint64)
        self.scale = np.array([float(s.conversion.scale) for s in signals])
        self.offset = np.array([float(s.conversion.offset) for s in signals])
        # the Python type cantools gives each signal (int for an integer conversion), for `latest`
        zero = codec.message.decode(bytes(codec.message.length), decode_choices=False)
        self.kinds = [int if isinstance(zero[n], int) else float for n in self.names]
        self._chunks: list[tuple[np.ndarray, ...]] = []
        self.wall, self.decodable, self.valid = np.empty(0), np.empty(0, dtype=bool), np.empty(0, dtype=bool)
        self.values = np.empty((0, len(self.names)))

    def add(self, records: np.ndarray, passed: np.ndarray) -> None:
        """Decode these frames of this message (`RECORDS`, in bus order) and file them."""
        decodable = records["dlc"] >= self.codec.message.length
        raw = (records["data"][:, None] >> self.start) & self.mask
        signed = raw.astype(np.int64) - np.where(raw & self.sign, self.mask.astype(np.int64) + 1, 0)
        values = signed * self.scale + self.offset
        values[~decodable] = np.nan
        self._chunks.append((records["stamp"].copy(), decodable, passed & decodable, values))

    def join(self) -> "_Track":
        """The frames filed so far, in `wall`, `decodable`, `valid` and `values`."""
        if self._chunks:
            wall, decodable, valid, values = zip((self.wall, self.decodable, self.valid, self.values), *self._chunks)
            self.wall, self.decodable, self.valid = np.concatenate(wall), np.concatenate(decodable), np.concatenate(valid)
            self.values = np.concatenate(values)
            self._chunks = []
        return self

    def rows(self, valid_only: bool = True) -> np.ndarray:
        """The indices of the frames with values (and valid, with `valid_only`)."""
        self.join()
        return np.nonzero(self.valid if valid_only else self.decodable)[0]

    def value(self, k: int, i: int):
        """Signal i of frame k, as the type cantools gives it."""
        return self.kinds[i](self.values[k, i])


class BusView(can.Listener):
    def __init__(self, bus: can.BusABC | None, contract: BusContract, time_scale: float = 1.0):
        """`bus` None: no reader thread; frames are fed to `on_message_received` by the caller."""
        self.bus, self.contract, self.time_scale = bus, contract, time_scale
        codecs = contract.commands + contract.status
        self.supervision_of = Supervision(codecs)
        self.track_list = [_Track(c) for c in codecs]
        self.tracks = {t.codec.frame_id: t for t in self.track_list}
        self.by_name = {t.codec.name: t for t in self.track_list}
        self.signal_owner = {name: t for t in self.track_list for name in t.names}
        self.diagnostic_ids = np.array(sorted(contract.diagnostic_names), dtype=np.uint32)
        self._unknown = 0
        self.t0_wall: float | None = None    # wall time of simulated t = 0
        self.latest_wall = -np.inf           # send time of the newest frame received
        self.read_until = -np.inf            # the latest simulated instant a query has looked at
        self.late_deliveries: list[list[float]] = []     # [sent, received (wall s), worst ms] per stretch
        self.lock = threading.Condition()
        self._pending: list[np.ndarray] = []             # records received, not yet decoded
        self._stop = threading.Event()
        self._reader = None
        if bus is not None:
            self._reader = threading.Thread(target=self._receive, name="bus-view", daemon=True)
            self._reader.start()

    # --- receiving (reader thread) ----------------------------------------------------------
    def _receive(self) -> None:
        try:
            fd = self.bus.fileno()
        except (NotImplementedError, AttributeError, OSError):
            fd = None
        try:
            while not self._stop.is_set():
                if fd is not None:
                    if not select.select([fd], [], [], POLL_S)[0]:
                        continue
                    records = drain_records(self.bus)
                else:
                    msg = self.bus.recv(POLL_S)
                    if msg is None:
                        continue
                    records = record_of(msg, msg.timestamp) + drain_records(self.bus)
                if records:
                    self.file(records, time.time())
        except (can.CanError, OSError, ValueError):
            if not self._stop.is_set():
                raise

    def on_message_received(self, msg: can.Message) -> None:
        self.file(record_of(msg, msg.timestamp), time.time())

    def file(self, records: bytes, received: float) -> None:
        """Keep these `bus.wire` records, received at wall instant `received`, for the next query.
        The reader thread calls it at every wake, about as often as frames are written to the bus,
        so it only files the bytes: checks and decoding wait for a query (`_decode_pending`)."""
        if not records:
            return
        stamps = memoryview(records).cast("d")[::RECORD_SIZE // 8]        # each record's first field
        oldest, newest = min(stamps), max(stamps)
        with self.lock:
            self._pending.append(records)
            self.latest_wall = max(self.latest_wall, newest)
            late_ms = (received - oldest) * 1e3           # the oldest frame of the batch is the latest
            if late_ms >= LATE_DELIVERY_MS:
                self._late_delivery(oldest, received, late_ms)
            self.lock.notify_all()

    def _late_delivery(self, sent: float, received: float, late_ms: float) -> None:
        """Late frames sent before the stretch so far was received belong to it (the holder of the lock)."""
        last = self.late_deliveries[-1] if self.late_deliveries else None
        if last is not None and sent <= last[1]:
            last[1], last[2] = max(last[1], received), max(last[2], late_ms)
        else:
            self.late_deliveries.append([sent, received, late_ms])

    def _decode_pending(self) -> None:
        """Check and decode every frame received since the last call, in bus order (the caller holds
        the lock): one compiled supervision call for all, then each message's frames at once."""
        if not self._pending:
            return
        data = b"".join(self._pending)
        self._pending = []
        frames = np.frombuffer(data, dtype=RECORDS)
        self.supervision_of.receive(data)
        verdicts = self.supervision_of.verdicts
        foreign = verdicts == FOREIGN
        self._unknown += int(np.count_nonzero(foreign & ~np.isin(frames["id"], self.diagnostic_ids)))
        ours = np.nonzero(~foreign)[0]
        slots = self.supervision_of.slot_of_id[frames["id"][ours]]
        for m, track in enumerate(self.track_list):
            rows = ours[slots == m]
            if rows.size:
                track.add(frames[rows], verdicts[rows] == PASSED)

    @property
    def unknown_frames(self) -> int:
        """Frames of no message of the contract (error and remote frames too), UDS frames aside."""
        with self.lock:
            self._decode_pending()
            return self._unknown

    def close(self) -> None:
        if self._reader is not None:
            self._stop.set()
            self._reader.join(5.0)

    # --- time -------------------------------------------------------------------------------
    def sim(self, wall: float) -> float:
        t0 = self.t0_wall if self.t0_wall is not None else 0.0
        return (wall - t0) * self.time_scale

    def now(self) -> float:
        return self.sim(time.time())

    def read_to(self, t_to: float = np.inf) -> None:
        """A query looks at the bus up to `t_to` (at most up to now): how far a verdict's evidence
        reaches, which decides whether a later stall of the bench could have caused a failure."""
        self.read_until = max(self.read_until, min(t_to, self.now()))

    def wait_until_seen(self, wall: float, timeout_s: float) -> bool:
        """Block until a frame sent at or after wall-clock instant `wall` has been received, or
        `timeout_s` passed; whether it was. The reader thread runs in this process, without real-time
        priority, and can fall behind the bus on a loaded host: a window of the view that ends at
        `wall` is complete only once it has caught up (any frame: the view reads in bus order)."""
        deadline = time.monotonic() + timeout_s
        with self.lock:
            while self.latest_wall < wall:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.lock.wait(left)
        return True

    # --- how the bench fared (for the verdict, not evidence: these do not count as reading) ------
    def deliveries_late_by(self, limit_ms: float) -> list[list[float]]:
        """The stretches in which frames reached this view `limit_ms` (wall) or more after they were
        sent, as [t_from, t_to, worst ms] in simulated s: the relay, or the view itself, stalled."""
        with self.lock:
            return [[self.sim(a), self.sim(b), ms] for a, b, ms in self.late_deliveries if ms >= limit_ms]

    def command_gaps(self, min_ms: float) -> list[list[float]]:
        """The gaps of `min_ms` (simulated) or more between consecutive frames of each command
        message, as [t_from, t_to, ms]: the HCU under test did not send."""
        gaps = []
        for codec in self.contract.commands:
            track = self.by_name[codec.name]
            with self.lock:
                self._decode_pending()
                wall = track.join().wall
            t = np.sort((wall - (self.t0_wall or 0.0)) * self.time_scale)
            for i in _gaps(t, min_ms):
                gaps.append([float(t[i]), float(t[i + 1]), float((t[i + 1] - t[i]) * 1e3)])
        return gaps

    # --- queries ----------------------------------------------------------------------------
    def _track_of(self, signal: str) -> _Track:
        track = self.signal_owner.get(signal)
        if track is None:
            raise KeyError(f"no signal {signal!r} in {self.contract.path}")
        return track

    def _decoded(self, track: _Track) -> _Track:
        with self.lock:
            self._decode_pending()
        return track

    def latest(self, signal: str, valid_only: bool = True):
        """The last value of `signal` (from a frame that passed the E2E checks, by default)."""
        self.read_to()
        track = self._track_of(signal)
        i = track.names.index(signal)
        with self.lock:
            self._decode_pending()
            rows = track.rows(valid_only)
            if rows.size:
                return track.value(rows[-1], i)
        raise LookupError(f"{signal}: no {'valid ' if valid_only else ''}frame of {track.codec.name} seen yet")

    def series(self, signal: str, t_from: float = -np.inf, t_to: float = np.inf,
               valid_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(times, values) of `signal` in [t_from, t_to] of simulated time."""
        self.read_to(t_to)
        track = self._track_of(signal)
        i = track.names.index(signal)
        with self.lock:
            self._decode_pending()
            rows = track.rows(valid_only)
            wall, values = track.wall[rows], track.values[rows, i]
        t = (wall - (self.t0_wall or 0.0)) * self.time_scale
        keep = (t >= t_from) & (t <= t_to)
        return t[keep], values[keep]

    def table(self, message: str, t_from: float = -np.inf, t_to: float = np.inf) -> dict[str, np.ndarray]:
        """All signals of the valid frames of `message` in [t_from, t_to], aligned: {"t": ..., name: ...}."""
        self.read_to(t_to)
        track = self.by_name[message]
        with self.lock:
            self._decode_pending()
            rows = track.rows()
            wall, values = track.wall[rows], track.values[rows]
        t = (wall - (self.t0_wall or 0.0)) * self.time_scale
        keep = (t >= t_from) & (t <= t_to)
        out = {"t": t[keep]}
        out.update({name: values[keep, i] for i, name in enumerate(track.names)})
        return out

    def record(self, seconds: float, messages: list[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
        """Wait `seconds` of simulated time and return what came in meanwhile: per message (all,
        or `messages`) the table of its valid frames (as `table`)."""
        start = self.now()
        time.sleep(seconds / self.time_scale)
        end_wall = time.time()
        self.wait_until_seen(end_wall, CATCH_UP_S)
        end = self.sim(end_wall)
        return {name: self.table(name, start, end) for name in (messages or list(self.by_name))}

    def frames(self, message: str, t_from: float = -np.inf, t_to: float = np.inf) -> dict:
        """Counts of the frames of `message` in the window: total and valid (E2E), and their times."""
        self.read_to(t_to)
        track = self.by_name[message]
        with self.lock:
            self._decode_pending()
            wall, valid = track.join().wall, track.valid
        t = (wall - (self.t0_wall or 0.0)) * self.time_scale
        keep = (t >= t_from) & (t <= t_to)
        return {"times": t[keep], "valid": valid[keep], "total": int(keep.sum()), "invalid": int((~valid[keep]).sum())}

    def supervision(self, message: str) -> MessageSupervisor:
        """The receive-side E2E bookkeeping of `message` since the view started."""
        self.read_to()
        self._decoded(self.by_name[message])
        return self.supervision_of.supervisors[self.track_list.index(self.by_name[message])]

    def period(self, message: str, t_from: float = -np.inf, t_to: float = np.inf) -> PeriodCheck:
        track = self.by_name[message]
        t = self.frames(message, t_from, t_to)["times"]
        cycle_ms = track.codec.cycle_s * 1000.0
        if t.size < 2:
            return PeriodCheck(message, cycle_ms, int(t.size), None, None, None)
        t = np.sort(t)
        periods = np.diff(t) * 1000.0
        return PeriodCheck(message, cycle_ms, int(t.size), float(np.median(periods)),
                           float(np.percentile(periods, 99)), float(periods.max()), t)

    def wait_for(self, signal: str, condition: Callable[[float], bool] | None = None, *, above: float | None = None,
                 below: float | None = None, equal: float | None = None, tol: float = 0.0,
                 timeout: float = 10.0) -> tuple[float, float]:
        """Wait (at most `timeout` simulated seconds) until a valid frame's `signal` meets the
        condition; returns (time, value). The condition: a predicate, or above/below/equal ± tol."""
        tests: list[tuple[str, Callable[[float], bool]]] = []
        if condition is not None:
            tests.append((getattr(condition, "__name__", "condition"), condition))
        if above is not None:
            tests.append((f"> {above:g}", lambda v: operator.gt(v, above)))
        if below is not None:
            tests.append((f"< {below:g}", lambda v: operator.lt(v, below)))
        if equal is not None:
            tests.append((f"== {equal:g} ± {tol:g}", lambda v: abs(v - equal) <= tol))
        if not tests:
            raise ValueError("wait_for needs a condition, above, below or equal")
        track = self._track_of(signal)
        i = track.names.index(signal)
        deadline = time.monotonic() + timeout / self.time_scale
        last = None
        with self.lock:
            self._decode_pending()
            start = track.join().wall.size          # only frames from now on count
            while True:
                self._decode_pending()
                track.join()
                for k in range(start, track.wall.size):
                    if not track.valid[k]:
                        continue
                    last = track.value(k, i)
                    if all(test(last) for _, test in tests):
                        self.read_to()
                        return self.sim(track.wall[k]), last
                start = track.wall.size
                left = deadline - time.monotonic()
                if left <= 0:
                    self.read_to()
                    what = " and ".join(text for text, _ in tests)
                    raise ConditionTimeout(f"{signal} {what} not seen within {timeout:g} s "
                                           f"(last valid value: {last if last is not None else 'none'})")
                self.lock.wait(min(left, 0.1))

