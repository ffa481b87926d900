"""What both bus shells share: a stop flag for SIGINT/SIGTERM, reading and sending a cycle's frames,
and the frame-statistics book."""

from __future__ import annotations

import signal
import threading
import time
from collections import Counter, deque

import can
import numpy as np

from isg_hil.bus.wire import RECORD, flags_of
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
    """Per message: frames sent and received, and their periods (simulated time), in bounded memory:
    the periods are multiples of the plant step, so a count per period (in us) holds them exactly."""

    RECENT = 21                          # the dashboard's period: the median of the last 20

    def __init__(self, names):
        self.sent = dict.fromkeys(names, 0)
        self.received = dict.fromkeys(names, 0)
        self.last: dict[str, float | None] = dict.fromkeys(names)
        self.periods_us: dict[str, Counter] = {n: Counter() for n in names}
        self.recent: dict[str, deque] = {n: deque(maxlen=self.RECENT) for n in names}
        self.unknown_frames = 0
        self.diagnostic_frames = 0           # UDS frames between a tester and the HCU (DBC diagnostic messages)
        self.last_wall: dict[str, float | None] = dict.fromkeys(names)
        self.period_error_us: dict[str, Counter] = {n: Counter() for n in names}

    def _seen(self, name: str, t: float) -> None:
        last = self.last[name]
        if last is not None:
            self.periods_us[name][round((t - last) * 1e6)] += 1
        self.last[name] = t
        self.recent[name].append(t)

    def on_sent(self, name: str, t: float) -> None:
        self.sent[name] += 1
        self._seen(name, t)

    def on_sent_wall(self, name: str, wall: float, cycle_s: float, time_scale: float) -> None:
        """The wall time a frame left: its period against the DBC cycle time, in simulated time."""
        last = self.last_wall[name]
        if last is not None:
            self.period_error_us[name][round(abs((wall - last) * time_scale - cycle_s) * 1e6)] += 1
        self.last_wall[name] = wall

    def period_errors(self) -> dict:
        """Per message sent: p50, p99 and max of |period - cycle time| as the frames left (wall time
        times the time scale), in ms; None for a message without two frames."""
        out = {}
        for name, counts in self.period_error_us.items():
            if counts:
                p50, p99 = _percentiles_ms(counts, (0.5, 0.99))
                out[name] = {"p50": round(p50, 3), "p99": round(p99, 3), "max": round(max(counts) / 1e3, 3)}
        return out

    def on_received(self, name: str, t: float) -> None:
        self.received[name] += 1
        self._seen(name, t)

    def summary(self) -> dict:
        out = {}
        for name in self.sent:
            median = p99 = None
            if self.periods_us[name]:
                median, p99 = (round(p, 3) for p in _percentiles_ms(self.periods_us[name], (0.5, 0.99)))
            out[name] = {"sent": self.sent[name], "received": self.received[name],
                         "period_ms_median": median, "period_ms_p99": p99}
        return out
