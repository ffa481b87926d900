"""A process of its own that watches the processes of a bus run: run-queue waits and resident memory.

Reading /proc costs the reader the GIL: a run-queue sample of one process takes 0.1-0.7 ms, a scan
for its descendants about 20 ms on a loaded host, against a plant step of 100 us of wall time at 10x.
So `isg-hil run` does not watch from its own (the plant's) process: it starts

    python -m isg_hil.realtime.watch --out FILE [--wait NAME=PID ...] [--memory NAME=PID ...]

as a normal task, and stops it with SIGTERM at the end of the loop; the watcher then writes
{"waits": {NAME: [[wall_from, wall_to, ms], ...]}, "memory": {NAME: [[wall, bytes], ...]}} to FILE.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from isg_hil.processes import child_setup, end


def _named_pid(text: str) -> tuple[str, int]:
    name, _, pid = text.partition("=")
    if not name or not pid.isdigit():
        raise argparse.ArgumentTypeError(f"expected NAME=PID, got {text!r}")
    return name, int(pid)


def main(argv: list[str] | None = None) -> int:
    from isg_hil.realtime.memory import MemoryWatch
    from isg_hil.realtime.schedstat import RunQueueWatch

    p = argparse.ArgumentParser(prog="python -m isg_hil.realtime.watch")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--wait", type=_named_pid, action="append", default=[])
    p.add_argument("--memory", type=_named_pid, action="append", default=[])
    p.add_argument("--period-s", type=float, default=0.01)
    p.add_argument("--min-wait-ms", type=float, default=1.0)
    args = p.parse_args(argv)
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, lambda *_: done.set())
    waits = {name: RunQueueWatch(pid, args.period_s, args.min_wait_ms).start() for name, pid in args.wait}
    memory = MemoryWatch(dict(args.memory)).start()
    print("watching", flush=True)
    done.wait()
    memory.stop()
    for w in waits.values():
        w.stop()
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps({"waits": {n: w.episodes for n, w in waits.items()}, "memory": memory.samples}))
    os.replace(tmp, args.out)
    return 0


class WatchProcess:
    """`isg-hil run`'s handle on the watcher: start it, stop it, read what it saw."""

    def __init__(self, out: Path, waits: dict[str, int], memory: dict[str, int], period_s: float = 0.01,
                 min_wait_ms: float = 1.0):
        self.out = out
        command = [sys.executable, "-m", "isg_hil.realtime.watch", "--out", str(out), "--period-s", repr(period_s),
                   "--min-wait-ms", repr(min_wait_ms)]
        command += [a for name, pid in waits.items() for a in ("--wait", f"{name}={pid}")]
        command += [a for name, pid in memory.items() for a in ("--memory", f"{name}={pid}")]
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                        start_new_session=True, preexec_fn=child_setup())
        self.process.stdout.readline()            # "watching": its first samples are taken

    def stop(self, timeout_s: float = 10.0) -> dict:
        """End it; what it saw ({} if it could not say)."""
        end(self.process, timeout_s)
        try:
            seen = json.loads(self.out.read_text())
            self.out.unlink()
            return seen
        except (OSError, ValueError):
            return {}


if __name__ == "__main__":
    sys.exit(main())
