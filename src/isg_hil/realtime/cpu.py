"""CPU seconds that processes spend over a stretch of a run, from their own CPU times.

The plant process reads its own (`time.process_time`: every thread, user and system); the HCU,
the relay and any other process by PID through psutil, with the descendants it has at each reading
(an HCU given as a shell script runs in a child). Read twice, at the loop's start and end, never
inside the loop; `per_simulated_second` divides by the simulated time the loop ran. Beside them,
the share of the machine's CPU time that its host took meanwhile (`steal` of /proc/stat, where the
hypervisor reports it; 0 where it does not): a bench whose host takes a sixth of its CPUs cannot
keep a time scale it keeps on a quiet host, whatever its own cost.
"""

from __future__ import annotations

import time
from pathlib import Path

import psutil

SELF = "plant"
PROC_STAT = Path("/proc/stat")


def _cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) clock ticks of all CPUs since boot, or None where /proc/stat is not there."""
    try:
        fields = [int(x) for x in PROC_STAT.read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    if len(fields) < 8:
        return None
    return fields[7], sum(fields[:8])          # user nice system idle iowait irq softirq steal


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
        self.steal_pct: float | None = None           # the host's share of the CPUs' time in between

    def start(self) -> None:
        self.started = {name: _cpu_s(pid) for name, pid in self.pids.items()}
        self.ticks = _cpu_ticks()

    def stop(self) -> None:
        for name, pid in self.pids.items():
            now, then = _cpu_s(pid), self.started.get(name)
            self.used[name] = None if now is None or then is None else max(0.0, now - then)
        end, start = _cpu_ticks(), getattr(self, "ticks", None)
        self.steal_pct = None
        if end is not None and start is not None and end[1] > start[1]:
            self.steal_pct = round(100.0 * (end[0] - start[0]) / (end[1] - start[1]), 1)

    def per_simulated_second(self, simulated_s: float) -> dict[str, float | None]:
        if simulated_s <= 0:
            return dict.fromkeys(self.used)
        return {name: None if used is None else round(used / simulated_s, 4) for name, used in self.used.items()}
