"""The conventional PI driver of section 3 (the one that oscillates in figure 9).

alpha - beta = k_p e_v + k_i int(e_v) dt, with e_v = v_d - v (eq. 18): a positive output is gas
travel, a negative one brake travel. At a torque discontinuity (gas release with REG3 phase 1,
brake switch with phase 2) no pedal position gives the target deceleration, so the output
oscillates around the jump (appendix 1).

Driver conventions shared with the look-ahead driver: the brake is held at standstill, and during a
gear change (the cycle's GC segments) the pedals are held and the integrator frozen.
"""

from __future__ import annotations

from isg_hil.driver.base import pedal_state_index, standstill
from isg_hil.jit import compiled


@compiled
def pi_step(p, s, v, v_d, gear_change):
    """One cycle of the conventional PI driver, eq. 18: sets s.alpha, s.beta, s.driver_state."""
    if standstill(p, s, v_d, v):
        return
    if gear_change:
        return
    kp, ki = p.driver_conventional_pi_kp_per_m_s, p.driver_conventional_pi_ki_per_m
    error = v_d - v
    u = kp * error + ki * s.integral
    if -1.0 < u < 1.0 or u * error < 0.0:          # anti-windup: integrate while not saturated
        s.integral += error * p.cycle_s
    u = kp * error + ki * s.integral
    s.alpha = min(u, 1.0) if u > 0.0 else 0.0
    s.beta = min(-u, 1.0) if u < 0.0 else 0.0
    s.driver_state = pedal_state_index(p, s.alpha, s.beta)
