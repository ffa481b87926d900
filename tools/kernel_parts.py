"""What one controller cycle of the compiled loop costs, part by part (BENCHMARKS.md, "Batch").

Each part runs in its own compiled loop, 118,000 times, on inputs of a whole-NEDC run (the engine
speed and the target speed as they vary over a drive cycle), so that the branch predictors see
what they see in a sweep. Run: .venv/bin/python tools/kernel_parts.py
"""

import time

import numpy as np
from numba import njit

from isg_hil import config, kernel, sim
from isg_hil.cycles import load_cycle
from isg_hil.kernel import car, ecus, hcu, interp, loop
from isg_hil.kernel import driver as drivers


@njit(error_model="numpy")
def lookahead_driver(params, states, speed, gears, clutch_open, gear_change, omegas):
    p, s = params[0], states[0]
    last = speed.shape[0] - 1
    for k in range(omegas.shape[0]):
        v = drivers.perceive(p, s, speed[k] * 0.99)
        drivers.lookahead_step(p, s, k, v, speed, gears[k], clutch_open[k], gear_change[k], last)
        drivers.pedal_lag(p, s)


@njit(error_model="numpy")
def hcu_strategy(params, states, commands, speed, gears, clutch_open, gear_change, omegas):
    p, s, c = params[0], states[0], commands[0]
    s.engine_state, s.clutch_state, s.alpha = 2, 2, 0.3
    for k in range(omegas.shape[0]):
        s.omega, s.v, s.gear = omegas[k], speed[k], gears[k]
        hcu.hcu_step(p, s, c, gears[k], clutch_open[k], 50.0, 50.0, car.engine_max_torque(p, omegas[k]))


@njit(error_model="numpy")
def plant_step(params, states, omegas):
    p, s = params[0], states[0]
    for k in range(omegas.shape[0]):
        s.omega, s.v = omegas[k], omegas[k] / 30.0
        loop.advance(p, s, 50.0, 1e-7, 5.0, False, 300.0, 3, 0.0)


@njit(error_model="numpy")
def ems_and_tcu(params, states, commands, omegas):
    p, s, c = params[0], states[0], commands[0]
    c.engine_mode, c.engine_torque_request, c.gear_request, c.clutch_request = 1, 40.0, 3, 1
    for k in range(omegas.shape[0]):
        ecus.ems_step(p, s, c, omegas[k], car.engine_max_torque(p, omegas[k]))
        ecus.tcu_step(p, s, c, omegas[k], 0.0, True)


@njit(error_model="numpy")
def one_interpolation(params, omegas):
    p, total = params[0], 0.0
    for k in range(omegas.shape[0]):
        total += car.eline(p, omegas[k])
    return total


@njit(error_model="numpy")
def pedal_map_inverse(params, omegas):
    p, total = params[0], 0.0
    for k in range(omegas.shape[0]):
        total += interp.pedal_map_inverse(p, 0.3, omegas[k])
    return total


def main() -> None:
    cal = config.load_calibration()
    cycle = load_cycle("nedc", 0.01, 1, None, None)
    run = sim.run(cycle, cal, sim.RunOptions())
    omegas = np.ascontiguousarray(np.repeat(np.array(run.timeseries)[:, 7] * np.pi / 30.0, 5)[:len(cycle.speed_m_s)])
    arrays = kernel.cycle_arrays(cycle)
    records = kernel.records_of(cal, sim.RunOptions(dt=0.01))
    parts = [("look-ahead driver", lookahead_driver, (records[0], records[1], *arrays, omegas)),
             ("HCU strategy", hcu_strategy, (*records, *arrays, omegas)),
             ("plant step (10 ms)", plant_step, (records[0], records[1], omegas)),
             ("EMS and TCU", ems_and_tcu, (*records, omegas)),
             ("one interpolation (E-line, 60 points)", one_interpolation, (records[0], omegas)),
             ("inverse pedal map", pedal_map_inverse, (records[0], omegas))]
    for name, part, args in parts:
        part(*args)
        best = min(_timed(part, args) for _ in range(5))
        print(f"{name:40s} {best / len(omegas) * 1e9:6.1f} ns per cycle")
    band = kernel_band(cycle)
    best = max(kernel.summary_row(cycle, cal, sim.RunOptions(dt=0.01), band)["realtime_factor"] for _ in range(5))
    print(f"{'the whole loop (10 ms plant step)':40s} {0.01 / best * 1e9:6.1f} ns per cycle")


def kernel_band(cycle):
    from isg_hil import metrics

    return metrics.tolerance_band(cycle.speed_m_s * 3.6, cycle.dt)


def _timed(part, args) -> float:
    started = time.perf_counter()
    part(*args)
    return time.perf_counter() - started


if __name__ == "__main__":
    main()
