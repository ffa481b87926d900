"""The closed loop, written once: one controller cycle (10 ms by default) of driver, plant-side
ECUs, HCU and plant, over the records of `records`.

    sense     the driver reads the cycle and the (perceived) vehicle speed and moves the pedals;
              the ECUs and sensors report the status the HCU sees (`read_status`: the fields of
              `VehicleStatus`, what the status frames carry)
    hcu_step  the HCU answers with commands (`hcu/strategy.py`)
    actuate   the EMS, MCU, BMS, TCU and brakes turn the commands into actuator inputs
    advance   the plant integrates its steps (1 ms by default) with them held (`plant/powertrain.py`)

`run_cycles` is the offline loop and each sweep variant: all four in one compiled call over a range
of cycles. On the bus the plant process calls `plant_side_cycle` (sense and actuate, with the
commands the HCU sent) once per controller cycle and `plant_steps` once per cycle for its plant steps, and the
HCU process calls `hcu_step` itself (`hcu.strategy.Hcu`). Besides the per-cycle log and the 20 Hz
rows (filled when the arrays are not empty), each cycle adds to the figures a sweep needs without
the log: the squared speed error, the cycles outside the regulation's tolerance band and the pedal
switches (as `metrics` counts them).
"""

from __future__ import annotations

import math

from isg_hil.driver.base import derive_driver, pedal_lag, pedal_state_index, perceive
from isg_hil.driver.conventional import pi_step
from isg_hil.driver.learning import learn_hcu
from isg_hil.driver.rule_based import lookahead_step, lookahead_target
from isg_hil.hcu.regen import derive_regen
from isg_hil.hcu.strategy import hcu_step
from isg_hil.jit import compiled
from isg_hil.metrics import PEDAL_PRESSED
from isg_hil.nodes.bms import bms_step, power_limits
from isg_hil.nodes.brakes import brake_force
from isg_hil.nodes.ems import ems_step, running
from isg_hil.nodes.mcu import mcu_limits, mcu_step
from isg_hil.nodes.tcu import derive_tcu, tcu_step
from isg_hil.options import DriverModel
from isg_hil.plant.battery import derive_battery
from isg_hil.plant.engine import derive_eline, friction, max_torque
from isg_hil.plant.powertrain import advance
from isg_hil.plant.vehicle import derive_vehicle
from isg_hil.signals import IsgMode
from isg_hil.units import RPM

LOG_COLUMNS = 7             # v, alpha, beta, soc, engine on, fuel kg, distance m
ROW_COLUMNS = 17            # sim.TIMESERIES_COLUMNS


@compiled
def derive(params):
    """The values each model derives once from the calibration and the options (`records.DERIVED_FIELDS`)."""
    p = params[0]
    derive_vehicle(p)
    derive_battery(p)
    derive_eline(p)
    derive_driver(p)
    derive_tcu(p)
    derive_regen(p)


@compiled
def read_status(p, s, st):
    """What the sensors and the ECUs report this cycle (the status frames' fields)."""
    omega = s.omega
    st.accel_pedal, st.brake_pedal = s.alpha, s.beta
    st.brake_switch = s.beta > p.hcu_pedal_brake_switch_above
    st.vehicle_speed = s.v
    st.gear_select, st.clutch_open_request = s.gear_select, s.clutch_open
    st.engine_speed = omega
    st.engine_torque = s.brake_torque
    st.engine_torque_max = max_torque(p, omega)
    st.engine_torque_min = -friction(p, omega)
    st.engine_state = s.engine_state
    st.fuel_rate = s.fuel_rate * 1000.0
    power_limits(p, s)
    mcu_limits(p, s, omega)
    st.isg_speed, st.isg_torque = omega, s.isg_torque
    st.isg_motor_limit, st.isg_generator_limit = s.motor_limit, s.generator_limit
    st.gear_actual, st.clutch_state = s.gear, s.clutch_state
    st.clutch_slip = s.slip
    st.soc = s.soc
    st.battery_voltage, st.battery_current = s.bms_voltage, s.bms_current
    st.charge_power_limit, st.discharge_power_limit = s.charge_limit, s.discharge_limit
    st.contactor_closed = s.contactor_closed


@compiled
def cycle_targets(p, speed, k):
    """The cycle's target speed as the driver sees it at cycle k: v_d(t), the look-ahead point
    (v_d(t + t_ad) for the one-step driver, `lookahead_target`), v_d(t - t_ad), v_d(t + one cycle),
    held at the cycle's ends."""
    last = speed.shape[0] - 1
    return speed[k], lookahead_target(p, speed, k), speed[max(k - p.n_ad, 0)], speed[min(k + 1, last)]


@compiled
def sense(p, s, st, v_d, v_ahead, v_behind, v_next, gear_select, declutched, gear_change, script_alpha, script_beta):
    """The driver's cycle (perception, driver model, scripted pedals unless NaN, pedal lag), then
    the status. Scalars only: an array passed per cycle costs its reference counting."""
    s.gear_select, s.clutch_open = gear_select, declutched
    v_seen = perceive(p, s, s.v)
    if p.driver == DriverModel.LOOKAHEAD:
        lookahead_step(p, s, v_seen, v_d, v_ahead, v_behind, v_next, gear_select, declutched, gear_change)
    else:
        pi_step(p, s, v_seen, v_d, gear_change)
    if not math.isnan(script_alpha):
        s.alpha, s.beta = script_alpha, script_beta
        s.driver_state = pedal_state_index(p, s.alpha, s.beta)
    pedal_lag(p, s)
    read_status(p, s, st)


@compiled
def actuate(p, s, st, c):
    """The plant-side ECUs apply the commands `c`: this cycle's actuators `s.act_*`."""
    omega = s.omega
    ems_step(p, s, c, omega, st.engine_torque_max)
    mcu_step(p, s, c)
    bms_step(p, s, c.contactor_request, omega)
    tcu_step(p, s, c, omega)
    regen = c.isg_mode == IsgMode.REGEN
    s.act_combustion_torque, s.act_fuel_per_joule = s.combustion_torque, s.fuel_per_joule
    s.act_isg_torque, s.act_isg_regen = s.isg_torque, regen
    s.act_gear, s.act_clutch_torque = s.gear, s.clutch_demand
    s.act_brake_force = brake_force(p, s.beta, s.isg_torque if regen else 0.0, p.speed_ratio[s.gear])


@compiled
def add_figures(s, k, v_target, band_low, band_high):
    """This cycle's share of the speed RMS, the time outside tolerance and the pedal switches."""
    v_kmh = s.v * 3.6
    error = v_kmh - v_target * 3.6
    s.error_squares += error * error
    if band_low.shape[0] > 0 and (v_kmh < band_low[k] or v_kmh > band_high[k]):
        s.outside_cycles += 1.0
    pedal = 2 if s.beta > PEDAL_PRESSED else (0 if s.alpha > PEDAL_PRESSED else 1)     # metrics.pedal_states
    if s.pedal_class >= 0 and pedal != s.pedal_class:
        s.switches += 1
    s.pedal_class = pedal


@compiled
def record(p, s, k, v_target, log, rows):
    """The per-cycle log and, every `log_every` cycles, a timeseries row (`sim.TIMESERIES_COLUMNS`)."""
    log[k, 0], log[k, 1], log[k, 2], log[k, 3] = s.v, s.alpha, s.beta, s.soc
    log[k, 4], log[k, 5], log[k, 6] = 1.0 if running(s) else 0.0, s.fuel_kg, s.distance_m
    if k % p.log_every == 0:
        r = rows[k // p.log_every]
        rpm = s.omega / RPM
        r[0], r[1], r[2], r[3], r[4] = k * p.cycle_s, v_target * 3.6, s.v * 3.6, s.alpha, s.beta
        r[5], r[6], r[7], r[8], r[9] = s.driver_state, s.act_gear, rpm, s.brake_torque, rpm
        r[10], r[11], r[12], r[13] = s.act_isg_torque, s.clutch_torque, s.slip, s.act_brake_force
        r[14], r[15], r[16] = s.soc, s.fuel_rate * 1000.0, s.engine_state


@compiled
def controller_cycle(p, s, st, h, c, k, speed, gears, clutch_open, gear_change, script, band_low, band_high,
                     log, rows):
    """Controller cycle k of the closed loop without its plant steps: driver and status, HCU, the
    plant-side ECUs' actuators, the run's figures and the log."""
    v_d, v_ahead, v_behind, v_next = cycle_targets(p, speed, k)
    scripted = script.shape[0] > 0
    sense(p, s, st, v_d, v_ahead, v_behind, v_next, gears[k], clutch_open[k], gear_change[k],
          script[k, 0] if scripted else math.nan, script[k, 1] if scripted else math.nan)
    hcu_step(p, h, st, c)
    actuate(p, s, st, c)
    learn_hcu(p, s, st, c)
    add_figures(s, k, speed[k], band_low, band_high)
    if log.shape[0] > 0:
        record(p, s, k, speed[k], log, rows)


@compiled
def run_cycles(params, states, statuses, hcus, commands, speed, gears, clutch_open, gear_change, script,
               k_from, k_to, band_low, band_high, log, rows):
    """Controller cycles k_from .. k_to - 1 of the closed loop (one-element record arrays)."""
    p, s, st, h, c = params[0], states[0], statuses[0], hcus[0], commands[0]
    last = speed.shape[0] - 1
    for k in range(k_from, k_to):
        controller_cycle(p, s, st, h, c, k, speed, gears, clutch_open, gear_change, script, band_low, band_high,
                         log, rows)
        if k < last:
            advance(p, s, p.steps)
        s.cycles_done = k + 1


@compiled
def cycle_without_plant(params, states, statuses, hcus, commands, speed, gears, clutch_open, gear_change, script,
                        k, band_low, band_high, log, rows):
    """Controller cycle k for a plant outside the compiled loop (an FMU): the caller steps the plant."""
    p, s = params[0], states[0]
    controller_cycle(p, s, statuses[0], hcus[0], commands[0], k, speed, gears, clutch_open, gear_change, script,
                     band_low, band_high, log, rows)
    s.cycles_done = k + 1


@compiled
def plant_side_cycle(params, states, statuses, commands, k, speed, gears, clutch_open, gear_change, script,
                     band_low, band_high, log, rows):
    """One controller cycle of the plant side with the HCU's commands from the bus (no plant step)."""
    p, s, st, c = params[0], states[0], statuses[0], commands[0]
    v_d, v_ahead, v_behind, v_next = cycle_targets(p, speed, k)
    scripted = script.shape[0] > 0
    sense(p, s, st, v_d, v_ahead, v_behind, v_next, gears[k], clutch_open[k], gear_change[k],
          script[k, 0] if scripted else math.nan, script[k, 1] if scripted else math.nan)
    actuate(p, s, st, c)
    learn_hcu(p, s, st, c)
    add_figures(s, k, speed[k], band_low, band_high)
    if log.shape[0] > 0:
        record(p, s, k, speed[k], log, rows)
    s.cycles_done = k + 1


@compiled
def plant_steps(params, states, steps):
    """`steps` plant steps with this cycle's actuators held, one `advance` each: the bus plant's
    energy, fuel and distance integrals are summed step by step, as they always were on the bus
    (the offline loop's one `advance` per cycle rounds them differently in the last bits)."""
    p, s = params[0], states[0]
    for _ in range(steps):
        advance(p, s, 1)


@compiled
def report_status(params, states, statuses):
    """The status of the plant as it stands, without a driver cycle (before the run starts)."""
    read_status(params[0], states[0], statuses[0])


@compiled
def hcu_cycle(params, hcus, statuses, commands):
    """One HCU cycle on one-element record arrays (what the HCU process calls)."""
    hcu_step(params[0], hcus[0], statuses[0], commands[0])
