"""How the loop is compiled: numba's `njit`, cached on disk, with numpy's float error model.

Under Python's error model every float division checks its divisor and raises ZeroDivisionError;
those checks cost a third of the loop's time. Every divisor here is a calibrated quantity with a
positive range or is guarded by the code (as in the Python twins), so the numpy model (inf or nan
instead of an exception) is taken, and `kernel.run` checks after each chunk of cycles that the
state is still finite, so that a non-finite result cannot pass silently.
"""

from __future__ import annotations

from numba import njit

compiled = njit(cache=True, nogil=True, error_model="numpy")   # nogil: a thread pool sweeps on every core
