"""Drift-free deadlines on a step grid for one loop thread, woken by its next deadline.

Step n of a loop is due at `t0 + n * step` on a monotonic clock, so sleep errors never accumulate.
A loop does not wake every step: it sleeps until the step of its next event (`EventClock.wait_for`);
the frames that came meanwhile wait in its bus's socket until that event reads them (a wake per
frame costs a process on this kind of machine more than reading the frame). Waiting only
sleeps by default; `spin_s` adds a spin before each deadline, at most a tenth of a step (the CPU is
shared with the peers; BENCHMARKS.md has what a spin buys at each time scale). A late event is not
skipped (simulated time stays exact); later events run back to back until the loop has caught up.
The lateness of each wake is recorded for the jitter statistics; one a whole step or more late is a
deadline miss. The clock reads time through a `Timebase`: the system's (`SystemTimebase`), or a
simulated one in the tests, so that a shell can be run with no wall time at all.
`try_realtime_priority` adds SCHED_FIFO where permitted.
"""

from __future__ import annotations

import os
import select
import sys
import time
from dataclasses import dataclass

from isg_hil.realtime.quantiles import StreamQuantiles

PR_SET_TIMERSLACK = 29
SPIN_SHARE = 0.1      # never spin more than this share of the period: the CPU is shared with the peers


@dataclass
class LoopStats:
    steps: int                  # steps the loop went through (each event wake is one of them)
    events: int                 # wakes at an event's deadline
    deadline_misses: int
    jitter_us_p50: float
    jitter_us_p99: float
    jitter_us_max: float
    realtime_features: list

    def as_dict(self) -> dict:
        return {"steps": self.steps, "events": self.events, "deadline_misses": self.deadline_misses,
                "jitter_us_p50": round(self.jitter_us_p50, 1), "jitter_us_p99": round(self.jitter_us_p99, 1),
                "jitter_us_max": round(self.jitter_us_max, 1), "realtime": self.realtime_features}


def reduce_timer_slack() -> bool:
    """Linux lets a sleeping thread wake up to 50 us late by default (timer slack); ask for 1 us."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, 1000, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


REALTIME_PRIORITY = 10   # SCHED_FIFO priority: above every normal task, below the kernel's own threads (50+)
FIFO_REFUSED = "SCHED_FIFO not permitted"


def sched_fifo_in_effect(features: list[str]) -> bool:
    return any(f.startswith("SCHED_FIFO") and f != FIFO_REFUSED for f in features)


def pin_to_cpus(spec: str) -> str:
    """Pin this process to the CPUs of `spec` ("1" or "0,1"); what is in effect, for the summary."""
    try:
        cpus = {int(part) for part in spec.split(",")}
        os.sched_setaffinity(0, cpus)
    except (ValueError, OSError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else f"not CPU numbers: {spec!r}"
        return f"CPU affinity refused ({reason})"
    return "CPU affinity " + ",".join(str(c) for c in sorted(cpus))


def try_realtime_priority() -> list[str]:
    """Use what the OS permits: 1 us timer slack and SCHED_FIFO, unless `ISG_HIL_SCHED_FIFO=0`;
    with `ISG_HIL_CPU_AFFINITY=1` (or `0,1`) also pin the process to those CPUs (off by default:
    on two cores the plant, the HCU and the relay do best when each may take whichever is free).

    SCHED_FIFO matters most at a high time scale: three busy processes (plant, HCU, bus relay)
    share two cores, and under the normal scheduler a woken process can wait a few milliseconds
    for its core, which at 10x is already the 3-cycle command timeout. A FIFO task runs as soon
    as it wakes. The loops sleep most of each period, and Linux keeps 5 % of every core for
    normal tasks anyway (sched_rt_runtime_us), so this cannot lock a machine up.
    SCHED_RESET_ON_FORK: children (a dashboard, somebody's `--hcu-cmd`) start as normal tasks.

    Returns what is in effect, for the summary."""
    features = ["absolute deadlines", "event wakes"]
    if sys.platform == "linux" and reduce_timer_slack():
        features.append("timer slack 1 us")
    if os.environ.get("ISG_HIL_SCHED_FIFO", "1") != "0" and hasattr(os, "sched_setscheduler"):
        try:
            policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
            os.sched_setscheduler(0, policy, os.sched_param(REALTIME_PRIORITY))
            features.append(f"SCHED_FIFO {REALTIME_PRIORITY}")
        except OSError:
            features.append(FIFO_REFUSED)
    if os.environ.get("ISG_HIL_CPU_AFFINITY") and hasattr(os, "sched_setaffinity"):
        features.append(pin_to_cpus(os.environ["ISG_HIL_CPU_AFFINITY"]))
    return features


HELD_MAX_MISSED_PCT = 10.0   # more plant events than this a step or more late: the bench did not keep time


def missed_pct(loop: dict) -> float:
    """The share of the plant's event wakes that came a step period or more late (`bus.loop`), in %."""
    return 100.0 * loop.get("deadline_misses", 0) / max(1, loop.get("events", loop.get("steps", 0)))


def kept_time(loop: dict) -> bool:
    """Whether the plant loop kept the time scale: a run where it did not (the machine cannot
    compute the bench at that scale) is no real-time result, whatever its timeouts say."""
    return missed_pct(loop) <= HELD_MAX_MISSED_PCT


class HeldCollector:
    """Python's cyclic garbage collector kept off a loop's deadlines. Inside `with`, the set-up's
    objects are frozen out of every collection and automatic collections are off: the loop calls
    `between_cycles()` where it has time, which collects the youngest generation when Python itself
    would (its allocation threshold), but never an older one. An automatic collection escalates to
    the older generations now and then, at a fixed count of allocations, and a full one scans every
    live object: a stall of milliseconds at the same simulated instant of every run. Objects that
    survive a young collection are live ones; the loops make no reference cycles per cycle (the
    watcher's memory figures would show them as growth)."""

    def __enter__(self) -> "HeldCollector":
        import gc

        self._gc = gc
        gc.freeze()
        self.was_enabled = gc.isenabled()
        gc.disable()
        self.threshold = gc.get_threshold()[0]
        return self

    def between_cycles(self) -> None:
        if self._gc.get_count()[0] >= self.threshold:
            self._gc.collect(0)

    def __exit__(self, *exc) -> None:
        if self.was_enabled:
            self._gc.enable()


class SystemTimebase:
    """The machine's clocks; `wait` sleeps, in `select` on the bus's socket where one is given (a
    loop that reads a frame when it comes: the replay)."""

    perf = staticmethod(time.perf_counter)     # monotonic seconds: the deadlines
    wall = staticmethod(time.time)             # epoch seconds: frame timestamps
    sleep = staticmethod(time.sleep)

    def __init__(self, bus=None):
        try:
            self.fd = bus.fileno() if bus is not None else None
        except (NotImplementedError, AttributeError, OSError):
            self.fd = None                     # a bus without a socket: its frames are read at events
        self.wakes_for_frames = self.fd is not None

    def wait(self, deadline: float) -> bool:
        """Sleep until `deadline` (perf seconds) or until the bus has a frame; True for a frame."""
        left = deadline - time.perf_counter()
        if left <= 0:
            return False
        if self.fd is None:
            time.sleep(left)
            return False
        readable, _, _ = select.select((self.fd,), (), (), left)
        return bool(readable)


class EventClock:
    """Steps of `step_s` from `start()`; the loop waits for the steps its events fall on."""

    def __init__(self, step_s: float, spin_s: float = 0.0, capacity: int = 1 << 16, timebase=None):
        if step_s <= 0:
            raise ValueError("step must be > 0")
        self.period = step_s
        self.spin = min(spin_s, SPIN_SHARE * step_s)
        self.timebase = timebase if timebase is not None else SystemTimebase()
        self.t0 = 0.0
        self.last = -1                          # the last step waited for
        self.lateness = StreamQuantiles(capacity, keep_recent=capacity // 4)
        self.misses = 0
        self.features = ["absolute deadlines", "event wakes"]

    def start(self) -> None:
        self.t0 = self.timebase.perf()
        self.last = -1

    def due(self, n: int) -> float:
        return self.t0 + n * self.period

    def step_at(self, now: float) -> int:
        """The first step due at or after `now`: where a frame that came at `now` belongs."""
        n = max(0, int((now - self.t0) / self.period))
        while n > 0 and self.due(n - 1) >= now:
            n -= 1
        while self.due(n) < now:
            n += 1
        return n

    def wait_for(self, n: int) -> float:
        """Block until step `n` is due; the lateness at step `n` in seconds."""
        tb, due = self.timebase, self.t0 + n * self.period
        wake = due - self.spin
        while True:
            now = tb.perf()
            if now >= wake:
                break
            tb.wait(wake)
        if now < due:
            while now < due:                    # the spin, if any
                now = tb.perf()
        elif now - due >= self.period:
            # late: the event runs at once, but first lets any peer of the same priority run (under
            # SCHED_FIFO a loop catching up would otherwise keep its core from the HCU and the relay)
            os.sched_yield()
        late = now - due
        if late >= self.period:
            self.misses += 1
        self.lateness.add(late)
        self.last = n
        return late

    def stats(self) -> LoopStats:
        late = self.lateness
        steps = self.last + 1
        if late.count == 0:
            return LoopStats(steps, 0, 0, 0.0, 0.0, 0.0, self.features)
        p50, p99 = late.percentiles([50, 99])
        return LoopStats(steps, late.count, self.misses, p50 * 1e6, p99 * 1e6, late.max * 1e6, self.features)
