"""The compiled closed loop: the whole controller cycle of `sim.run` (driver, HCU,
plant-side ECUs, plant) compiled by numba, for offline runs and sweeps.

The Python classes stay the readable definition and the baseline (`RunOptions(compiled_loop=False)`,
`simulate --python-loop`); the modules here are their compiled twins, function for method, on the
parameter and state records of `layout`. `tests/test_kernel.py` holds the two together: every
driver, regeneration mode and variant gives the same per-cycle log, energies and fuel.

`ISG_HIL_FAST=0`, a missing numba, or a calibration beyond the records' fixed sizes
(`layout.unsupported`) take the Python loop.
"""

from __future__ import annotations

import functools
import hashlib
import os
import time
from pathlib import Path

import numpy as np

from isg_hil.sim import TIMESERIES_COLUMNS

N_COLUMNS = len(TIMESERIES_COLUMNS)
INT_COLUMNS = [TIMESERIES_COLUMNS.index(name) for name in ("driver_state", "gear", "engine_state")]
CHUNK_CYCLES = 2000            # cycles per kernel call: progress and Ctrl-C between calls
ROW_CHUNK_CYCLES = 200_000     # the same for a sweep variant (no progress; Ctrl-C a few times a second)


@functools.cache
def available() -> bool:
    """numba is installed and not switched off (`ISG_HIL_FAST=0`)."""
    if os.environ.get("ISG_HIL_FAST", "1") == "0":
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


# the sources compiled into the loop: numba's disk cache checks only the file of the function it
# caches, so an edit to a callee in another file would otherwise leave a stale loop in the cache
_PACKAGE = Path(__file__).resolve().parents[1]
COMPILED_SOURCES = sorted(Path(__file__).parent.glob("*.py")) + [
    _PACKAGE / "plant" / "powertrain.py", _PACKAGE / "hcu" / "torque_split.py", _PACKAGE / "signals.py",
    _PACKAGE / "driver" / "rule_based.py", _PACKAGE / "driver" / "base.py", _PACKAGE / "metrics.py"]


@functools.cache
def compiled_loop():
    """The `loop` module, its disk cache dropped first if any compiled source changed since it was written."""
    from isg_hil.kernel import car, driver, ecus, hcu, interp, loop
    from isg_hil.plant.powertrain import compiled_kernel

    digest = hashlib.sha256(b"".join(path.read_bytes() for path in COMPILED_SOURCES)).hexdigest()
    cache = getattr(loop.run_cycles, "_cache", None)
    stamp = Path(getattr(cache, "_cache_path", "")) / "kernel-sources.sha256"
    try:
        fresh = stamp.read_text() == digest
    except OSError:
        fresh = False
    if not fresh:
        _drop_disk_cache(car, driver, ecus, hcu, interp, loop, compiled_kernel()[0])
        try:
            stamp.write_text(digest)
        except OSError:
            pass                 # a read-only cache: numba then compiles in memory every time anyway
    _compile(loop)
    return loop


def _drop_disk_cache(*modules_and_dispatchers) -> None:
    dispatchers = [f for m in modules_and_dispatchers for f in (vars(m).values() if hasattr(m, "__file__") else [m])]
    for dispatcher in dispatchers:
        if hasattr(dispatcher, "py_func") and hasattr(dispatcher, "_cache"):
            dispatcher._cache.flush()


def _compile(loop) -> None:
    """Compile (or load from the disk cache) the loop now, on an empty range of cycles, so that no
    run's wall time (its real-time factor) includes it."""
    from isg_hil.kernel.layout import COMMANDS, PARAMS, STATE

    records = np.zeros(1, dtype=PARAMS), np.zeros(1, dtype=STATE), np.zeros(1, dtype=COMMANDS)
    cycle = (np.zeros(1, dtype=t) for t in (np.float64, np.int64, np.bool_, np.bool_))
    no_band = np.zeros(0)
    loop.run_cycles(*records, 0, *cycle, 0, 0, no_band, no_band, np.zeros((0, loop.LOG_COLUMNS)),
                    np.zeros((0, N_COLUMNS)))


def usable(cal, opts) -> bool:
    from isg_hil.kernel.layout import unsupported

    return available() and unsupported(cal, opts) is None


def cycle_arrays(cycle):
    """(target speed, gear, clutch open, gear change) of a `DriveCycle`, as the loop takes them."""
    return (np.ascontiguousarray(cycle.speed_m_s, dtype=np.float64), np.ascontiguousarray(cycle.gear, dtype=np.int64),
            np.ascontiguousarray(cycle.clutch_open, dtype=np.bool_),
            np.ascontiguousarray(cycle.gear_change, dtype=np.bool_))


def check_finite(state, cycle_s: float) -> None:
    """The compiled loop divides without raising (`compiler`): stop at the first non-finite state."""
    values = [float(state[name]) for name in ("omega", "v", "soc", "fuel_kg", "alpha", "beta")]
    if not all(np.isfinite(values)):
        from isg_hil.sim import SimulationError

        t = int(state["cycles_done"]) * cycle_s
        raise SimulationError(f"the compiled loop reached a non-finite state by t = {t:.2f} s (a calibration value "
                              "that divides by zero?); --python-loop names the operation")


def records_of(cal, opts):
    """(parameters, initial state, commands) of one run, each a one-element record array."""
    from isg_hil.kernel.layout import COMMANDS, initial_state, parameters_of

    params = parameters_of(cal, opts).reshape(1)
    return params, initial_state(params[0]).reshape(1), np.zeros(1, dtype=COMMANDS)


def run(cycle, cal, opts, progress=None):
    """`sim.run` on the compiled loop: the same `RunResult`."""
    from isg_hil import sim
    from isg_hil.kernel.layout import ENERGY_FIELDS

    loop = compiled_loop()
    params, states, commands = records_of(cal, opts)
    arrays = cycle_arrays(cycle)
    n = len(cycle.speed_m_s)
    log_every = int(params[0]["log_every"])
    log = np.zeros((n, loop.LOG_COLUMNS))
    rows = np.zeros(((n - 1) // log_every + 1, N_COLUMNS))
    no_band = np.zeros(0)
    started = time.perf_counter()
    for k in range(0, n, CHUNK_CYCLES):
        loop.run_cycles(params, states, commands, 0, *arrays, k, min(k + CHUNK_CYCLES, n), no_band, no_band, log, rows)
        check_finite(states[0], opts.cycle_s)
        if progress is not None:
            progress(min(k + CHUNK_CYCLES, n - 1) / max(n - 1, 1))
    wall = time.perf_counter() - started
    s = states[0]
    columns = rows.T.tolist()
    for j in INT_COLUMNS:
        columns[j] = [int(x) for x in columns[j]]
    timeseries = list(zip(*columns))
    return sim.RunResult(cycle, opts, opts.cycle_s, cycle.speed_m_s.copy(), log[:, 0].copy(), log[:, 1].copy(),
                         log[:, 2].copy(), log[:, 3].copy(), log[:, 4].astype(bool), log[:, 5] * 1000.0,
                         log[:, 6].copy(), timeseries, {key: float(s[f]) for key, f in ENERGY_FIELDS.items()},
                         float(s["fuel_kg"]), float(s["distance_m"]), wall, int(s["stalls"]),
                         sim.VARIANTS[opts.variant].effective_regen(opts.regen))


def summary_row(cycle, cal, opts, band) -> dict:
    """The figures of one sweep variant, without the per-cycle log (`batch.ROW_FIGURES`)."""
    loop = compiled_loop()
    params, states, commands = records_of(cal, opts)
    n = len(cycle.speed_m_s)
    arrays, no_log, no_rows = cycle_arrays(cycle), np.zeros((0, loop.LOG_COLUMNS)), np.zeros((0, N_COLUMNS))
    started = time.perf_counter()
    for k in range(0, n, ROW_CHUNK_CYCLES):
        loop.run_cycles(params, states, commands, 0, *arrays, k, min(k + ROW_CHUNK_CYCLES, n), band[0], band[1],
                        no_log, no_rows)
    wall = time.perf_counter() - started
    s = states[0]
    check_finite(s, opts.cycle_s)
    distance_km = float(s["distance_m"]) / 1000.0
    litres = float(s["fuel_kg"]) / cal.ems.fuel_density_kg_per_L
    return {"distance_km": distance_km, "fuel_l_per_100km": litres / (distance_km / 100.0) if distance_km > 0 else 0.0,
            "soc_end": float(s["soc"]), "regen_kJ": float(s["e_regen"]) / 1e3,
            "speed_rms_kmh": float(np.sqrt(s["error_squares"] / n)), "pedal_switches": int(s["switches"]),
            "outside_tolerance_s": float(s["outside_cycles"]) * opts.cycle_s,
            "realtime_factor": cycle.duration_s / wall if wall > 0 else 0.0}
