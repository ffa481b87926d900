"""Children that do not outlive their parent: the HCU and the embedded bus started by a bench.

They run in sessions of their own (a Ctrl-C meant for the plant must not kill them mid-frame), so
a parent that dies without cleaning up (SIGKILL, a closed terminal) would leave them running. On
Linux the kernel sends them SIGTERM when the parent dies (prctl PR_SET_PDEATHSIG); elsewhere this
does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import signal
import subprocess
import sys

PR_SET_PDEATHSIG = 1


def _terminate_with_parent() -> None:
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def child_setup():
    """A `preexec_fn` for subprocess.Popen (None where prctl does not exist)."""
    return _terminate_with_parent if sys.platform.startswith("linux") else None


def end(process: subprocess.Popen, grace_s: float = 5.0) -> int:
    """SIGTERM, then SIGKILL after `grace_s`; the exit status."""
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(grace_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode
