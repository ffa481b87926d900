"""A drift-free periodic clock for one loop thread.

The n-th step is due at `t0 + n * period` on `time.perf_counter` (monotonic), so sleep errors never
accumulate. Waiting sleeps until `spin_s` before the deadline, then spins: `time.sleep` alone wakes
a few hundred microseconds late on Linux, the spin takes that error away at the cost of a little CPU
(at most a tenth of the period: at a high time scale the HCU and the bus need the cores more
than the plant needs a sharp start). `try_realtime_priority` adds SCHED_FIFO where permitted.
A late step is not skipped (simulated time stays exact); later steps run back to back until the
loop has caught up. The lateness of each step's start is recorded for the jitter statistics; a step
that starts a whole period or more late is a deadline miss.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

from isg_hil.realtime.quantiles import StreamQuantiles

PR_SET_TIMERSLACK = 29
SPIN_SHARE = 0.1      # never spin more than this share of the period: the CPU is shared with the peers


@dataclass
class LoopStats:
    steps: int
    deadline_misses: int
    jitter_us_p50: float
    jitter_us_p99: float
    jitter_us_max: float
    realtime_features: list

    def as_dict(self) -> dict:
        return {"steps": self.steps, "deadline_misses": self.deadline_misses,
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
    features = ["absolute deadlines", "sleep then spin"]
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


HELD_MAX_MISSED_PCT = 10.0   # more plant steps than this a period or more late: the bench did not keep time


def missed_pct(loop: dict) -> float:
    """The share of plant steps that started a step period or more late (`bus.loop`), in %."""
    return 100.0 * loop.get("deadline_misses", 0) / max(1, loop.get("steps", 0))


def kept_time(loop: dict) -> bool:
    """Whether the plant loop kept the time scale: a run where it did not (the machine cannot
    compute the bench at that scale) is no real-time result, whatever its timeouts say."""
    return missed_pct(loop) <= HELD_MAX_MISSED_PCT


class DeadlineClock:
    def __init__(self, period_s: float, spin_s: float = 200e-6, capacity: int = 1 << 16):
        if period_s <= 0:
            raise ValueError("period must be > 0")
        self.period = period_s
        self.spin = min(spin_s, SPIN_SHARE * period_s)
        self.t0 = 0.0
        self.n = 0
        self.lateness = StreamQuantiles(capacity, keep_recent=capacity // 4)
        self.misses = 0
        self.features = ["absolute deadlines", "sleep then spin"]

    def start(self) -> None:
        self.t0 = time.perf_counter()
        self.n = 0

    def due(self, n: int | None = None) -> float:
        return self.t0 + (self.n if n is None else n) * self.period

    def wait_next(self) -> float:
        """Block until the next step is due; returns its lateness in seconds."""
        due = self.t0 + self.n * self.period
        now = time.perf_counter()
        if now < due - self.spin:
            time.sleep(due - self.spin - now)
        elif now >= due:
            # late: the step runs at once, but first lets any peer of the same priority run (under
            # SCHED_FIFO a loop catching up would otherwise keep its core from the HCU and the relay)
            os.sched_yield()
        while True:
            now = time.perf_counter()
            if now >= due:
                break
        late = now - due
        self._record(late)
        self.n += 1
        return late

    def _record(self, late: float) -> None:
        if late >= self.period:
            self.misses += 1
        self.lateness.add(late)

    def stats(self) -> LoopStats:
        late = self.lateness
        if late.count == 0:
            return LoopStats(0, 0, 0.0, 0.0, 0.0, self.features)
        p50, p99 = late.percentiles([50, 99])
        return LoopStats(late.count, self.misses, p50 * 1e6, p99 * 1e6, late.max * 1e6, self.features)
