"""Whether the machine itself froze: a CPU that no task of this system could use for a while.

On a shared virtual machine the host may take a virtual CPU away for milliseconds, and the kernel
itself may keep a CPU in a long section with preemption off. Every task on that CPU stops, but
none of them waits on a run queue (nothing of the guest ran instead). Steal time says how much
the host took in all (`realtime.cpu`, `bus.host_steal_pct`), where the hypervisor reports it (this
project's machines have shown 0 for hours and then a sixth of the CPUs' time), but not when. A gap in an HCU's frames that its run-queue wait (`realtime.schedstat`) does
not explain may be such a freeze.

A probe pinned to each CPU at the highest real-time priority (SCHED_FIFO 99, above the bench's 10)
sleeps `PERIOD_S` at a time and measures how late it wakes. No task can hold it off, so a wake
N ms late means that CPU was unavailable to every task for about N ms. It costs each CPU one short
wake-up every 2 ms. Without permission for SCHED_FIFO 99 it does not run (a normal-priority probe
would measure run-queue waits, not freezes).

    python -m isg_hil.realtime.freeze --cpu N --out FILE [--min-ms M]   # until SIGTERM

appends each freeze to FILE as it ends, one JSON line [wall_from, wall_to, ms] (so that a reader
sees the freezes so far while it runs: the harness judges each test on those of its own time), and
a line null if the probe gave up because it cost its CPU more than MAX_CPU_SHARE (a slow guest,
e.g. the vcan VM: it stops rather than starve the bench).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from isg_hil.processes import child_setup, end

PERIOD_S = 0.002
PRIORITY = 99
READY = "probing"
MAX_CPU_SHARE = 0.05        # a probe that costs its CPU more than this (a slow guest) stops: it must not starve the bench


def permitted() -> bool:
    """Whether this process may use SCHED_FIFO 99 and CPU affinity (Linux, root or RLIMIT_RTPRIO)."""
    if not (hasattr(os, "sched_setscheduler") and hasattr(os, "sched_setaffinity")):
        return False
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return os.geteuid() == 0 or soft == resource.RLIM_INFINITY or soft >= PRIORITY


def probe(cpu: int, min_ms: float, stop, seen=lambda episode: None) -> list[list[float]] | None:
    """Wake every PERIOD_S on `cpu` until `stop()`; the wakes `min_ms` or more late, as
    [wall at the wake before (the freeze began after it), wall at the wake, ms late], each also
    handed to `seen` when it is measured. None if the probe cost more than MAX_CPU_SHARE of its CPU
    over a second (then it stopped at once: at SCHED_FIFO 99 it would take the CPU)."""
    episodes = []
    due, last_wall = time.monotonic() + PERIOD_S, time.time()
    window_wall, window_cpu = time.monotonic(), time.thread_time()
    while not stop():
        if time.monotonic() - window_wall >= 1.0:
            if (time.thread_time() - window_cpu) / (time.monotonic() - window_wall) > MAX_CPU_SHARE:
                return None
            window_wall, window_cpu = time.monotonic(), time.thread_time()
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        now, wall = time.monotonic(), time.time()
        late = now - due
        if late * 1e3 >= min_ms:
            episodes.append([round(last_wall, 6), round(wall, 6), round(late * 1e3, 3)])
            seen(episodes[-1])
        last_wall = wall
        due = max(due + PERIOD_S, now + 0.5 * PERIOD_S)      # a freeze is measured once, not caught up
    return episodes


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m isg_hil.realtime.freeze")
    p.add_argument("--cpu", type=int, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--min-ms", type=float, default=1.0)
    args = p.parse_args(argv)
    os.sched_setaffinity(0, {args.cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PRIORITY))
    done = []
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, lambda *_: done.append(True))
    with args.out.open("w", buffering=1) as out:       # line-buffered: each freeze is in the file once seen
        print(READY, flush=True)
        episodes = probe(args.cpu, args.min_ms, lambda: bool(done), lambda e: out.write(json.dumps(e) + "\n"))
        if episodes is None:
            out.write("null\n")
        while episodes is None and not done:          # gave up: wait to be stopped, costing nothing
            signal.pause()
    return 0


class FreezeProbes:
    """One probe per CPU this process may use, each a process of its own; `seen()` gives every
    freeze so far, [wall_from, wall_to, ms], in time order ([] where probes are not permitted),
    `stop()` the same at the end."""

    def __init__(self, out_dir: Path, min_ms: float):
        self.files, self.processes = [], []
        self.running = permitted()
        if not self.running:
            return
        for cpu in sorted(os.sched_getaffinity(0)):
            out = Path(out_dir) / f"freeze-cpu{cpu}.json"
            process = subprocess.Popen([sys.executable, "-m", "isg_hil.realtime.freeze", "--cpu", str(cpu),
                                        "--out", str(out), "--min-ms", repr(min_ms)], stdout=subprocess.PIPE,
                                       stderr=subprocess.DEVNULL, text=True, start_new_session=True,
                                       preexec_fn=child_setup())
            self.files.append(out)
            self.processes.append(process)
        for process in self.processes:
            process.stdout.readline()                  # READY: it is pinned and at its priority

    def seen(self) -> list[list[float]]:
        """The freezes the probes have measured so far; `running` is False from when one of them gave
        up (too costly), and then nothing is reported: one CPU's freezes alone would be half the truth."""
        seen = []
        for out in self.files:
            try:
                lines = out.read_text().splitlines()
            except OSError:
                continue
            for line in lines:
                try:
                    episode = json.loads(line)
                except ValueError:                     # a line being written
                    continue
                if episode is None:
                    self.running = False
                else:
                    seen.append(episode)
        return sorted(seen) if self.running else []

    def stop(self) -> list[list[float]]:
        """Stop the probes; what they saw (`seen`)."""
        for process in self.processes:
            end(process)
        self.processes = []
        seen = self.seen()
        for out in self.files:
            out.unlink(missing_ok=True)
        self.files = []
        return seen


if __name__ == "__main__":
    sys.exit(main())
