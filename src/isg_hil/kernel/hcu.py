"""Compiled twin of the HCU strategy (`hcu/strategy.py`, section 2.4): pedal interpretation,
torque split (eq. 9-12; eq. 9 and 10 are `torque_split.split` itself, compiled), regenerative
braking (section 3), stop-start, gear and clutch requests.
It reads the status the ECUs report (arguments and the ECU fields of the state record) and writes
the commands record (`layout.COMMANDS`), as `HcuStrategy.step` turns a `VehicleStatus` into
`HcuCommands`."""

from __future__ import annotations

import math

from isg_hil.hcu import torque_split
from isg_hil.kernel.car import eline
from isg_hil.kernel.compiler import compiled
from isg_hil.kernel.interp import curve, pedal_map
from isg_hil.signals import ClutchRequest, ClutchState, EngineMode, EngineState, IsgMode

REG_OFF, REG3 = 0, 3

split = compiled(torque_split.split)       # eq. 9 and 10: already a function of scalars, shared as it is


@compiled
def soc_factor(p, soc, engine_max, eline_torque):
    """Upsilon(SoC) of eq. 11."""
    if soc < p.soc_low:
        ratio = engine_max / eline_torque
        return ratio + (1.0 - ratio) * math.exp(p.k_low * (soc - p.soc_low))
    if soc > p.soc_high:
        return math.exp(p.k_high * (p.soc_high - soc))
    return 1.0


@compiled
def isg_capability(p, soc, isg_max):
    """T^_isg_max of eq. 12."""
    if soc >= p.hard_high:
        return isg_max
    if soc >= p.hard_low:
        return isg_max * (soc - p.hard_low) / (p.hard_high - p.hard_low)
    return 0.0


@compiled
def regen_torque(p, omega, speed_ratio, brake_switch, beta, generator_limit, soc):
    """`RegenStrategy.torque` with the gas pedal released: REG1/2 from the brake travel, REG3 from
    the engine speed (figure 6); <= 0."""
    if p.regen == REG_OFF:
        return 0.0
    if p.regen == REG3:
        if brake_switch:
            wanted = curve(p.phase2_n, p.phase2_x, p.phase2_y, omega)
        else:
            wanted = curve(p.phase1_n, p.phase1_x, p.phase1_y, omega)
    elif beta > 0.0 and speed_ratio > 0.0:
        wanted = p.pedal_gain * beta * p.brake_force_max / speed_ratio
    else:
        wanted = 0.0
    limited = min(wanted, generator_limit)
    if p.regen >= 2:                                   # REG2, REG3: the DoD window
        limited *= min(1.0, max(0.0, (p.dod_top - soc) / p.dod_taper))
    return -limited


@compiled
def engine_wanted(p, s, gear_select, clutch_open, released):
    """Stop-start (`HcuStrategy._engine_wanted`)."""
    if not p.stop_start:
        return True
    running = s.engine_state == EngineState.RUNNING or s.engine_state == EngineState.FUEL_CUT
    s.run_time = s.run_time + p.cycle_s if running else 0.0
    may_stop = (s.v < p.stop_speed and gear_select == 0 and not clutch_open and released
                and s.soc >= p.stop_soc_min and s.contactor_closed)
    if s.engine_wanted:
        if may_stop and s.run_time >= p.min_run_s:
            s.engine_wanted = False
    elif not may_stop:
        s.engine_wanted = True
    return s.engine_wanted


@compiled
def hcu_step(p, s, c, gear_select, clutch_open, motor_limit, generator_limit, engine_max):
    """One HCU cycle into the commands record `c` (`HcuStrategy.step`)."""
    omega, soc, alpha, beta = s.omega, s.soc, s.alpha, s.beta
    c.engine_torque_request, c.engine_mode, c.engine_speed_request = 0.0, EngineMode.TORQUE, 0.0
    c.engine_start_request, c.isg_torque_request, c.isg_mode = False, 0.0, IsgMode.OFF
    c.gear_request = gear_select
    c.clutch_request = ClutchRequest.OPEN if clutch_open else ClutchRequest.ENGAGE
    c.contactor_request = True
    released = alpha <= p.released_below

    isg_cap = 0.0
    if p.torque_split:
        isg_cap = min(isg_capability(p, soc, motor_limit), motor_limit)
    demand = pedal_map(p, alpha, omega) * (isg_cap + engine_max)
    c.driver_demand_torque = demand

    if not engine_wanted(p, s, gear_select, clutch_open, released):
        c.engine_mode = EngineMode.STOP
        return
    if s.engine_state == EngineState.STOPPED or s.engine_state == EngineState.CRANKING:
        c.engine_start_request = True
        c.engine_mode = EngineMode.TORQUE
        if p.has_isg:
            c.isg_mode = IsgMode.CRANK
        return
    c.engine_start_request = True

    coupled = s.gear > 0 and s.clutch_state == ClutchState.LOCKED and not clutch_open
    if not coupled:
        sync = (p.speed_ratio[gear_select] if 0 < gear_select <= p.gears else 0.0) * s.v
        if gear_select > 0 and sync > p.idle_speed + 5.0:
            c.engine_mode = EngineMode.SPEED
            c.engine_speed_request = sync
        else:
            c.engine_mode = EngineMode.TORQUE
            c.engine_torque_request = 0.0 if clutch_open else max(demand, 0.0)
        return

    if released:
        c.engine_mode = EngineMode.FUEL_CUT
        speed_ratio = omega / s.v if s.v > 0.5 else 0.0
        t_reg = regen_torque(p, omega, speed_ratio, beta > p.brake_switch_above, beta, generator_limit, soc)
        if t_reg < 0.0:
            c.isg_mode = IsgMode.REGEN
            c.isg_torque_request = t_reg
        return

    c.engine_mode = EngineMode.TORQUE
    if p.torque_split:
        target = eline(p, omega)
        upsilon = soc_factor(p, soc, engine_max, target)
        c.engine_torque_request, c.isg_torque_request = split(demand, target * upsilon, engine_max, isg_cap,
                                                              generator_limit)
        c.isg_mode = IsgMode.TORQUE
    else:
        c.engine_torque_request = min(demand, engine_max)
