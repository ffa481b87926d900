"""TCU: gear actuation, clutch opening for gear changes, launch control (eq. 13).

A gear change is an automated-manual shift: the clutch is opened at `open_rate`, the gear is
swapped when it is open (the shift itself is instantaneous, section 4.1 assumptions), and it is
closed again with the same law as the launch. While the clutch slips its torque follows eq. 13:

    T_c = 1/2 [T_drv_dem + PI(slip)] [2/pi arctan(omega_ice - omega_idle) + 1]

The PI acts on |slip| so that the clutch closes whichever side is faster; the arctan factor takes
torque away when the engine speed sags towards stalling. Once stuck, the clutch is clamped at its
maximum torque. Safe state when HCU commands are lost: clutch opened.
"""

from __future__ import annotations

import math

from isg_hil.jit import compiled
from isg_hil.signals import ClutchRequest, ClutchState


@compiled
def derive_tcu(p):
    """The clutch torque taken away per controller cycle while opening."""
    p.clutch_open_step = p.tcu_clutch_open_rate_Nm_s * p.cycle_s


@compiled
def launch_torque(p, s, driver_demand, slip, omega):
    """Clutch torque demand of eq. 13 while slipping."""
    s.slip_integral += abs(slip) * p.cycle_s
    pi = p.tcu_clutch_launch_kp_Nm_per_rad_s * abs(slip) + p.tcu_clutch_launch_ki_Nm_per_rad * s.slip_integral
    stall_guard = 2.0 / math.pi * math.atan(omega - p.ems_idle_speed_rad_s) + 1.0
    return 0.5 * (max(driver_demand, 0.0) + pi) * stall_guard


@compiled
def tcu_step(p, s, c, omega):
    """One TCU cycle: the engaged gear (`s.gear`) and the clutch torque demand T_c (`s.clutch_demand`)."""
    torque_max, lock_slip, slip = p.tcu_clutch_torque_max_Nm, p.tcu_clutch_lock_slip_rad_s, s.slip
    request = min(max(c.gear_request, 0), p.gears)
    must_open = c.clutch_request == ClutchRequest.OPEN or request != s.gear
    if must_open:
        s.clutch_demand = max(0.0, min(s.clutch_demand, torque_max) - p.clutch_open_step)
        if s.clutch_demand == 0.0:
            s.clutch_state = ClutchState.OPEN
            s.gear = request
            s.slip_integral = 0.0
    elif s.gear == 0:
        s.clutch_demand, s.clutch_state = 0.0, ClutchState.OPEN
    elif s.clutch_state == ClutchState.LOCKED and abs(slip) < p.tcu_clutch_unlock_slip_factor * lock_slip:
        # stays clamped; only a real overload slip re-enters eq. 13
        s.clutch_demand = torque_max
    elif s.stuck or (s.clutch_state != ClutchState.OPEN and abs(slip) < lock_slip and s.clutch_demand > 0.0):
        s.clutch_state, s.clutch_demand = ClutchState.LOCKED, torque_max
    else:
        s.clutch_state = ClutchState.SLIPPING
        s.clutch_demand = min(launch_torque(p, s, c.driver_demand_torque, slip, omega), torque_max)
