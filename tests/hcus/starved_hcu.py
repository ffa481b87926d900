"""Our HCU, starved of its core by another real-time task: for testing the harness's verdicts.

    python tests/hcus/starved_hcu.py [HOG_MS [EVERY_MS]]

pins itself to CPU 0 as a normal task (ISG_HIL_SCHED_FIFO=0, so our HCU does not ask for SCHED_FIFO),
starts a hog outside its process tree that spins HOG_MS (default 60) of every EVERY_MS (default 500)
wall milliseconds on CPU 0 at SCHED_FIFO 5 (below the bench's 10, so the bench is not starved),
then becomes `isg-hil hcu`. The HCU itself is correct; while the hog spins it is ready to run but
gets no CPU, so its command frames stop: the harness must call that the machine's doing (error:
HCU starved), not a failure of the HCU.
"""

from __future__ import annotations

import os
import sys
import time


def hog(hcu_pid: int, spin_s: float, every_s: float) -> None:
    os.sched_setaffinity(0, {0})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
    deadline = time.monotonic() + 300.0
    time.sleep(every_s)
    while time.monotonic() < deadline:
        try:
            os.kill(hcu_pid, 0)
        except ProcessLookupError:
            return
        end = time.monotonic() + spin_s
        while time.monotonic() < end:
            pass
        time.sleep(every_s - spin_s)


def main() -> None:
    spin_ms = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    every_ms = float(sys.argv[2]) if len(sys.argv) > 2 else 500.0
    hcu_pid = os.getpid()
    if os.fork() == 0:                   # double fork: the hog is not a descendant of the HCU
        os.setsid()
        if os.fork() == 0:
            try:
                hog(hcu_pid, spin_ms / 1e3, every_ms / 1e3)
            finally:
                os._exit(0)
        os._exit(0)
    os.wait()
    os.sched_setaffinity(0, {0})
    os.environ["ISG_HIL_SCHED_FIFO"] = "0"
    scale = os.environ.get("ISG_HIL_TIME_SCALE", "1")
    os.execv(sys.executable, [sys.executable, "-m", "isg_hil.cli", "hcu", "--time-scale", scale])


if __name__ == "__main__":
    main()
