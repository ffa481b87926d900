"""Compiled twins of the driver models: the rule-based look-ahead driver (`driver/rule_based.py`,
eq. 34-53, section 5.1), the conventional PI driver (`driver/conventional.py`, eq. 18), the pedal
lag and the perception dead time (`driver/base.py`). Each function mirrors the method of the same
name; see there for the reasoning. `p` is a parameter record, `s` a state record (`layout`)."""

from __future__ import annotations

from isg_hil.driver.base import PEDAL_PRESSED
from isg_hil.driver.rule_based import H1, H3, H21, H22
from isg_hil.kernel.car import known_max_torque, known_pedal_travel, powertrain_braking, road_load, thresholds
from isg_hil.kernel.compiler import compiled

LAW_SPEED, LAW_2DOF, LAW_ERROR = 0, 1, 2


@compiled
def perceive(p, s, v):
    """The vehicle speed `reaction_delay_s` late (`Perception`): a ring of delay_len speeds, the
    oldest (or, until it is full, the first) is what the driver sees."""
    s.delayed[s.delay_head] = v
    s.delay_head = s.delay_head + 1 if s.delay_head + 1 < p.delay_len else 0
    if s.delay_count < p.delay_len:
        s.delay_count += 1
        return s.delayed[0]
    return s.delayed[s.delay_head]


@compiled
def pedal_lag(p, s):
    """First-order neuromuscular lag on both pedals (`PedalLag`)."""
    s.lag_alpha += p.lag_gain * (s.alpha - s.lag_alpha)
    s.lag_beta += p.lag_gain * (s.beta - s.lag_beta)
    s.alpha, s.beta = s.lag_alpha, s.lag_beta


@compiled
def remember(p, s, v):
    """Append v to the ring of the last n_ad + 1 speeds (the deque of `RuleBasedDriver`)."""
    s.history[s.history_head] = v
    s.history_head = s.history_head + 1 if s.history_head < p.n_ad else 0
    if s.history_count <= p.n_ad:
        s.history_count += 1


@compiled
def control_force(p, s, k, v, gear, speed, last):
    """u + F_res(v_d), eq. 34, 36-38 (`RuleBasedDriver.control_force`)."""
    v_d = speed[k]
    ahead = speed[min(k + p.n_ad, last)]
    behind = speed[max(k - p.n_ad, 0)]
    a_d_ahead = (ahead - v_d) / p.t_ad
    a_past = (v - s.history[s.history_head]) / p.t_ad if s.history_count > p.n_ad else 0.0   # n_ad cycles ago
    d_gain = p.m_star[gear]
    if p.law == LAW_SPEED:
        d_term = d_gain * a_d_ahead
    elif p.law == LAW_2DOF:
        d_term = d_gain * (speed[min(k + 1, last)] - v_d) / p.cycle_s
    elif p.law == LAW_ERROR:
        d_term = d_gain * (a_d_ahead - a_past)
    else:
        d_term = d_gain * ((v_d - behind) / p.t_ad - a_past)
    u = p.la_p * (v_d - v) + p.la_i * s.integral + d_term
    return u + road_load(p, v_d)


@compiled
def next_base_state(p, s, v_ad, v_pass, v1_reg, v_reg):
    """Eq. 43 with eq. 51's nearer reachable deceleration (`RuleBasedDriver.next_base_state`)."""
    st = s.base
    if st == H1:
        if v_ad < v_pass:
            st = H21
    elif v_ad > v_pass + p.c_pass:
        st = H1
    if st == H1:
        return st
    mid_12 = 0.5 * (v_pass + v1_reg)
    mid_23 = 0.5 * (v1_reg + v_reg)
    if st == H3:
        if v_ad > mid_23 + p.c_reg:
            st = H22
    elif v_ad < mid_23 and v_reg < v1_reg:
        st = H3
    if st == H21 and v_ad < mid_12:
        st = H22
    elif st == H22 and v_ad > mid_12 + p.c_1reg:
        st = H21
    return st


@compiled
def late_or_early(p, s, k, v, speed, last):
    """Section 5.1's undershoot fix and its mirror (`RuleBasedDriver.late_or_early`)."""
    v_d = speed[k]
    if s.correction == -1 and v >= v_d:
        s.correction = 0
    elif s.correction == 1 and v <= v_d:
        s.correction = 0
    if s.correction == 0 and s.base != H1:
        if v < speed[min(k + p.n_ad, last)] - p.margin:
            s.correction = -1
        elif v > speed[max(k - p.n_ad, 0)] + p.margin:
            s.correction = 1
    return s.correction


@compiled
def lookahead_step(p, s, k, v, speed, gear_select, clutch_open, gear_change, last):
    """One cycle of the look-ahead driver (`RuleBasedDriver.step`): sets s.alpha, s.beta, s.driver_state."""
    remember(p, s, v)
    v_d = speed[k]
    if v_d <= 0.0 and v < 0.1:
        s.integral, s.base, s.correction = 0.0, H3, 0
        s.alpha, s.beta, s.driver_state = 0.0, p.beta_standstill, H3
        return
    if gear_change:
        return
    gear = 0 if clutch_open else gear_select
    force = control_force(p, s, k, v, gear, speed, last)
    v_ad = (speed[min(k + p.n_ad, last)] - v_d) / p.t_ad
    if gear == 0 and v_ad < 0.0:
        s.base = H3
    else:
        v_pass, v1_reg, v_reg = thresholds(p, v_d, gear)
        s.base = next_base_state(p, s, v_ad, v_pass, v1_reg, v_reg)
    correction = late_or_early(p, s, k, v, speed, last) if v_ad < 0.0 else 0
    state = H1 if correction == -1 and s.base != H1 else min(s.base + max(correction, 0), H3)
    if state == H1 and gear > 0:
        r_v = p.speed_ratio[gear]
        omega = r_v * v_d
        alpha = known_pedal_travel(p, force / (r_v * known_max_torque(p, omega)), omega)    # eq. 45
        s.alpha, s.beta = min(max(alpha, p.alpha_zero_plus), 1.0), 0.0
    elif state == H1 or state == H21:
        s.alpha, s.beta = p.alpha_zero_plus, 0.0
    elif state == H22:
        s.alpha, s.beta = 0.0, 0.0
    else:
        r_v = p.speed_ratio[gear]
        beta = (powertrain_braking(p, r_v * v_d, 2) * r_v - force) / p.brake_force_max    # eq. 52, 53
        s.alpha, s.beta = 0.0, min(max(beta, p.beta_zero_plus), 1.0)
    if state == H1 or state == H3:
        s.integral += (v_d - v) * p.cycle_s
        limit = 3000.0 / max(p.la_i, 1e-9)
        s.integral = min(max(s.integral, -limit), limit)
    s.driver_state = state


@compiled
def pi_step(p, s, k, v, speed, gear_change):
    """One cycle of the conventional PI driver, eq. 18 (`ConventionalPiDriver.step`)."""
    v_d = speed[k]
    if v_d <= 0.0 and v < 0.1:
        s.integral = 0.0
        s.alpha, s.beta, s.driver_state = 0.0, p.beta_standstill, H3
        return
    if gear_change:
        return
    error = v_d - v
    u = p.pi_kp * error + p.pi_ki * s.integral
    if -1.0 < u < 1.0 or u * error < 0.0:
        s.integral += error * p.cycle_s
    u = p.pi_kp * error + p.pi_ki * s.integral
    s.alpha = min(u, 1.0) if u > 0.0 else 0.0
    s.beta = min(-u, 1.0) if u < 0.0 else 0.0
    if s.alpha > PEDAL_PRESSED:
        s.driver_state = H1
    elif s.beta > PEDAL_PRESSED:
        s.driver_state = H3
    else:
        s.driver_state = H21 if s.alpha >= p.alpha_zero_plus else H22
