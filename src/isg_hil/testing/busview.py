"""A decoded, supervised view of the bus for tests: what a CANoe test module sees.

A python-can `Notifier` feeds every frame to the view on its own bus connection; the view only
files it (send time and payload), and a query decodes what came since the last one, in order, once
each: with the DBC, checked like a receiving ECU would check it (length, E2E CRC, alive counter:
`MessageSupervisor` bookkeeping, as opendbc's CANParser does). Decoding in the Notifier thread
instead let that thread, in a process without real-time priority on a loaded two-core host, fall
seconds behind the bus at 5x. Values are in the DBC's physical units (km/h, rpm, %, N m), times in
simulated seconds of the bench (wall time × time scale, from the start of the cycle).

`cantools.tester` has the idea but matches exact values only and ignores send types; here every
wait has a tolerance or a predicate and a timeout, and cycle times are judged against the DBC's
`GenMsgCycleTime` as CANoe's cycle-time checks do.
"""

from __future__ import annotations

import operator
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from isg_hil.bus.codec import BusContract, MessageCodec
from isg_hil.bus.supervision import MessageSupervisor


CATCH_UP_S = 3.0        # at most this long a query waits for the view to catch up with the bus
LATE_DELIVERY_MS = 1.0  # frames received this late (wall ms) are kept as late deliveries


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
    """Everything seen of one message."""

    def __init__(self, codec: MessageCodec):
        self.codec = codec
        self.names = [s.name for s in codec.message.signals]
        self.wall: list[float] = []
        self.values: list[tuple] = []
        self.valid: list[bool] = []          # length, CRC and counter all right
        self.supervisor = MessageSupervisor(codec)
        self.pending: list[tuple[float, bytes]] = []     # received, not yet decoded

    def decode_pending(self) -> None:
        """Decode and supervise the frames received since the last call (the caller holds the lock)."""
        pending, self.pending = self.pending, []
        for wall, payload in pending:
            ok = self.supervisor.frame(payload)
            try:
                decoded = self.codec.message.decode(payload, decode_choices=False)
                values = tuple(decoded[n] for n in self.names)
            except Exception:  # a frame too short to decode: kept as seen, with no values
                values = None
            self.wall.append(wall)
            self.values.append(values)
            self.valid.append(ok and values is not None)


class BusView(can.Listener):
    def __init__(self, bus: can.BusABC | None, contract: BusContract, time_scale: float = 1.0):
        """`bus` None: no Notifier; frames are fed to `on_message_received` by the caller."""
        self.bus, self.contract, self.time_scale = bus, contract, time_scale
        self.tracks = {c.frame_id: _Track(c) for c in contract.commands + contract.status}
        self.by_name = {t.codec.name: t for t in self.tracks.values()}
        self.signal_owner = {name: t for t in self.tracks.values() for name in t.names}
        self.unknown_frames = 0
        self.t0_wall: float | None = None    # wall time of simulated t = 0
        self.latest_wall = -np.inf           # send time of the newest frame received
        self.read_until = -np.inf            # the latest simulated instant a query has looked at
        self.late_deliveries: list[list[float]] = []     # [sent, received (wall s), worst ms] per stretch
        self.lock = threading.Condition()
        self.notifier = can.Notifier(bus, [self], timeout=0.05) if bus is not None else None

    # --- receiving (Notifier thread) ----------------------------------------------------------
    def on_message_received(self, msg: can.Message) -> None:
        track = self.tracks.get(msg.arbitration_id)
        if track is None or msg.is_error_frame or msg.is_remote_frame:
            if msg.arbitration_id not in self.contract.diagnostic_names:    # UDS frames are the tester's
                with self.lock:
                    self.unknown_frames += 1
            return
        received = time.time()
        with self.lock:
            track.pending.append((msg.timestamp, bytes(msg.data)))
            self.latest_wall = max(self.latest_wall, msg.timestamp)
            late_ms = (received - msg.timestamp) * 1e3
            if late_ms >= LATE_DELIVERY_MS:
                self._late_delivery(msg.timestamp, received, late_ms)
            self.lock.notify_all()

    def _late_delivery(self, sent: float, received: float, late_ms: float) -> None:
        """Late frames sent before the stretch so far was received belong to it (the holder of the lock)."""
        last = self.late_deliveries[-1] if self.late_deliveries else None
        if last is not None and sent <= last[1]:
            last[1], last[2] = max(last[1], received), max(last[2], late_ms)
        else:
            self.late_deliveries.append([sent, received, late_ms])

    def close(self) -> None:
        if self.notifier is not None:
            self.notifier.stop()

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
        `timeout_s` passed; whether it was. The Notifier thread decodes every frame in this process
        and can fall a second behind the bus on a loaded host: a window of the view that ends at
        `wall` is complete only once it has caught up."""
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
                wall = track.wall + [w for w, _ in track.pending]
            t = np.sort((np.array(wall) - (self.t0_wall or 0.0)) * self.time_scale)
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
            track.decode_pending()
        return track

    def latest(self, signal: str, valid_only: bool = True):
        """The last value of `signal` (from a frame that passed the E2E checks, by default)."""
        self.read_to()
        track = self._track_of(signal)
        i = track.names.index(signal)
        with self.lock:
            track.decode_pending()
            for values, ok in zip(reversed(track.values), reversed(track.valid)):
                if values is not None and (ok or not valid_only):
                    return values[i]
        raise LookupError(f"{signal}: no {'valid ' if valid_only else ''}frame of {track.codec.name} seen yet")

    def series(self, signal: str, t_from: float = -np.inf, t_to: float = np.inf,
               valid_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(times, values) of `signal` in [t_from, t_to] of simulated time."""
        self.read_to(t_to)
        track = self._track_of(signal)
        i = track.names.index(signal)
        with self.lock:
            track.decode_pending()
            rows = [(w, v[i]) for w, v, ok in zip(track.wall, track.values, track.valid)
                    if v is not None and (ok or not valid_only)]
        if not rows:
            return np.empty(0), np.empty(0)
        wall, values = np.array(rows).T
        t = (wall - (self.t0_wall or 0.0)) * self.time_scale
        keep = (t >= t_from) & (t <= t_to)
        return t[keep], values[keep]

    def table(self, message: str, t_from: float = -np.inf, t_to: float = np.inf) -> dict[str, np.ndarray]:
        """All signals of the valid frames of `message` in [t_from, t_to], aligned: {"t": ..., name: ...}."""
        self.read_to(t_to)
        track = self.by_name[message]
        with self.lock:
            track.decode_pending()
            rows = [(w, *v) for w, v, ok in zip(track.wall, track.values, track.valid) if v is not None and ok]
        data = np.array(rows, dtype=float).reshape(-1, 1 + len(track.names))
        t = (data[:, 0] - (self.t0_wall or 0.0)) * self.time_scale
        keep = (t >= t_from) & (t <= t_to)
        out = {"t": t[keep]}
        out.update({name: data[keep, 1 + i] for i, name in enumerate(track.names)})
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
            track.decode_pending()
            wall = np.array(track.wall)
            valid = np.array(track.valid, dtype=bool)
        t = (wall - (self.t0_wall or 0.0)) * self.time_scale if wall.size else wall
        keep = (t >= t_from) & (t <= t_to)
        return {"times": t[keep], "valid": valid[keep], "total": int(keep.sum()), "invalid": int((~valid[keep]).sum())}

    def supervision(self, message: str) -> MessageSupervisor:
        """The receive-side E2E bookkeeping of `message` since the view started."""
        self.read_to()
        return self._decoded(self.by_name[message]).supervisor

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
        track = self._decoded(self._track_of(signal))
        i = track.names.index(signal)
        start = len(track.values)
        deadline = time.monotonic() + timeout / self.time_scale
        last = None
        with self.lock:
            while True:
                track.decode_pending()
                for k in range(start, len(track.values)):
                    values = track.values[k]
                    if values is None or not track.valid[k]:
                        continue
                    last = values[i]
                    if all(test(last) for _, test in tests):
                        self.read_to()
                        return self.sim(track.wall[k]), last
                start = len(track.values)
                left = deadline - time.monotonic()
                if left <= 0:
                    self.read_to()
                    what = " and ".join(text for text, _ in tests)
                    raise ConditionTimeout(f"{signal} {what} not seen within {timeout:g} s "
                                           f"(last valid value: {last if last is not None else 'none'})")
                self.lock.wait(min(left, 0.1))
