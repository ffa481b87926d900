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
    H3    brake, beta from eq. 53 (derived from eq. 52, see `lookahead_step`)
Where v_ad falls between two reachable decelerations (eq. 49-51: reachable only on average), the
driver does not switch back and forth: it takes the state whose deceleration is nearer, i.e. the
state that would hold the larger share T_i/T of eq. 51, and accepts the speed error.

Section 5.1: using only v_ad, the driver brakes on after it has already fallen below the target
(undershoot). The fix uses the look-ahead speed: in H2/H3, once v < v_d(t + t_ad) - margin the
driver goes to H1 and stays until v >= v_d(t). Symmetrically, once v > v_d(t - t_ad) + margin
(more than t_ad late) the next stronger state is taken until v <= v_d(t).

Multi-step look-ahead (the paper's open question 2, section 5): the paper looks one step ahead.
Here the driver may look at N points t + i t_ad (i = 1..N, `lookahead.steps`) and takes as its
look-ahead acceleration the weighted mean of the secant accelerations to each point,

    v_ad = sum_i w_i [v_d(t + i t_ad) - v_d(t)] / (i t_ad),   w_i ~ lambda^(i-1), sum w_i = 1   (eq. 34 for N = 1)

and every use of v_d(t + t_ad) (eq. 34, 37/38 and the undershoot fix of section 5.1) sees the
equivalent point v_ahead = v_d(t) + v_ad t_ad (`lookahead_target`). The state choice of eq. 42-51
and the pedal laws of eq. 45 and 53 are then unchanged: they compare v_ad against the reachable
decelerations, which do not depend on how far the driver looks. This form keeps t_ad as the time
scale of the D-term and of the thresholds' hysteresis, so that N changes only what the driver
anticipates: a short deceleration followed by an acceleration averages out over the longer
preview instead of taking the driver off the gas. N = 1 takes v_d(t + t_ad) itself, so the
paper's law is reproduced bit for bit.

`p`: the parameter record; `s`: the plant side's state (the driver's part: integral, base,
correction, history). The driver sees the cycle at four instants: v_d = v_d(t), v_ahead (above),
v_behind = v_d(t - t_ad) and v_next = v_d(t + one cycle) (`loop.cycle_targets`).
"""

from __future__ import annotations

from isg_hil import config
from isg_hil.driver.base import H1, H3, H21, H22, standstill
from isg_hil.driver.knowledge import known_max_torque, known_pedal_travel, powertrain_braking, thresholds
from isg_hil.jit import compiled
from isg_hil.plant.vehicle import road_load

LAWS = config.choices_of(config.Lookahead, "law")
LAW_SPEED, LAW_ERROR, LAW_PID, LAW_2DOF = (LAWS.index(law) for law in ("speed", "error", "pid", "2dof"))


@compiled
def lookahead_target(p, speed, k):
    """v_ahead at cycle k of the target `speed` (one sample per cycle, held at its end): v_d(t + t_ad)
    for N = 1, v_d(t) + v_ad t_ad with the weighted v_ad of the module docstring for N > 1."""
    last = speed.shape[0] - 1
    steps = int(p.driver_lookahead_steps)
    if steps == 1:
        return speed[min(k + p.n_ad, last)]
    v_d = speed[k]
    weighted, norm, weight = 0.0, 0.0, 1.0
    for i in range(1, steps + 1):
        weighted += weight * (speed[min(k + i * p.n_ad, last)] - v_d) / i
        norm += weight
        weight *= p.driver_lookahead_step_decay
    return v_d + weighted / norm


@compiled
def remember(p, s, v):
    """Append v to the ring of the last n_ad + 1 speeds."""
    s.history[s.history_head] = v
    s.history_head = s.history_head + 1 if s.history_head < p.n_ad else 0
    if s.history_count <= p.n_ad:
        s.history_count += 1


@compiled
def control_force(p, s, v, gear, v_d, v_ahead, v_behind, v_next):
    """u + F_res(v_d): the control power of eq. 36 divided by v_d (N), u from eq. 37/38."""
    t_ad = p.driver_lookahead_lookahead_time_s
    a_d_ahead = (v_ahead - v_d) / t_ad                                                   # eq. 34
    a_past = (v - s.history[s.history_head]) / t_ad if s.history_count > p.n_ad else 0.0   # n_ad cycles ago
    d_gain = p.m_star[gear]
    law = p.driver_lookahead_law
    if law == LAW_SPEED:
        d_term = d_gain * a_d_ahead
    elif law == LAW_2DOF:
        d_term = d_gain * (v_next - v_d) / p.cycle_s                 # eq. 17
    elif law == LAW_ERROR:
        d_term = d_gain * (a_d_ahead - a_past)
    else:
        d_term = d_gain * ((v_d - v_behind) / t_ad - a_past)
    u = p.driver_lookahead_p_gain * (v_d - v) + p.driver_lookahead_i_gain * s.integral + d_term   # eq. 37, 19
    return u + road_load(p, v_d)


@compiled
def next_base_state(p, s, v_ad, v_pass, v1_reg, v_reg):
    """Eq. 43: the discrete events, with eq. 51's nearer reachable deceleration."""
    st = s.base_state
    if st == H1:
        if v_ad < v_pass:
            st = H21
    elif v_ad > v_pass + p.driver_lookahead_c_pass:
        st = H1
    if st == H1:
        return st
    mid_12 = 0.5 * (v_pass + v1_reg)          # eq. 51: nearer of the two reachable decelerations
    mid_23 = 0.5 * (v1_reg + v_reg)
    if st == H3:
        if v_ad > mid_23 + p.driver_lookahead_c_reg:
            st = H22
    elif v_ad < mid_23 and v_reg < v1_reg:
        st = H3
    if st == H21 and v_ad < mid_12:
        st = H22
    elif st == H22 and v_ad > mid_12 + p.driver_lookahead_c_1reg:
        st = H21
    return st


@compiled
def late_or_early(p, s, v, v_d, v_ahead, v_behind):
    """Section 5.1's undershoot fix and its mirror: -1 go to H1, +1 one state stronger, 0 none."""
    margin = p.driver_lookahead_undershoot_margin_m_s
    if s.correction == -1 and v >= v_d:
        s.correction = 0
    elif s.correction == 1 and v <= v_d:
        s.correction = 0
    if s.correction == 0 and s.base_state != H1:
        if v < v_ahead - margin:
            s.correction = -1
        elif v > v_behind + margin:
            s.correction = 1
    return s.correction


@compiled
def lookahead_step(p, s, v, v_d, v_ahead, v_behind, v_next, gear_select, clutch_open, gear_change):
    """One cycle of the look-ahead driver: sets s.alpha, s.beta (before the lag), s.driver_state."""
    remember(p, s, v)
    if standstill(p, s, v_d, v):
        return
    if gear_change:
        return                                       # shifting: pedals held, integrator frozen
    gear = 0 if clutch_open else gear_select
    force = control_force(p, s, v, gear, v_d, v_ahead, v_behind, v_next)
    v_ad = (v_ahead - v_d) / p.driver_lookahead_lookahead_time_s                         # eq. 34
    if gear == 0 and v_ad < 0.0:
        s.base_state = H3                                  # declutched deceleration: only the brake acts
    else:
        v_pass, v1_reg, v_reg = thresholds(p, s, v_d, gear)
        s.base_state = next_base_state(p, s, v_ad, v_pass, v1_reg, v_reg)
    correction = late_or_early(p, s, v, v_d, v_ahead, v_behind) if v_ad < 0.0 else 0
    state = H1 if correction == -1 and s.base_state != H1 else min(s.base_state + max(correction, 0), H3)
    zero_plus = p.driver_common_alpha_zero_plus
    if state == H1 and gear > 0:
        # eq. 45 with omega = r_v v_d: the control force over the maximum tractive force
        r_v = p.speed_ratio[gear]
        omega = r_v * v_d
        alpha = known_pedal_travel(p, s, force / (r_v * known_max_torque(p, omega)), omega)
        s.alpha, s.beta = min(max(alpha, zero_plus), 1.0), 0.0
    elif state == H1 or state == H21:
        s.alpha, s.beta = zero_plus, 0.0
    elif state == H22:
        s.alpha, s.beta = 0.0, 0.0
    else:
        # beta from eq. 52: P_ctr = [T_reg^2 + T_ice^min] omega - F_brk^max beta v, omega = r_v v_d
        # (eq. 53 as printed writes the powertrain term with the torques as magnitudes)
        r_v = p.speed_ratio[gear]
        beta = (powertrain_braking(p, s, r_v * v_d, 2) * r_v - force) / p.vehicle_brake_force_max_N
        s.alpha, s.beta = 0.0, min(max(beta, p.driver_common_beta_zero_plus), 1.0)
    if state == H1 or state == H3:
        s.integral += (v_d - v) * p.cycle_s
        limit = p.driver_lookahead_integral_limit_N / max(p.driver_lookahead_i_gain, 1e-9)
        s.integral = min(max(s.integral, -limit), limit)
    s.driver_state = state
