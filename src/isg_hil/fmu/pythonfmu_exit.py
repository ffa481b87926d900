"""A PythonFMU 0.7.0 defect at process exit, and how an FMU of ours avoids it in a Python host.

Each PythonFMU binary keeps its interpreter state in a global `std::shared_ptr` and releases it
twice when the process exits: the static destructor frees the state, then the library's fini
function `finalizePythonInterpreter` resets the same pointer, which it never cleared, and
decrements the reference count inside the freed block (valgrind: "Invalid read ... inside a block
of size 128 free'd" in `finalizePythonInterpreter`, from `_dl_fini`). The write into freed
memory makes glibc abort ("corrupted double-linked list", exit 134) after the host has written
its results, in most `fmpy simulate` runs of our FMU (the library cannot be unloaded: C++ unique
symbols mark it NODELETE, so both run at exit).

In a Python host (FMPy, or our own `--plant-fmu` loader) the state was never the library's to
create: the host's interpreter was already running. Calling `finalizePythonInterpreter` once from
Python's atexit, while that interpreter still runs, drops the global reference cleanly (instances
still alive hold their own); both exit-time paths then find it empty. Our FMU registers that call
itself (for FMPy); the `--plant-fmu` loader registers it for any FMU it loads, since a PythonFMU
plant that is not ours has the same defect and does not. A C host (fmusim, Simulink)
has PythonFMU start the interpreter, whose own shutdown runs Python's atexit from inside that
release: there nothing is registered.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import sys
from pathlib import Path

_registered: set[str] = set()


def python_host() -> bool:
    """Whether this interpreter was started as a program (a Python host), not embedded by PythonFMU."""
    return bool(getattr(sys, "orig_argv", None))


def release_state_at_exit(resources: Path | None) -> None:
    """For the FMU whose resources are `resources`: release its binary's global state at Python's exit."""
    if resources is None or not python_host() or not sys.platform.startswith("linux"):
        return
    for binary in sorted((Path(resources).resolve().parent / "binaries" / "linux64").glob("*.so")):
        if str(binary) in _registered:
            continue
        try:
            library = ctypes.CDLL(str(binary), mode=os.RTLD_NOLOAD | os.RTLD_LAZY)    # the copy the host loaded
            release = library.finalizePythonInterpreter
        except (OSError, AttributeError):   # not loaded from there, or a PythonFMU without the defect's symbol
            continue
        release.restype, release.argtypes = None, []
        atexit.register(release)
        _registered.add(str(binary))
