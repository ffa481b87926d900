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

from isg_hil import config
from isg_hil.signals import ClutchRequest, ClutchState, HcuCommands


class TcuNode:
    def __init__(self, tcu: config.Tcu, idle_speed: float, cycle_s: float):
        c = tcu.clutch
        self.torque_max = c.torque_max_Nm
        self.kp, self.ki = c.launch_kp_Nm_per_rad_s, c.launch_ki_Nm_per_rad
        self.lock_slip = c.lock_slip_rad_s
        self.open_step = c.open_rate_Nm_s * cycle_s
        self.idle_speed = idle_speed
        self.dt = cycle_s
        self.gears = len(tcu.gear_ratios)
        self.gear = 0
        self.clutch_torque = self.torque_max
        self.state = ClutchState.LOCKED
        self.slip_integral = 0.0

    def launch_torque(self, driver_demand: float, slip: float, omega: float) -> float:
        """Clutch torque demand of eq. 13 while slipping."""
        self.slip_integral += abs(slip) * self.dt
        pi = self.kp * abs(slip) + self.ki * self.slip_integral
        stall_guard = 2.0 / math.pi * math.atan(omega - self.idle_speed) + 1.0
        return 0.5 * (max(driver_demand, 0.0) + pi) * stall_guard

    def step(self, cmd: HcuCommands, omega: float, slip: float, stuck: bool) -> tuple[int, float]:
        """One TCU cycle: returns (engaged gear, clutch torque demand T_c)."""
        request = min(max(int(cmd.gear_request), 0), self.gears)
        must_open = cmd.clutch_request == ClutchRequest.OPEN or request != self.gear
        if must_open:
            self.clutch_torque = max(0.0, min(self.clutch_torque, self.torque_max) - self.open_step)
            if self.clutch_torque == 0.0:
                self.state = ClutchState.OPEN
                self.gear = request
                self.slip_integral = 0.0
        elif self.gear == 0:
            self.clutch_torque, self.state = 0.0, ClutchState.OPEN
        elif self.state == ClutchState.LOCKED and abs(slip) < 10.0 * self.lock_slip:
            # stays clamped; only a real overload slip (10 x the lock threshold) re-enters eq. 13
            self.clutch_torque = self.torque_max
        elif stuck or (self.state != ClutchState.OPEN and abs(slip) < self.lock_slip and self.clutch_torque > 0.0):
            self.state, self.clutch_torque = ClutchState.LOCKED, self.torque_max
        else:
            self.state = ClutchState.SLIPPING
            self.clutch_torque = min(self.launch_torque(cmd.driver_demand_torque, slip, omega), self.torque_max)
        return self.gear, self.clutch_torque
