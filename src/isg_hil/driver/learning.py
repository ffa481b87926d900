"""The driver learns the HCU it drives: its pedal map Phi(alpha, omega) and its regeneration torques.

The look-ahead driver's pedal law (eq. 44, 45) inverts the HCU's pedal map, and its thresholds
(eq. 46-48) and brake law (eq. 52, 53) use the HCU's phase-1 and phase-2 regenerative torques
T_reg^1, T_reg^2. An HCU under test rarely discloses them. Everything needed is on the bus: each
cycle the plant side sees the pedal it sent, the engine speed, the brake switch, and the HCU's
answer: its interpreted `DriverDemandTorque` and its `IsgTorqueRequest`.

The estimate, started from the paper's linear pedal (eq. 45: Phi = alpha) and no regeneration:

    pedal map:     Phi_hat on a grid (driver.toml [learn] alpha x speed_rpm), observed as
                   y = DriverDemandTorque / (T_ice^max(omega) + T_isg^max(omega))   (the share of eq. 44)
                   when the pedal is pressed (alpha >= alpha_zero_plus) and steady;
    regeneration:  T_reg^phase_hat over engine speed (regen_speed_rpm), observed as
                   y = max(-IsgTorqueRequest, 0) with the gas released (alpha < alpha_zero_plus / 4,
                   the pedal lag's tail), gear engaged and clutch locked; phase 2 with the brake switch.

Estimator: recursive least squares with exponential forgetting, on the interpolation's own basis
(the bilinear weights w_n of the grid points around the observation, so the estimate is exactly
the table the driver then reads, `maps.table`), with a diagonal covariance: each grid point keeps
its value theta_n and variance P_n,

    e = y - sum_n w_n theta_n,   S = R + sum_n w_n^2 P_n,
    theta_n += P_n w_n e / S,    P_n = min((P_n - (P_n w_n)^2 / S) / lambda^(w_n), P_0).

A full covariance would couple neighbours, but forgetting it where the car does not drive winds it
up (the classic RLS burst); here a point forgets only in proportion to its own weight, so a map
region not visited keeps its value and its variance, and P_n never exceeds the prior P_0. Memory
is the grid (at most 16 x 16 and 2 x 32 values, in the state record). After each update the two
speed rows touched are made non-decreasing in alpha (pool-adjacent-violators, unweighted), which
the inversion needs, and clipped to [0, 1]; regeneration to >= 0.

Stable when the HCU changes mode: nothing is learned from a cycle whose commands were not valid
(timeouts, E2E errors: the ECUs' safe substitutes, `s.commands_valid`), nor while the pedal moves
by more than `steady_pedal_step` between the cycle the HCU answered and the one before (the bus
delivers the answer one or two cycles late, `p.answer_delay`). An HCU that turns regeneration off,
or fades it at the top of its SoC window, is followed within about 1 / (1 - lambda) observations of
each grid point: the driver should expect what the HCU does now.
"""

from __future__ import annotations

import numpy as np

from isg_hil.driver.knowledge import known_max_torque
from isg_hil.jit import compiled
from isg_hil.maps import segment, table
from isg_hil.signals import ClutchState


@compiled
def axis_weight(n, xs, x):
    """(i, w): x between xs[i] and xs[i + 1] with weight w on the upper, clamped at the ends."""
    if x <= xs[0]:
        return 0, 0.0
    if x >= xs[n - 1]:
        return n - 2, 1.0
    i = segment(n, xs, x)
    return i, (x - xs[i]) / (xs[i + 1] - xs[i])


@compiled
def learned_share(p, s, alpha, omega):
    """Phi_hat(alpha, omega): the learned map read as the HCU's map is (`maps.table`)."""
    return table(p.driver_learn_alpha_n, p.driver_learn_alpha, p.driver_learn_speed_rad_s_n,
                 p.driver_learn_speed_rad_s, s.learned_phi, alpha, omega)


@compiled
def monotone(row, n):
    """Make row[:n] non-decreasing by pooling adjacent violators (their mean), in place."""
    # blocks as (start, length, mean) on three small stacks
    starts = np.zeros(n, np.int64)
    lengths = np.zeros(n, np.int64)
    means = np.zeros(n)
    top = 0
    for j in range(n):
        starts[top], lengths[top], means[top] = j, 1, row[j]
        top += 1
        while top > 1 and means[top - 2] > means[top - 1]:
            total = lengths[top - 2] + lengths[top - 1]
            means[top - 2] = (means[top - 2] * lengths[top - 2] + means[top - 1] * lengths[top - 1]) / total
            lengths[top - 2] = total
            top -= 1
    for b in range(top):
        for j in range(starts[b], starts[b] + lengths[b]):
            row[j] = means[b]


@compiled
def update_point(values, variances, j, w, gain_e, s_total, lam, prior):
    """One grid point's RLS update (module docstring), w its interpolation weight."""
    if w <= 0.0:
        return
    pw = variances[j] * w
    values[j] += pw * gain_e / s_total
    variances[j] = min((variances[j] - pw * pw / s_total) / lam ** w, prior)


@compiled
def learn_pedal(p, s, alpha, omega, share):
    """One observation of the pedal map: the HCU read `alpha` at `omega` as `share` of T^max."""
    ia, wa = axis_weight(p.driver_learn_alpha_n, p.driver_learn_alpha, alpha)
    iv, wv = axis_weight(p.driver_learn_speed_rad_s_n, p.driver_learn_speed_rad_s, omega)
    phi, var = s.learned_phi, s.learned_phi_var
    w00, w01, w10, w11 = (1.0 - wv) * (1.0 - wa), (1.0 - wv) * wa, wv * (1.0 - wa), wv * wa
    predicted = (w00 * phi[iv, ia] + w01 * phi[iv, ia + 1] + w10 * phi[iv + 1, ia] + w11 * phi[iv + 1, ia + 1])
    noise = p.driver_learn_share_noise_sd
    s_total = (noise * noise + w00 * w00 * var[iv, ia] + w01 * w01 * var[iv, ia + 1]
               + w10 * w10 * var[iv + 1, ia] + w11 * w11 * var[iv + 1, ia + 1])
    error = share - predicted
    lam, prior = p.driver_learn_forgetting, p.driver_learn_share_prior_sd ** 2
    update_point(phi[iv], var[iv], ia, w00, error, s_total, lam, prior)
    update_point(phi[iv], var[iv], ia + 1, w01, error, s_total, lam, prior)
    update_point(phi[iv + 1], var[iv + 1], ia, w10, error, s_total, lam, prior)
    update_point(phi[iv + 1], var[iv + 1], ia + 1, w11, error, s_total, lam, prior)
    n = p.driver_learn_alpha_n
    for row in (iv, iv + 1):
        for j in range(n):
            phi[row, j] = min(max(phi[row, j], 0.0), 1.0)
        monotone(phi[row], n)
    s.learned_pedal_updates += 1


@compiled
def learn_regen(p, s, omega, phase, torque):
    """One observation of T_reg^phase: the HCU regenerates `torque` (>= 0) at omega."""
    i, w = axis_weight(p.driver_learn_regen_speed_rad_s_n, p.driver_learn_regen_speed_rad_s, omega)
    values, var = s.learned_regen[phase - 1], s.learned_regen_var[phase - 1]
    predicted = (1.0 - w) * values[i] + w * values[i + 1]
    noise = p.driver_learn_regen_noise_sd_Nm
    s_total = noise * noise + (1.0 - w) ** 2 * var[i] + w * w * var[i + 1]
    error = torque - predicted
    lam, prior = p.driver_learn_forgetting, p.driver_learn_regen_prior_sd_Nm ** 2
    update_point(values, var, i, 1.0 - w, error, s_total, lam, prior)
    update_point(values, var, i + 1, w, error, s_total, lam, prior)
    values[i], values[i + 1] = max(values[i], 0.0), max(values[i + 1], 0.0)
    s.learned_regen_updates += 1


@compiled
def remember_seen(s, st):
    """This cycle's pedal, engine speed, drive-line and brake switch, as the status carries them."""
    for j in range(s.seen_alpha.shape[0] - 1, 0, -1):
        s.seen_alpha[j], s.seen_omega[j] = s.seen_alpha[j - 1], s.seen_omega[j - 1]
        s.seen_coupled[j], s.seen_switch[j] = s.seen_coupled[j - 1], s.seen_switch[j - 1]
    s.seen_alpha[0], s.seen_omega[0] = st.accel_pedal, st.engine_speed
    coupled = st.gear_actual > 0 and st.clutch_state == ClutchState.LOCKED and not st.clutch_open_request
    s.seen_coupled[0] = 1 if coupled else 0
    s.seen_switch[0] = 1 if st.brake_switch else 0
    s.seen_count = min(s.seen_count + 1, s.seen_alpha.shape[0])


@compiled
def learn_hcu(p, s, st, c):
    """After this cycle's status `st` and the HCU's commands `c`: learn from the answer to the
    status `p.answer_delay` cycles back (module docstring)."""
    if not p.driver_learn_enabled:
        return
    remember_seen(s, st)
    d = p.answer_delay
    if not s.commands_valid or s.seen_count < d + 2:
        return
    alpha, omega = s.seen_alpha[d], s.seen_omega[d]
    if abs(alpha - s.seen_alpha[d + 1]) > p.driver_learn_steady_pedal_step or omega <= 0.0:
        return
    zero_plus = p.driver_common_alpha_zero_plus
    if alpha >= zero_plus:
        full = known_max_torque(p, omega)
        if full > 0.0:
            learn_pedal(p, s, alpha, omega, c.driver_demand_torque / full)
    elif alpha < 0.25 * zero_plus and s.seen_coupled[d] == 1 and omega >= p.ems_fuel_cut_min_speed_rad_s:
        learn_regen(p, s, omega, 2 if s.seen_switch[d] == 1 else 1, max(-c.isg_torque_request, 0.0))
