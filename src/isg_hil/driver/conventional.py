"""The conventional PI driver of section 3 (the one that oscillates in figure 9).

alpha - beta = k_p e_v + k_i int(e_v) dt, with e_v = v_d - v (eq. 18): a positive output is gas
travel, a negative one brake travel. At a torque discontinuity (gas release with REG3 phase 1,
brake switch with phase 2) no pedal position gives the target deceleration, so the output
oscillates around the jump (appendix 1).

Driver conventions shared with the look-ahead driver: the brake is held at standstill, and during a
gear change (the cycle's GC segments) the pedals are held and the integrator frozen.
"""

from __future__ import annotations

from isg_hil import config
from isg_hil.cycles import DriveCycle
from isg_hil.driver.base import DriverOutput, pedal_state_index


class ConventionalPiDriver:
    def __init__(self, cycle: DriveCycle, cal: config.Driver, cycle_s: float):
        self.cycle = cycle
        self.kp, self.ki = cal.conventional_pi.kp_per_m_s, cal.conventional_pi.ki_per_m
        self.common = cal.common
        self.dt = cycle_s
        self.integral = 0.0
        self.out = DriverOutput()

    def step(self, k: int, v: float) -> DriverOutput:
        c = self.cycle
        out = self.out
        out.gear_select, out.clutch_open = int(c.gear[k]), bool(c.clutch_open[k])
        v_d = c.speed_m_s[k]
        if v_d <= 0.0 and v < 0.1:
            self.integral = 0.0
            out.alpha, out.beta, out.state = 0.0, self.common.beta_standstill, 3
            return out
        if c.gear_change[k]:
            return out
        error = v_d - v
        u = self.kp * error + self.ki * self.integral
        if -1.0 < u < 1.0 or u * error < 0.0:          # anti-windup: integrate while not saturated
            self.integral += error * self.dt
        u = self.kp * error + self.ki * self.integral
        out.alpha = min(u, 1.0) if u > 0.0 else 0.0
        out.beta = min(-u, 1.0) if u < 0.0 else 0.0
        out.state = pedal_state_index(out.alpha, out.beta, self.common.alpha_zero_plus)
        return out
