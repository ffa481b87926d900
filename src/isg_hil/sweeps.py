"""Sweeps: many closed-loop runs of parameter points, one summary row per point.

    rows = isg_hil.sweep({"soc": [0.5, 0.6], "vehicle.mass_kg": [1300, 1500]}, cycle="nedc", t_to=60)

A grid is a mapping of parameter to values (every combination is run) or a list of mappings (one
point each). Parameters are `soc` (initial SoC), `driver`, `regen`, `variant`, `dt` (the plant
step), or any calibration value by its dotted key in `ecus/` (`vehicle.mass_kg`,
`vehicle.drag_coefficient`, `hcu.soc.k_low`, `driver.lookahead.lookahead_time_s` for the paper's
t_ad, ...), checked against its physical range like a calibration file. `executor` is any
`concurrent.futures.Executor`: a `ProcessPoolExecutor` for the cores of one machine, or
`distributed.Client(...).get_executor()` to spread a large sweep over a Dask cluster; points go
to it in chunks, so that a thousand short points do not pay a thousand task round trips.

Each point runs the closed loop (`loop.run_cycles`, the code every other run uses), which adds up
a row's figures as it drives instead of logging every cycle (`sim.summary_row`; the tests hold
them equal to `metrics` on a logged run). A row's `point` column is its index in the grid.
"""

from __future__ import annotations

import csv
import functools
import itertools
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from isg_hil.errors import UserError

if TYPE_CHECKING:
    from isg_hil import config

RUN_KEYS = {"soc", "driver", "regen", "variant", "dt"}
CHUNK = 16                     # points per executor task
ROW_FIGURES = ("distance_km", "fuel_l_per_100km", "soc_end", "regen_kJ", "speed_rms_kmh", "pedal_switches",
               "outside_tolerance_s", "realtime_factor")


class SweepError(ValueError, UserError):
    """A grid or a sweep file that is wrong (one-line message)."""


@dataclass(frozen=True)
class SweepPoint:
    """One point of a grid: its parameters and what every point shares."""

    index: int
    params: dict
    cycle: str
    repeat: int
    t_from: float | None
    t_to: float | None
    calibration: "config.Calibration"    # the sweep's base calibration, loaded once


def points_of(grid) -> list[dict]:
    if isinstance(grid, dict):
        if not grid:
            raise SweepError("the grid is empty")
        keys = list(grid)
        for key, values in grid.items():
            if not isinstance(values, (list, tuple)) or not values:
                raise SweepError(f"grid '{key}': expected a non-empty list of values, got {values!r}")
        return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]
    if isinstance(grid, (list, tuple)) and grid and all(isinstance(v, dict) for v in grid):
        return [dict(v) for v in grid]
    raise SweepError("a grid is a mapping of parameter -> list of values, or a non-empty list of mappings")


def _options(point: SweepPoint):
    from isg_hil.options import RunOptions

    run = {k: v for k, v in point.params.items() if k in RUN_KEYS}
    return RunOptions(driver=run.get("driver", "lookahead"), regen=run.get("regen", "reg3"),
                      variant=run.get("variant", "torquesplit"), soc_initial=run.get("soc"),
                      dt=run.get("dt", RunOptions.dt))


@functools.lru_cache(maxsize=8)
def _cycle_and_band(name: str, cycle_s: float, repeat: int, t_from, t_to):
    """The drive cycle and its tolerance band (km/h), the same for every point of a sweep."""
    from isg_hil import metrics
    from isg_hil.cycles import load_cycle

    cycle = load_cycle(name, cycle_s, repeat, t_from, t_to)
    return cycle, metrics.tolerance_band(cycle.speed_m_s * 3.6, cycle_s, cycle.tolerance_kmh)


def run_point(point: SweepPoint) -> dict:
    """One closed-loop run; its summary row (module level, so that executors can pickle it)."""
    from isg_hil import config, sim

    overrides = {k: v for k, v in point.params.items() if k not in RUN_KEYS}
    cal = config.with_overrides(point.calibration, overrides, f"sweep point {point.index}")
    opts = _options(point)
    cycle, band = _cycle_and_band(point.cycle, opts.cycle_s, point.repeat, point.t_from, point.t_to)
    return {"point": point.index, **point.params, **sim.summary_row(cycle, cal, opts, band)}


def run_points(points: list[SweepPoint]) -> list[dict]:
    """A chunk of points, one after another (one executor task)."""
    return [run_point(p) for p in points]


def sweep(grid, cycle: str = "nedc", repeat: int = 1, t_from: float | None = None, t_to: float | None = None,
          executor: Executor | None = None, ecus: Path | str | None = None) -> list[dict]:
    """Run every point of `grid`; one summary row per point, in grid order."""
    from isg_hil import config
    from isg_hil.cycles import CycleError, load_cycle
    from isg_hil.options import SimulationError, check_options

    params = points_of(grid)
    base = config.load_calibration(ecus)
    try:
        load_cycle(cycle, 0.01, repeat, t_from, t_to)
    except CycleError as exc:
        raise SweepError(str(exc)) from None
    for i, p in enumerate(params):          # every point is checked before any runs
        config.with_overrides(base, {k: v for k, v in p.items() if k not in RUN_KEYS}, f"sweep point {i}")
        if "soc" in p and not base.bms.soc_hard_min < p["soc"] < base.bms.soc_hard_max:
            raise SweepError(f"sweep point {i}: soc {p['soc']!r} outside the battery's hard limits")
        try:
            check_options(_options(SweepPoint(i, p, cycle, repeat, t_from, t_to, None)))
        except SimulationError as exc:
            raise SweepError(f"sweep point {i}: {exc}") from None
    points = [SweepPoint(i, p, cycle, repeat, t_from, t_to, base) for i, p in enumerate(params)]
    if executor is None:
        return run_points(points)
    chunks = [points[i:i + CHUNK] for i in range(0, len(points), CHUNK)]
    return [row for rows in executor.map(run_points, chunks) for row in rows]


def write_table(rows: list[dict], path: Path) -> Path:
    """CSV (or Parquet for a .parquet path, if pyarrow is installed)."""
    path = Path(path)
    columns = list(dict.fromkeys(k for row in rows for k in row))
    if path.suffix == ".parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise SweepError(f"{path}: Parquet needs pyarrow (pip install pyarrow); write .csv instead") from None
        pq.write_table(pa.Table.from_pylist(rows), path)
        return path
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        writer.writerows(rows)
    return path


def load_sweep_file(path: Path) -> dict:
    """A sweep file: `cycle`, `repeat`, `from_s`, `to_s` and a [grid] table (or [[points]])."""
    from isg_hil.config import read_toml

    data = read_toml(Path(path), SweepError, "no such sweep file")
    unknown = set(data) - {"cycle", "repeat", "from_s", "to_s", "grid", "points"}
    if unknown:
        raise SweepError(f"{path}: unknown key '{sorted(unknown)[0]}' (known: cycle, repeat, from_s, to_s, grid, points)")
    if ("grid" in data) == ("points" in data):
        raise SweepError(f"{path}: give either a [grid] table or [[points]]")
    return {"grid": data.get("grid", data.get("points")), "cycle": data.get("cycle", "nedc"),
            "repeat": data.get("repeat", 1), "t_from": data.get("from_s"), "t_to": data.get("to_s")}
