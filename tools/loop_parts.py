"""What one controller cycle of the closed loop costs, and what each part adds to it (BENCHMARKS.md).

The whole NEDC at a 10 ms plant step (what sweeps use) is run by copies of `loop.run_cycles`
compiled with one part left out each: driver (`sense` without the driver model), HCU, ECUs
(`actuate`), plant step, logging. A part's cost is what leaving it out saves, measured inside the
whole loop, where the parts share caches, registers and LLVM's optimisations (a part timed alone
in a loop of its own costs far less). The loop without the HCU or the ECUs drives nowhere near the
cycle, so those figures are only indicative. Run: .venv/bin/python tools/loop_parts.py
"""

import math
import time

from numba import njit

from isg_hil import config, loop, sim
from isg_hil.cycles import load_cycle
from isg_hil.driver.base import pedal_lag, perceive
from isg_hil.hcu.strategy import hcu_step
from isg_hil.options import RunOptions
from isg_hil.plant.powertrain import advance

PARTS = ("driver", "hcu", "ecus", "plant", "log")


def variant(without: str):
    driver, hcu, ecus, plant, log_rows = (part != without for part in PARTS)    # constants to numba

    @njit(error_model="numpy")
    def run_cycles(params, states, statuses, hcus, commands, speed, gears, clutch_open, gear_change, log, rows):
        p, s, st, h, c = params[0], states[0], statuses[0], hcus[0], commands[0]
        last = speed.shape[0] - 1
        for k in range(speed.shape[0]):
            v_d, v_ahead, v_behind, v_next = loop.cycle_targets(p, speed, k)
            if driver:
                loop.sense(p, s, st, v_d, v_ahead, v_behind, v_next, gears[k], clutch_open[k], gear_change[k],
                           math.nan, math.nan)
            else:
                perceive(p, s, s.v)
                s.alpha = 0.2 if v_ahead > v_d else 0.0
                pedal_lag(p, s)
                loop.read_status(p, s, st)
            if hcu:
                hcu_step(p, h, st, c)
            if ecus:
                loop.actuate(p, s, st, c)
            loop.add_figures(s, k, v_d, speed[:0], speed[:0])
            if log_rows:
                loop.record(p, s, k, v_d, log, rows)
            if plant and k < last:
                advance(p, s, p.steps)
            s.cycles_done = k + 1

    return run_cycles


def ns_per_cycle(run_cycles, cal, opts, cycle, repeats: int = 7) -> float:
    arrays = sim.cycle_arrays(cycle)
    n = len(cycle.speed_m_s)
    best = math.inf
    for _ in range(repeats):
        r = sim.Records.of(cal, opts)
        log, rows = sim.log_arrays(n, opts)
        started = time.perf_counter()
        run_cycles(r.params, r.state, r.status, r.hcu, r.commands, *arrays, log, rows)
        best = min(best, time.perf_counter() - started)
    return best / n * 1e9


def main() -> None:
    cal = config.load_calibration()
    opts = RunOptions(dt=0.01)
    cycle = load_cycle("nedc", 0.01, 1, None, None)
    whole = ns_per_cycle(variant(""), cal, opts, cycle)
    print(f"whole cycle: {whole:.0f} ns  ({opts.cycle_s / (whole * 1e-9):,.0f} vehicle-s per wall s)")
    for part in PARTS:
        print(f"  {part:7s} adds {whole - ns_per_cycle(variant(part), cal, opts, cycle):5.0f} ns")


if __name__ == "__main__":
    main()
