"""How long a process waited for a CPU while it was ready to run (Linux's run-queue wait).

`/proc/PID/task/TID/schedstat` holds three counters per thread: time on a CPU (ns), time spent
runnable on a run queue without a CPU (ns), and time slices run (the kernel's
Documentation/scheduler/sched-stats.rst). A thread that sleeps in a `select`, a timer or a blocked
read does not add to the second counter; one that is ready but finds every core taken does. So a
gap in an HCU's frames while one of its threads waited on the run queue is the machine's doing, and
a gap while it slept or computed is the HCU's own.

`RunQueueWatch` samples the counter of every thread of a process and of its descendants (a command
given as a shell script runs the HCU in a child) and keeps the episodes in which one of them waited:
runs of samples each with at least `min_wait_ms` of waiting, with the most any one thread waited
per sample summed over the run.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

PROC = Path("/proc")
SAMPLE_PERIOD_S = 0.01      # run-queue wait sampled every 10 ms of wall time


def counted_wait_ms(limit_ms: float, period_s: float = SAMPLE_PERIOD_S) -> float:
    """The wait within one sample from which it counts: the limit itself, or half a sample if the
    limit is longer (it is then reached over consecutive samples). A loaded host gives every process
    short waits; summed over long stretches they would void real failures."""
    return min(limit_ms, 0.5 * period_s * 1e3)


def in_simulated_time(episodes, started_wall: float | None, time_scale: float, end_s: float | None = None) -> list:
    """Episodes (wall_from, wall_to, ms) as [t_from, t_to, ms] in simulated s of a run that started at
    `started_wall` (None: it never started); those that began before it (a process starting up) or
    after `end_s` are not the run's."""
    out = []
    if started_wall is None:
        return out
    for a, b, ms in list(episodes):
        t_from, t_to = (a - started_wall) * time_scale, (b - started_wall) * time_scale
        if t_from >= 0 and (end_s is None or t_from <= end_s):
            out.append([round(t_from, 3), round(t_to, 3), ms])
    return out


def available(proc: Path = PROC) -> bool:
    return (proc / "self" / "schedstat").is_file()


def descendants(pid: int, proc: Path = PROC) -> set[int]:
    """`pid` and every process below it."""
    parent_of = {}
    for entry in proc.iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
                parent_of[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    found, frontier = {pid}, [pid]
    while frontier:
        parent = frontier.pop()
        children = [child for child, p in parent_of.items() if p == parent and child not in found]
        found.update(children)
        frontier.extend(children)
    return found


class RunQueueWatch:
    """Samples a process tree's run-queue wait in a thread; `episodes` as (wall_from, wall_to, wait_ms),
    wall times on `time.time()`'s scale."""

    def __init__(self, pid: int, period_s: float = SAMPLE_PERIOD_S, min_wait_ms: float = 1.0, rescan_s: float = 2.0,
                 proc: Path = PROC, capacity: int = 10_000):
        self.pid, self.period_s, self.min_wait_ms, self.rescan_s = pid, period_s, min_wait_ms, rescan_s
        self.proc, self.capacity = proc, capacity
        self.episodes: list[tuple[float, float, float]] = []
        self.dropped = 0
        self.samples = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"runqueue-{pid}", daemon=True)

    def start(self) -> RunQueueWatch:
        if available(self.proc):
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(1.0)

    def _open(self, pids: set[int]) -> dict[tuple[int, int], int]:
        """An open descriptor on the schedstat file of every thread of `pids` (read with pread per
        sample: one syscall per thread instead of a directory listing and an open, read, close)."""
        fds = {}
        for pid in pids:
            try:
                tids = os.listdir(self.proc / str(pid) / "task")
            except OSError:
                continue
            for tid in tids:
                try:
                    fds[(pid, int(tid))] = os.open(self.proc / str(pid) / "task" / tid / "schedstat", os.O_RDONLY)
                except (OSError, ValueError):
                    pass
        return fds

    @staticmethod
    def _close(fds: dict) -> None:
        for fd in fds.values():
            os.close(fd)

    @staticmethod
    def _read(fds: dict) -> dict[tuple[int, int], int]:
        waits = {}
        for key, fd in fds.items():
            try:
                waits[key] = int(os.pread(fd, 96, 0).split()[1])
            except (OSError, IndexError, ValueError):
                pass                                       # the thread has ended
        return waits

    def _run(self) -> None:
        fds = self._open(descendants(self.pid, self.proc))
        next_scan = time.monotonic() + self.rescan_s
        last, last_wall = self._read(fds), time.time()
        episode = None                                     # [wall_from, wall_to, wait_ms]
        try:
            while not self._stop.wait(self.period_s):
                if time.monotonic() >= next_scan:
                    self._close(fds)
                    fds = self._open(descendants(self.pid, self.proc))
                    next_scan = time.monotonic() + self.rescan_s
                now = self._read(fds)
                wall = time.time()
                self.samples += 1
                worst_ms = max((wait - last[key] for key, wait in now.items() if key in last), default=0) / 1e6
                if worst_ms >= self.min_wait_ms:
                    if episode is None:
                        # the kernel adds a wait to run_delay when it ends (the task gets the CPU):
                        # it ended after the sample before, so it began no earlier than its length before that
                        episode = [last_wall - worst_ms / 1e3, wall, 0.0]
                    episode[1] = wall
                    episode[2] += worst_ms
                elif episode is not None:
                    self._keep(episode)
                    episode = None
                last, last_wall = now, wall
                if not now:                                   # the process tree has ended
                    break
        finally:
            self._close(fds)
        if episode is not None:
            self._keep(episode)

    def _keep(self, episode: list) -> None:
        if len(self.episodes) < self.capacity:
            self.episodes.append((episode[0], episode[1], round(episode[2], 3)))
        else:
            self.dropped += 1
