"""Resident memory of the processes of a bus run (plant, HCU, relay), sampled over the run.

A soak run (`isg-hil run --repeat 5 ...`) must not grow: `summary.json`'s `bus.memory` gives, per
process, the resident set at the end of the first cycle, the largest one after it and the growth in
% between them, with the samples on the simulated time axis. Sampled by psutil once per `period_s`
of wall time, in the watcher process (`realtime.watch`), not in the plant's.
"""

from __future__ import annotations

import threading
import time

import psutil

PERIOD_S = 1.0


class MemoryWatch:
    def __init__(self, pids: dict[str, int], period_s: float = PERIOD_S):
        self.pids, self.period_s = dict(pids), period_s
        self.samples: dict[str, list[tuple[float, int]]] = {name: [] for name in pids}   # (wall, bytes)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="memory-watch", daemon=True)

    def start(self) -> MemoryWatch:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)

    def _sample(self, processes: dict) -> None:
        wall = time.time()
        for name, process in processes.items():
            try:
                self.samples[name].append((wall, process.memory_info().rss))
            except psutil.Error:          # gone (the HCU ended first) or not ours to read
                pass

    def _run(self) -> None:
        processes = {}
        for name, pid in self.pids.items():
            try:
                processes[name] = psutil.Process(pid)
            except psutil.Error:
                pass
        self._sample(processes)
        while not self._stop.wait(self.period_s):
            self._sample(processes)
        self._sample(processes)

    def summary(self, started_wall: float | None, time_scale: float, first_cycle_s: float | None,
                end_wall: float | None = None) -> dict:
        return memory_summary(self.samples, self.period_s, started_wall, time_scale, first_cycle_s, end_wall)


def memory_summary(samples_by_name: dict, period_s: float, started_wall: float | None, time_scale: float,
                   first_cycle_s: float | None, end_wall: float | None = None) -> dict:
    """Per process: the samples of the run as [t_s, MB] (simulated time), and with `first_cycle_s`
    (the end of the first of several cycles) the RSS there, the largest after it and the growth
    in %. Samples after `end_wall` (the plant assembling its results) are not the run's: the
    last of them is given as `after_run_MB`."""
    out = {"period_s": period_s, "processes": {}}
    for name, samples in samples_by_name.items():
        if not samples or started_wall is None:
            continue
        during = [(w, rss) for w, rss in samples if end_wall is None or w <= end_wall] or samples[:1]
        points = [(round((wall - started_wall) * time_scale, 1), round(rss / 2**20, 2)) for wall, rss in during]
        entry = {"samples": points, "max_MB": max(mb for _, mb in points)}
        if len(during) < len(samples):
            entry["after_run_MB"] = round(samples[-1][1] / 2**20, 2)
        if first_cycle_s is not None:
            at_end = [mb for t, mb in points if t <= first_cycle_s]
            after = [mb for t, mb in points if t > first_cycle_s]
            if at_end and after:
                entry["first_cycle_MB"] = at_end[-1]
                entry["max_after_first_cycle_MB"] = max(after)
                entry["growth_pct"] = round(100.0 * (max(after) / at_end[-1] - 1.0), 2)
        out["processes"][name] = entry
    return out
