"""What both bus shells share: a stop flag for SIGINT/SIGTERM and the frame-statistics book."""

from __future__ import annotations

import signal
import threading
import time

import can
import numpy as np


class ShellError(RuntimeError):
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


def frame(frame_id: int, payload: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False, is_rx=False, timestamp=time.time())


class MessageBook:
    """Per message: frames sent and received, and their times (simulated seconds)."""

    def __init__(self, names):
        self.sent = dict.fromkeys(names, 0)
        self.received = dict.fromkeys(names, 0)
        self.times: dict[str, list[float]] = {n: [] for n in names}
        self.unknown_frames = 0
        self.latency_s: list[float] = []     # wall time from the sender's timestamp to our receive

    def on_latency(self, seconds: float) -> None:
        self.latency_s.append(seconds)

    def latency_summary(self) -> dict:
        if not self.latency_s:
            return {"p50": None, "p99": None, "max": None}
        lat = np.array(self.latency_s) * 1e6
        p50, p99 = np.percentile(lat, [50, 99])
        return {"p50": round(float(p50), 1), "p99": round(float(p99), 1), "max": round(float(lat.max()), 1)}

    def on_sent(self, name: str, t: float) -> None:
        self.sent[name] += 1
        self.times[name].append(t)

    def on_received(self, name: str, t: float) -> None:
        self.received[name] += 1
        self.times[name].append(t)

    def summary(self) -> dict:
        out = {}
        for name in self.sent:
            periods = np.diff(np.array(self.times[name])) * 1000.0
            out[name] = {"sent": self.sent[name], "received": self.received[name],
                         "period_ms_median": round(float(np.median(periods)), 3) if periods.size else None,
                         "period_ms_p99": round(float(np.percentile(periods, 99)), 3) if periods.size else None}
        return out
