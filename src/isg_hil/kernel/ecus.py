"""Compiled twins of the plant-side ECUs (`nodes/`): EMS, MCU, BMS, TCU (eq. 13) and the friction
brakes (eq. 4). Each function mirrors the node method of the same name; `p` is a parameter record,
`s` a state record, `c` the HCU's commands record (`layout`)."""

from __future__ import annotations

import math

from isg_hil.kernel.car import friction, fuel_per_joule, isg_torque_limit
from isg_hil.kernel.compiler import compiled
from isg_hil.signals import ClutchRequest, ClutchState, EngineMode, EngineState, IsgMode


@compiled
def ems_step(p, s, c, omega, engine_max):
    """One EMS cycle (`EmsNode.step`) at T_ice^max(omega) = `engine_max`; returns (combustion torque,
    fuel kg per J)."""
    loss = friction(p, omega)
    if c.engine_mode == EngineMode.STOP:
        s.engine_state = EngineState.STOPPED
    elif s.engine_state == EngineState.STOPPED or s.engine_state == EngineState.CRANKING:
        if c.engine_start_request:
            s.engine_state = EngineState.RUNNING if omega >= p.firing_speed else EngineState.CRANKING
            s.idle_integral = loss
        else:
            s.engine_state = EngineState.STOPPED
    elif omega < 0.5 * p.firing_speed:
        s.engine_state = EngineState.STOPPED
        s.stalls += 1

    if s.engine_state == EngineState.STOPPED or s.engine_state == EngineState.CRANKING:
        s.combustion_torque = 0.0
    else:
        t_max = engine_max + loss
        error = p.idle_speed - omega
        s.idle_integral = min(max(s.idle_integral + p.idle_ki * error * p.cycle_s, 0.0), t_max)
        idle_floor = loss + p.idle_kp * error + s.idle_integral if error > -20.0 else 0.0
        if c.engine_mode == EngineMode.FUEL_CUT and omega > p.fuel_cut_min:
            requested = 0.0
        elif c.engine_mode == EngineMode.SPEED:
            requested = loss + p.speed_kp * (c.engine_speed_request - omega)
        elif c.engine_mode == EngineMode.FUEL_CUT:
            requested = 0.0
        else:
            requested = loss + c.engine_torque_request
        s.combustion_torque = min(max(requested, idle_floor, 0.0), t_max)
        s.engine_state = EngineState.FUEL_CUT if s.combustion_torque == 0.0 else EngineState.RUNNING
    s.brake_torque = s.combustion_torque - loss
    if s.combustion_torque > 0.0:
        s.fuel_per_joule = fuel_per_joule(p, omega, s.brake_torque, engine_max)
    else:
        s.fuel_per_joule = 0.0
    s.fuel_rate = s.combustion_torque * omega * s.fuel_per_joule
    return s.combustion_torque, s.fuel_per_joule


@compiled
def power_limits(p, soc):
    """The BMS's (charge W, discharge W) at this SoC (`BmsNode.power_limits`)."""
    charge = p.charge_max * min(1.0, max(0.0, (p.soc_hard_max - soc) / p.power_taper))
    discharge = p.discharge_max * min(1.0, max(0.0, (soc - p.soc_hard_min) / p.power_taper))
    return charge, discharge


@compiled
def mcu_limits(p, s, omega, charge_limit, discharge_limit):
    """(motoring, generating) torque limits >= 0 (`McuNode.limits`)."""
    if not p.has_isg or not s.contactor_closed:
        return 0.0, 0.0
    envelope = isg_torque_limit(p, omega)
    if omega < 1.0:
        return envelope, 0.0
    motor = min(envelope, discharge_limit * p.eta_discharge / omega)
    generator = min(envelope, charge_limit / (p.eta_charge * omega))
    return motor, generator


@compiled
def mcu_step(p, s, c, motor_limit, generator_limit):
    """The ISG torque applied (`McuNode.step`)."""
    if not p.has_isg or not s.contactor_closed or c.isg_mode == IsgMode.OFF:
        s.isg_torque = 0.0
    elif c.isg_mode == IsgMode.CRANK:
        s.isg_torque = min(p.isg_crank_torque, motor_limit)
    else:
        s.isg_torque = min(max(c.isg_torque_request, -generator_limit), motor_limit)
    return s.isg_torque


@compiled
def launch_torque(p, s, driver_demand, slip, omega):
    """Clutch torque demand of eq. 13 while slipping (`TcuNode.launch_torque`)."""
    s.slip_integral += abs(slip) * p.cycle_s
    pi = p.launch_kp * abs(slip) + p.launch_ki * s.slip_integral
    stall_guard = 2.0 / math.pi * math.atan(omega - p.idle_speed) + 1.0
    return 0.5 * (max(driver_demand, 0.0) + pi) * stall_guard


@compiled
def tcu_step(p, s, c, omega, slip, stuck):
    """One TCU cycle (`TcuNode.step`); returns (engaged gear, clutch torque demand T_c)."""
    request = min(max(c.gear_request, 0), p.gears)
    must_open = c.clutch_request == ClutchRequest.OPEN or request != s.gear
    if must_open:
        s.clutch_demand = max(0.0, min(s.clutch_demand, p.clutch_max) - p.open_step)
        if s.clutch_demand == 0.0:
            s.clutch_state = ClutchState.OPEN
            s.gear = request
            s.slip_integral = 0.0
    elif s.gear == 0:
        s.clutch_demand, s.clutch_state = 0.0, ClutchState.OPEN
    elif s.clutch_state == ClutchState.LOCKED and abs(slip) < 10.0 * p.lock_slip:
        s.clutch_demand = p.clutch_max
    elif stuck or (s.clutch_state != ClutchState.OPEN and abs(slip) < p.lock_slip and s.clutch_demand > 0.0):
        s.clutch_state, s.clutch_demand = ClutchState.LOCKED, p.clutch_max
    else:
        s.clutch_state = ClutchState.SLIPPING
        s.clutch_demand = min(launch_torque(p, s, c.driver_demand_torque, slip, omega), p.clutch_max)
    return s.gear, s.clutch_demand


@compiled
def brake_force(p, beta, regen, speed_ratio):
    """Friction brake force for pedal travel beta, blended with REG1/REG2 (`BrakeNode.force`)."""
    demand = p.brake_force_max * beta
    if p.blended and regen < 0.0:
        return max(0.0, demand + regen * speed_ratio)
    return demand
