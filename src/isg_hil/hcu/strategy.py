"""The HCU: one `hcu_step` per HCU cycle, from a status record to a commands record.

Functions (section 2.4): (i) interpret the pedal as a driver demand torque, (ii) split it between
engine and ISG (eq. 9-12; the ECMS of `ecms.py` with `hcu.strategy = "ecms"`; a given torque table,
`oracle.py`, offline only), (iii) decide the regenerative braking; plus stop-start, the gear request from the
driver's selection, the clutch request, and speed synchronisation during gear changes.

The same `hcu_step` runs in the offline loop and sweeps (`loop.run_cycles`) and in the HCU
process on the bus (`sim.Hcu.step`, which `shell/hcu.py` calls with the decoded status frames).
"""

from __future__ import annotations

from isg_hil import config
from isg_hil.hcu.ecms import ecms_split
from isg_hil.hcu.oracle import oracle_regen, oracle_split
from isg_hil.hcu.pedal import pedal_map, released
from isg_hil.hcu.regen import regen_torque
from isg_hil.hcu.torque_split import isg_capability, soc_factor, split
from isg_hil.jit import compiled
from isg_hil.plant.engine import eline
from isg_hil.signals import ClutchRequest, ClutchState, EngineMode, EngineState, IsgMode

STRATEGY_ECMS = config.choices_of(config.Hcu, "strategy").index("ecms")


@compiled
def engine_wanted(p, h, st, gas_released):
    """Stop-start: stop at standstill in neutral, restart on any sign that the car will move."""
    if not p.stop_start:
        return True
    running = st.engine_state == EngineState.RUNNING or st.engine_state == EngineState.FUEL_CUT
    h.run_time = h.run_time + p.cycle_s if running else 0.0
    may_stop = (st.vehicle_speed < p.hcu_stop_start_stop_speed_m_s and st.gear_select == 0
                and not st.clutch_open_request and gas_released and st.soc >= p.hcu_stop_start_soc_min
                and st.contactor_closed)
    if h.engine_wanted:
        if may_stop and h.run_time >= p.hcu_stop_start_min_run_s:
            h.engine_wanted = False
    elif not may_stop:
        h.engine_wanted = True
    return h.engine_wanted


@compiled
def hcu_step(p, h, st, c):
    """One HCU cycle: the status record `st` into the commands record `c`; `h` is the HCU's state."""
    h.cycles += 1
    omega, soc, alpha, v = st.engine_speed, st.soc, st.accel_pedal, st.vehicle_speed
    gear_select, clutch_open = st.gear_select, st.clutch_open_request
    engine_max, motor_limit, generator_limit = st.engine_torque_max, st.isg_motor_limit, st.isg_generator_limit
    c.engine_torque_request, c.engine_mode, c.engine_speed_request = 0.0, EngineMode.TORQUE, 0.0
    c.engine_start_request, c.isg_torque_request, c.isg_mode = False, 0.0, IsgMode.OFF
    c.gear_request = gear_select
    c.clutch_request = ClutchRequest.OPEN if clutch_open else ClutchRequest.ENGAGE
    c.contactor_request = True
    gas_released = released(p, alpha)

    isg_cap = 0.0
    if p.torque_split:
        isg_cap = min(isg_capability(p, soc, motor_limit), motor_limit)
    demand = pedal_map(p, alpha, omega) * (isg_cap + engine_max)      # section 2.4.1
    c.driver_demand_torque = demand

    if not engine_wanted(p, h, st, gas_released):
        c.engine_mode = EngineMode.STOP
        return
    if st.engine_state == EngineState.STOPPED or st.engine_state == EngineState.CRANKING:
        c.engine_start_request = True
        c.engine_mode = EngineMode.TORQUE
        if p.has_isg:
            c.isg_mode = IsgMode.CRANK
        return
    c.engine_start_request = True

    coupled = st.gear_actual > 0 and st.clutch_state == ClutchState.LOCKED and not clutch_open
    if not coupled:
        sync = (p.speed_ratio[gear_select] if 0 < gear_select <= p.gears else 0.0) * v
        if gear_select > 0 and sync > p.ems_idle_speed_rad_s + p.hcu_gear_change_sync_margin_rad_s:
            c.engine_mode = EngineMode.SPEED                 # gear change: match the new gear's speed
            c.engine_speed_request = sync
        else:
            c.engine_mode = EngineMode.TORQUE                # idle, or launch on the clutch (eq. 13)
            c.engine_torque_request = 0.0 if clutch_open else max(demand, 0.0)
        return

    if gas_released:
        c.engine_mode = EngineMode.FUEL_CUT
        speed_ratio = omega / v if v > p.hcu_regen_ratio_min_speed_m_s else 0.0
        if p.oracle_n > 0:
            t_reg = oracle_regen(p, h, generator_limit)
        else:
            t_reg = regen_torque(p, omega, speed_ratio, st.brake_switch, st.brake_pedal, generator_limit, soc)
        if t_reg < 0.0:
            c.isg_mode = IsgMode.REGEN
            c.isg_torque_request = t_reg
        return

    c.engine_mode = EngineMode.TORQUE
    if p.torque_split and p.oracle_n > 0:
        c.engine_torque_request, c.isg_torque_request = oracle_split(p, h, demand, engine_max, isg_cap, generator_limit)
        c.isg_mode = IsgMode.TORQUE
    elif p.torque_split and p.hcu_strategy == STRATEGY_ECMS:
        c.engine_torque_request, c.isg_torque_request = ecms_split(p, demand, omega, soc, engine_max, isg_cap,
                                                                   generator_limit)
        c.isg_mode = IsgMode.TORQUE
    elif p.torque_split:
        target = eline(p, omega)
        upsilon = soc_factor(p, soc, engine_max, target)
        c.engine_torque_request, c.isg_torque_request = split(demand, target * upsilon, engine_max, isg_cap,
                                                              generator_limit)
        c.isg_mode = IsgMode.TORQUE
    else:
        c.engine_torque_request = min(demand, engine_max)
