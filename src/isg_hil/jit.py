"""How the model core is compiled: numba's `njit`, cached on disk, with numpy's float error model.

Every model function of the core (`plant/`, `nodes/`, `hcu/`, `driver/`, `maps`, `loop`) is
decorated with `compiled`. With numba installed it is `numba.njit`; with numba's own switch
`NUMBA_DISABLE_JIT=1` the very same functions run as plain Python (the benchmark baseline and
the check that compilation changes nothing); without numba they run as plain Python and the
process says so on stderr once. `LOOP` names what is in effect ("compiled" or "python"), and
every summary.json carries it.

The disk cache: numba checks only the file of the function it caches, so a callee edited in
another file would leave stale machine code in the cache. Here the cache directory (numba's public
`NUMBA_CACHE_DIR`) is keyed by a digest of every source file of this package, so any edit gets a
fresh directory and a fresh compile.

Error model: under Python's model every float division checks its divisor (a third of the loop's
time). Every divisor here is a calibrated quantity with a positive range or is guarded by the
code, so numpy's model (inf or nan instead of an exception) is taken, and `sim` checks after each
chunk of cycles that the state is still finite.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def source_digest() -> str:
    """sha256 over the path and text of every Python file of the package."""
    digest = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        digest.update(str(path.relative_to(PACKAGE)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def cache_dir(digest: str) -> Path:
    """Where numba caches the core compiled from sources with this digest."""
    root = os.environ.get("ISG_HIL_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return Path(root) / "isg-hil" / "numba" / digest[:20]


def _prune(directory: Path, days: float = 2.0) -> None:
    """Drop the caches of other sources not touched for `days` (each edit leaves one behind)."""
    import shutil
    import time

    try:
        for sibling in directory.parent.iterdir():
            if sibling != directory and time.time() - sibling.stat().st_mtime > days * 86400:
                shutil.rmtree(sibling, ignore_errors=True)
    except OSError:
        pass


def _identity(function):
    return function


def _import_numba_without_blas():
    """numba, with its array maths loaded while scipy.linalg cannot be imported.

    numba's array maths (`numba.np.arraymath`, loaded at the first compiled call) checks at import
    whether a BLAS is there by importing scipy.linalg: about 0.4 s of CPU at every start of a plant or
    HCU process. The check only picks BLAS or a plain loop for the inner products of compiled
    `np.correlate` and `np.convolve`, which the core does not use; `np.dot` and `np.linalg` still
    compile and load scipy.linalg when they do. scipy.linalg is importable again afterwards."""
    hide = "scipy.linalg" not in sys.modules
    if hide:
        sys.modules["scipy.linalg"] = None               # `import scipy.linalg` then raises ImportError
    try:
        import numba
        import numba.np.arraymath  # noqa: F401
    finally:
        if hide and sys.modules.get("scipy.linalg", False) is None:
            del sys.modules["scipy.linalg"]
    return numba


def _setup():
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return _identity, "python"
    directory = cache_dir(source_digest())
    _prune(directory)
    os.environ["NUMBA_CACHE_DIR"] = str(directory)       # read by numba when it is first imported
    try:
        numba = _import_numba_without_blas()
    except ImportError:
        print("isg-hil: numba is not installed: the model runs as plain Python (about 100x slower)",
              file=sys.stderr, flush=True)
        return _identity, "python"
    numba.config.CACHE_DIR = str(directory)              # in case numba was imported before us
    return numba.njit(cache=True, nogil=True, error_model="numpy"), "compiled"


compiled, LOOP = _setup()

ENABLED = LOOP == "compiled"
