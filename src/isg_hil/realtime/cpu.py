"""CPU seconds that processes spend over a stretch of a run, from their own CPU times.

The plant process reads its own (`time.process_time`: every thread, user and system); the HCU,
the relay and any other process by PID through psutil, with the descendants it has at each reading
(an HCU given as a shell script runs in a child). Read twice, at the loop's start and end, never
inside the loop; `per_simulated_second` divides by the simulated time the loop ran.
"""

from __future__ import annotations

import time

import psutil

SELF = "plant"


def _cpu_s(pid: int | None) -> float | None:
    if pid is None:
        return time.process_time()
    try:
        proc = psutil.Process(pid)
        total = 0.0
        for p in [proc, *proc.children(recursive=True)]:
            try:
                times = p.cpu_times()
                total += times.user + times.system
            except psutil.Error:
                pass
        return total
    except psutil.Error:
        return None                      # gone before it could be read


class CpuClock:
    """CPU seconds of this process (as `SELF`) and of named others between `start` and `stop`."""

    def __init__(self, pids: dict[str, int] | None = None):
        self.pids = {SELF: None, **(pids or {})}
        self.started: dict[str, float | None] = {}
        self.used: dict[str, float | None] = {}

    def start(self) -> None:
        self.started = {name: _cpu_s(pid) for name, pid in self.pids.items()}

    def stop(self) -> None:
        for name, pid in self.pids.items():
            now, then = _cpu_s(pid), self.started.get(name)
            self.used[name] = None if now is None or then is None else max(0.0, now - then)

    def per_simulated_second(self, simulated_s: float) -> dict[str, float | None]:
        if simulated_s <= 0:
            return dict.fromkeys(self.used)
        return {name: None if used is None else round(used / simulated_s, 4) for name, used in self.used.items()}
