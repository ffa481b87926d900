"""The rule-based look-ahead driver (section 4.2-4.3, figures 16 and 19, section 5.1).

Control power (eq. 36):  P_ctr = u v_d + P_res(v_d), with the u-law of eq. 37/38:
    speed look-ahead:  u = PI(e_v) + D A_d(t, t+T)
    error look-ahead:  u = PI(e_v) + D [A_d(t, t+T) - A(t-T, t)]
    PID:               u = PI(e_v) + D [A_d(t-T, t) - A(t-T, t)]
    two-degree-of-freedom (eq. 17, no look-ahead): u = PI(e_v) + m* dv_d/dt
with PI(e_v) = P e_v + I int(e_v) (eq. 19), D = m* (eq. 15) and T = t_ad. With the speed law
this is eq. 35; dividing by v_d gives the control force, well defined at launch.

The state (eq. 42, 43) is chosen from the look-ahead acceleration v_ad (eq. 34) against the
thresholds v_pass, v1_reg, v_reg (eq. 46-48), each boundary with its hysteresis C:
    H1    gas,  alpha from eq. 45
    H2,1  alpha = 0+: the engine overcomes its own loss, no regeneration (decel ~ v_pass)
    H2,2  alpha = 0-: fuel cut and REG3 phase 1 (decel ~ v1_reg)
    H3    brake, beta from eq. 53 (derived from eq. 52, see `brake_travel`)
Where v_ad falls between two reachable decelerations (eq. 49-51: reachable only on average), the
driver does not switch back and forth: it takes the state whose deceleration is nearer, i.e. the
state that would hold the larger share T_i/T of eq. 51, and accepts the speed error.

Section 5.1: using only v_ad, the driver brakes on after it has already fallen below the target
(undershoot). The fix uses the look-ahead speed: in H2/H3, once v < v_d(t + t_ad) - margin the
driver goes to H1 and stays until v >= v_d(t). Symmetrically, once v > v_d(t - t_ad) + margin
(more than t_ad late) the next stronger state is taken until v <= v_d(t).
"""

from __future__ import annotations

from collections import deque

from isg_hil import config
from isg_hil.cycles import DriveCycle
from isg_hil.driver.base import DriverOutput
from isg_hil.driver.knowledge import DriverKnowledge

H1, H21, H22, H3 = 0, 1, 2, 3


class RuleBasedDriver:
    def __init__(self, cycle: DriveCycle, cal: config.Driver, knowledge: DriverKnowledge, cycle_s: float):
        la = cal.lookahead
        self.cycle, self.know, self.common = cycle, knowledge, cal.common
        self.P, self.I = la.p_gain, la.i_gain
        self.law = la.law
        self.t_ad = la.lookahead_time_s
        self.n_ad = max(1, int(round(la.lookahead_time_s / cycle_s)))
        self.c_pass, self.c_reg, self.c_1reg = la.c_pass, la.c_reg, la.c_1reg
        self.margin = la.undershoot_margin_m_s
        self.dt = cycle_s
        self.integral = 0.0
        self.base = H3
        self.correction = 0          # -1: undershoot fix active, +1: late fix active
        self.history: deque[float] = deque(maxlen=self.n_ad + 1)
        self.out = DriverOutput()
        self.last = len(cycle.speed_m_s) - 1

    # -- eq. 34, 37, 38 -------------------------------------------------------------------------
    def control_force(self, k: int, v: float, gear: int) -> float:
        """u + F_res(v_d): the control power of eq. 36 divided by v_d (N)."""
        speed = self.cycle.speed_m_s
        v_d = speed[k]
        ahead = speed[min(k + self.n_ad, self.last)]
        behind = speed[max(k - self.n_ad, 0)]
        a_d_ahead = (ahead - v_d) / self.t_ad                                         # eq. 34
        a_past = (v - self.history[0]) / self.t_ad if len(self.history) > self.n_ad else 0.0
        d_gain = self.know.m_star[gear]
        if self.law == "speed":
            d_term = d_gain * a_d_ahead
        elif self.law == "2dof":
            d_term = d_gain * (speed[min(k + 1, self.last)] - v_d) / self.dt             # eq. 17
        elif self.law == "error":
            d_term = d_gain * (a_d_ahead - a_past)
        else:
            d_term = d_gain * ((v_d - behind) / self.t_ad - a_past)
        u = self.P * (v_d - v) + self.I * self.integral + d_term                      # eq. 37, 19
        return u + self.know.vehicle.road_load(v_d)

    # -- eq. 43: the discrete events ------------------------------------------------------------
    def next_base_state(self, v_ad: float, v_pass: float, v1_reg: float, v_reg: float) -> int:
        s = self.base
        if s == H1:
            if v_ad < v_pass:
                s = H21
        elif v_ad > v_pass + self.c_pass:
            s = H1
        if s == H1:
            return s
        mid_12 = 0.5 * (v_pass + v1_reg)          # eq. 51: nearer of the two reachable decelerations
        mid_23 = 0.5 * (v1_reg + v_reg)
        if s == H3:
            if v_ad > mid_23 + self.c_reg:
                s = H22
        elif v_ad < mid_23 and v_reg < v1_reg:
            s = H3
        if s in (H21, H22):
            if s == H21 and v_ad < mid_12:
                s = H22
            elif s == H22 and v_ad > mid_12 + self.c_1reg:
                s = H21
        return s

    def late_or_early(self, k: int, v: float) -> int:
        """Section 5.1 fix (and its mirror): -1 go to H1, +1 one state stronger, 0 none."""
        speed = self.cycle.speed_m_s
        v_d = speed[k]
        if self.correction == -1 and v >= v_d:
            self.correction = 0
        elif self.correction == 1 and v <= v_d:
            self.correction = 0
        if self.correction == 0 and self.base != H1:
            if v < speed[min(k + self.n_ad, self.last)] - self.margin:
                self.correction = -1
            elif v > speed[max(k - self.n_ad, 0)] + self.margin:
                self.correction = 1
        return self.correction

    # -- eq. 42: the continuous maps ------------------------------------------------------------
    def gas_travel(self, force: float, v_d: float, gear: int) -> float:
        """alpha of eq. 45 with omega = r_v v_d: the control force over the maximum tractive force."""
        r_v = self.know.ratio[gear]
        omega = r_v * v_d
        return self.know.pedal_travel(force / (r_v * self.know.max_torque(omega)), omega)

    def brake_travel(self, force: float, v_d: float, gear: int) -> float:
        """beta from eq. 52: P_ctr = [T_reg^2 + T_ice^min] omega - F_brk^max beta v, omega = r_v v_d.

        (Eq. 53 as printed writes the powertrain term with the torques as magnitudes.)
        """
        r_v = self.know.ratio[gear]
        powertrain = self.know.powertrain_braking(r_v * v_d, 2) * r_v
        return (powertrain - force) / self.know.vehicle.brake_force_max

    def step(self, k: int, v: float) -> DriverOutput:
        c, out, common = self.cycle, self.out, self.common
        out.gear_select, out.clutch_open = int(c.gear[k]), bool(c.clutch_open[k])
        self.history.append(v)
        v_d = c.speed_m_s[k]
        if v_d <= 0.0 and v < 0.1:
            self.integral, self.base, self.correction = 0.0, H3, 0
            out.alpha, out.beta, out.state = 0.0, common.beta_standstill, H3
            return out
        if c.gear_change[k]:
            return out                                  # shifting: pedals held, integrator frozen
        gear = 0 if out.clutch_open else out.gear_select
        force = self.control_force(k, v, gear)
        v_ad = (c.speed_m_s[min(k + self.n_ad, self.last)] - v_d) / self.t_ad
        if gear == 0 and v_ad < 0.0:
            self.base = H3                              # declutched deceleration: only the brake acts
        else:
            self.base = self.next_base_state(v_ad, *self.know.thresholds(v_d, gear))
        correction = self.late_or_early(k, v) if v_ad < 0.0 else 0
        state = H1 if correction == -1 and self.base != H1 else min(self.base + max(correction, 0), H3)
        if state == H1 and gear > 0:
            out.alpha = min(max(self.gas_travel(force, v_d, gear), common.alpha_zero_plus), 1.0)
            out.beta = 0.0
        elif state == H1:
            out.alpha, out.beta = common.alpha_zero_plus, 0.0
        elif state == H21:
            out.alpha, out.beta = common.alpha_zero_plus, 0.0
        elif state == H22:
            out.alpha, out.beta = 0.0, 0.0
        else:
            out.alpha = 0.0
            out.beta = min(max(self.brake_travel(force, v_d, gear), common.beta_zero_plus), 1.0)
        if state in (H1, H3):
            self.integral += (v_d - v) * self.dt
            limit = 3000.0 / max(self.I, 1e-9)
            self.integral = min(max(self.integral, -limit), limit)
        out.state = state
        return out
