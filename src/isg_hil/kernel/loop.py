"""The compiled closed loop: `sim.run`'s controller cycle (driver, HCU, plant-side ECUs, plant)
over a range of cycles, on the records of `layout`. The plant steps are `plant.powertrain.integrate`
itself, compiled; everything else calls the compiled twins of the Python models, in the order
`sim.run`, `sim.read_status` and `sim.apply_commands` call the originals.

Besides the per-cycle log and the 20 Hz rows of `sim.Recorder` (filled when the arrays are not
empty), each cycle adds to the figures a sweep needs without the log: the squared speed error,
the cycles outside the regulation's tolerance band and the pedal switches (as `metrics` counts them).
"""

from __future__ import annotations

from isg_hil.kernel.car import engine_max_torque
from isg_hil.kernel.compiler import compiled
from isg_hil.kernel.driver import lookahead_step, pedal_lag, perceive, pi_step
from isg_hil.kernel.ecus import brake_force, ems_step, mcu_limits, mcu_step, power_limits, tcu_step
from isg_hil.kernel.hcu import hcu_step
from isg_hil.metrics import PEDAL_THRESHOLD
from isg_hil.plant.powertrain import compiled_kernel
from isg_hil.signals import EngineState, IsgMode

LOOKAHEAD = 1
RPM_PER_RAD_S = 30.0 / 3.141592653589793
LOG_COLUMNS = 7             # v, alpha, beta, soc, engine on, fuel kg, distance m (sim.Recorder)

integrate_compiled, _ = compiled_kernel()      # plant.powertrain.integrate, compiled (only used when numba is)


@compiled
def advance(p, s, T_comb, fuel_k, T_isg, regen, T_c, gear, F_brk):
    """`Plant.advance`: the controller cycle's plant steps with the actuators held."""
    w, v = s.omega, s.v
    if w == 0.0 and v == 0.0 and T_comb == 0.0 and T_isg <= 0.0 and T_isg >= 0.0:
        s.clutch_torque, s.slip, s.stuck = 0.0, 0.0, False
        return
    r_v = p.speed_ratio[gear]
    J_e, m_v = p.J_e, p.mass_v
    (w, v, soc, T_clt, slip, stuck, e_air, e_roll, e_fric, e_brk, e_clt, e_mot, e_gen, fuel,
     dist) = integrate_compiled(p.steps, p.dt, w, v, s.soc, J_e, m_v, p.c0, p.c1, p.c2, p.air_k, p.roll_force, r_v,
                                T_comb, T_isg, T_c, F_brk, fuel_k, p.eta_charge, p.eta_discharge, p.capacity_J,
                                r_v > 0.0 and T_c > 0.0, p.static_friction * T_c, p.stick_band,
                                m_v + r_v * r_v * J_e)
    s.omega, s.v, s.soc = w, v, soc
    s.clutch_torque, s.slip, s.stuck = T_clt, slip, stuck
    s.e_air += e_air
    s.e_roll += e_roll
    s.e_engine_loss += e_fric
    s.e_mech_brake += e_brk
    s.e_clutch_slip += e_clt
    s.e_isg_motoring += e_mot
    s.e_isg_generating += e_gen
    if regen:
        s.e_regen += e_gen
    s.fuel_kg += fuel
    s.distance_m += dist


@compiled
def add_figures(s, k, v_target, band_low, band_high):
    """This cycle's share of the speed RMS, the time outside tolerance and the pedal switches."""
    v_kmh = s.v * 3.6
    error = v_kmh - v_target * 3.6
    s.error_squares += error * error
    if band_low.shape[0] > 0 and (v_kmh < band_low[k] or v_kmh > band_high[k]):
        s.outside_cycles += 1.0
    pedal = 2 if s.beta > PEDAL_THRESHOLD else (0 if s.alpha > PEDAL_THRESHOLD else 1)     # metrics.pedal_states
    if s.pedal_class >= 0 and pedal != s.pedal_class:
        s.switches += 1
    s.pedal_class = pedal


@compiled
def record(p, s, k, v_target, log, rows):
    """`sim.Recorder.record` into the log arrays."""
    running = s.engine_state == EngineState.RUNNING or s.engine_state == EngineState.FUEL_CUT
    log[k, 0], log[k, 1], log[k, 2], log[k, 3] = s.v, s.alpha, s.beta, s.soc
    log[k, 4], log[k, 5], log[k, 6] = 1.0 if running else 0.0, s.fuel_kg, s.distance_m
    if k % p.log_every == 0:
        r = rows[k // p.log_every]
        rpm = s.omega * RPM_PER_RAD_S
        r[0], r[1], r[2], r[3], r[4] = k * p.cycle_s, v_target * 3.6, s.v * 3.6, s.alpha, s.beta
        r[5], r[6], r[7], r[8], r[9] = s.driver_state, s.act_gear, rpm, s.brake_torque, rpm
        r[10], r[11], r[12], r[13] = s.act_isg_torque, s.clutch_torque, s.slip, s.act_brake_force
        r[14], r[15], r[16] = s.soc, s.fuel_rate * 1000.0, s.engine_state


@compiled
def run_cycles(params, states, commands, i, speed, gears, clutch_open, gear_change, k_from, k_to,
               band_low, band_high, log, rows):
    """Controller cycles k_from .. k_to - 1 of run i (records params[i], states[i], commands[i])."""
    p, s, c = params[i], states[i], commands[i]
    last = speed.shape[0] - 1
    logging = log.shape[0] > 0
    for k in range(k_from, k_to):
        gear_select, declutched = gears[k], clutch_open[k]
        v_seen = perceive(p, s, s.v)
        if p.driver == LOOKAHEAD:
            lookahead_step(p, s, k, v_seen, speed, gear_select, declutched, gear_change[k], last)
        else:
            pi_step(p, s, k, v_seen, speed, gear_change[k])
        pedal_lag(p, s)
        # the status the ECUs report (sim.read_status), then the HCU's commands
        omega = s.omega
        engine_max = engine_max_torque(p, omega)
        charge, discharge = power_limits(p, s.soc)
        motor, generator = mcu_limits(p, s, omega, charge, discharge)
        hcu_step(p, s, c, gear_select, declutched, motor, generator, engine_max)
        # the ECUs turn the commands into actuator inputs (sim.apply_commands)
        T_comb, fuel_k = ems_step(p, s, c, omega, engine_max)
        T_isg = mcu_step(p, s, c, motor, generator)
        regen = c.isg_mode == IsgMode.REGEN
        s.contactor_closed = c.contactor_request
        gear, T_c = tcu_step(p, s, c, omega, s.slip, s.stuck)
        F_brk = brake_force(p, s.beta, T_isg if regen else 0.0, p.speed_ratio[gear])
        s.act_gear, s.act_isg_torque, s.act_brake_force = gear, T_isg, F_brk
        add_figures(s, k, speed[k], band_low, band_high)
        if logging:
            record(p, s, k, speed[k], log, rows)
        if k < last:
            advance(p, s, T_comb, fuel_k, T_isg, regen, T_c, gear, F_brk)
        s.cycles_done = k + 1
