"""What both bus shells share: a stop flag for SIGINT/SIGTERM, reading and sending a cycle's frames,
and the frame-statistics book."""

from __future__ import annotations

import signal
import threading
import time
from collections import Counter, deque

import can
import numpy as np

from isg_hil.bus.wire import RECORD, flags_of, message_of
from isg_hil.errors import UserError


class ShellError(RuntimeError, UserError):
    """A run on the bus that cannot go as asked (one-line message)."""


class StopFlag:
    """Set by SIGINT, SIGTERM or SIGHUP (a closed terminal); the loop checks it every cycle and stops cleanly."""

    def __init__(self):
        self.event = threading.Event()
        self.signal_name = ""

    def install(self) -> "StopFlag":
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        self.signal_name = signal.Signals(signum).name
        self.event.set()

    def __bool__(self) -> bool:
        return self.event.is_set()

    def set(self) -> None:
        self.event.set()


def frame(frame_id: int, payload: bytes, timestamp: float | None = None) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False, is_rx=False,
                       timestamp=time.time() if timestamp is None else timestamp)


def send_frames(bus: can.BusABC, msgs: list[can.Message]) -> None:
    """Send frames in order: in one write where the bus can (`send_batch` of the embedded bus), else
    one `send` each (socketcan, socketcand, ...)."""
    batch = getattr(bus, "send_batch", None)
    if batch is not None and len(msgs) > 1:
        batch(msgs)
    else:
        for msg in msgs:
            bus.send(msg)


def send_payloads(bus: can.BusABC, frames: list[tuple[int, bytes]]) -> None:
    """Send these (standard ID, payload) data frames in order: the embedded bus packs them into one
    write without a `can.Message` each (`send_payloads`); any other bus gets `send_frames`."""
    raw = getattr(bus, "send_payloads", None)
    if raw is not None:
        raw(frames)
    else:
        send_frames(bus, [frame(frame_id, payload) for frame_id, payload in frames])


def send_records(bus: can.BusABC, records: bytes) -> None:
    """Send these `bus.wire` records (frames sent, each with its own timestamp) in order: in one
    write where the bus takes records (the embedded bus's `send_records`), else as `can.Message`s."""
    if not records:
        return
    raw = getattr(bus, "send_records", None)
    if raw is not None:
        raw(records)
    else:
        send_frames(bus, [message_of(stamp, frame_id, flags, data[:dlc], rx=False)
                          for stamp, frame_id, flags, dlc, data in RECORD.iter_unpack(records)])


def drain(bus: can.BusABC) -> list[tuple[float, int, int, bytes]]:
    """Every frame the bus has now, as (timestamp, ID, flags of `bus.wire`, data), in bus order:
    the embedded bus's `drain` (no `can.Message` made of each), else `recv(0.0)` until None."""
    raw = getattr(bus, "drain", None)
    if raw is not None:
        return raw()
    frames = []
    while (msg := bus.recv(0.0)) is not None:
        data = bytes(msg.dlc) if msg.is_remote_frame else bytes(msg.data)     # as the embedded bus: DLC zero bytes
        frames.append((msg.timestamp, msg.arbitration_id, flags_of(msg), data))
    return frames


def drain_records(bus: can.BusABC) -> bytes:
    """`drain` as `bus.wire` records, one after the other: the embedded bus's own bytes, else
    packed from `drain`."""
    raw = getattr(bus, "drain_records", None)
    if raw is not None:
        return raw()
    return b"".join(RECORD.pack(stamp, frame_id, flags, len(data), data) for stamp, frame_id, flags, data in drain(bus))



def _percentiles_ms(counts_us: Counter, qs) -> list[float]:
    """Percentiles (nearest sample below) of periods counted per microsecond, in ms."""
    values, counts = zip(*sorted(counts_us.items()))
    cumulative = np.cumsum(counts)
    return [values[int(np.searchsorted(cumulative, q * (cumulative[-1] - 1), side="right"))] / 1e3 for q in qs]


class MessageBook:
    """Per message: frames sent and received, their periods (simulated time) and, for frames sent,
    the error of each period against the DBC cycle time as they left (wall time times the time
    scale), in bounded memory: the periods are multiples of the plant step, so a count per period
    (in us) holds them exactly. The loop files an event's frames with one call (`sent`, `received`:
    a list append each); the book counts them every `FOLD_EVERY` frames and before each reading."""

    RECENT = 21                          # the dashboard's period: the median of the last 20
    FOLD_EVERY = 128

    def __init__(self, names, cycle_s=None, time_scale: float = 1.0):
        self.names = list(names)
        self.index = {name: m for m, name in enumerate(self.names)}
        n = len(self.names)
        self.cycle_s = list(cycle_s) if cycle_s is not None else [0.0] * n
        self.time_scale = time_scale
        self.sent_count, self.received_count = [0] * n, [0] * n
        self.last_t: list[float | None] = [None] * n
        self.last_wall: list[float | None] = [None] * n
        self.periods_us = [Counter() for _ in range(n)]
        self.period_error_us = [Counter() for _ in range(n)]
        self._recent = [deque(maxlen=self.RECENT) for _ in range(n)]
        self.pending: list[tuple[int, float, float | None]] = []      # (message, t, wall; None: a frame received)
        self.unknown_frames = 0
        self.diagnostic_frames = 0           # UDS frames between a tester and the HCU (DBC diagnostic messages)

    def sent(self, messages: list[int], t: float, wall: float) -> None:
        """Frames of `messages` (indices into `names`) left at simulated `t`, wall time `wall`."""
        self.pending += [(m, t, wall) for m in messages]
        if len(self.pending) >= self.FOLD_EVERY:
            self.fold()

    def received(self, m: int, t: float) -> None:
        """A frame of message m came, filed at simulated `t`."""
        self.pending.append((m, t, None))
        if len(self.pending) >= self.FOLD_EVERY:
            self.fold()

    def restart_wall(self) -> None:
        """Periods against the cycle time count from here (the run's start)."""
        self.fold()
        self.last_wall = [None] * len(self.names)

    def fold(self) -> None:
        """Count the frames filed since the last fold: one tight loop over a batch, where a call per
        frame at each event paid for a cold start every time (the loop's events come after sleeps)."""
        if not self.pending:
            return
        pending, self.pending = self.pending, []
        last_t, last_wall, recent = self.last_t, self.last_wall, self._recent
        periods, errors, sent, received = self.periods_us, self.period_error_us, self.sent_count, self.received_count
        cycle_s, scale = self.cycle_s, self.time_scale
        for m, t, wall in pending:
            last = last_t[m]
            if last is not None:
                periods[m][round((t - last) * 1e6)] += 1
            last_t[m] = t
            recent[m].append(t)
            if wall is None:
                received[m] += 1
                continue
            sent[m] += 1
            last = last_wall[m]
            if last is not None:
                errors[m][round(abs((wall - last) * scale - cycle_s[m]) * 1e6)] += 1
            last_wall[m] = wall

    def recent(self, name: str) -> deque:
        """The simulated times of the last `RECENT` frames of message `name`."""
        self.fold()
        return self._recent[self.index[name]]

    def period_errors(self) -> dict:
        """Per message sent: p50, p99 and max of |period - cycle time| as the frames left (wall time
        times the time scale), in ms; None for a message without two frames."""
        self.fold()
        out = {}
        for name, counts in zip(self.names, self.period_error_us):
            if counts:
                p50, p99 = _percentiles_ms(counts, (0.5, 0.99))
                out[name] = {"p50": round(p50, 3), "p99": round(p99, 3), "max": round(max(counts) / 1e3, 3)}
        return out

    def summary(self) -> dict:
        self.fold()
        out = {}
        for m, name in enumerate(self.names):
            median = p99 = None
            if self.periods_us[m]:
                median, p99 = (round(p, 3) for p in _percentiles_ms(self.periods_us[m], (0.5, 0.99)))
            out[name] = {"sent": self.sent_count[m], "received": self.received_count[m],
                         "period_ms_median": median, "period_ms_p99": p99}
        return out
