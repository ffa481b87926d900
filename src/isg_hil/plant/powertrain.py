"""The powertrain integrator: equations 1, 2, 5, 6, 7 and 8 stepped at the plant step.

States: crank speed omega (engine + ISG, lumped inertia J_e), vehicle speed v, SoC.

    J_e  domega/dt = T_ice + T_isg - T_clt                                   (eq. 1)
    m_v  dv/dt     = r_v T_clt - (F_load + F_brk)                            (eq. 2)
    dSoC/dt        = -P_batt / C_batt                                        (eq. 7, 8)

The clutch is Karnopp's model (eq. 5, 6): outside the stick band |slip| > delta it transmits
T_c sgn(slip); inside, the stick torque T_stick, capped at f_s T_c. T_stick here carries one more
term than the paper's, J_e m_v slip/dt over the same denominator: it removes the residual slip
within one step, so a stuck clutch stays exactly stuck (a drifting slip would otherwise leave the
band and chatter) and momentum is conserved exactly (a test checks it).

The inputs are the actuators the plant-side ECUs set in the state record (`act_*`); they are held
over a controller cycle while the plant takes several steps. Work is accumulated with the mean
speed of each step, so that the explicit-Euler energy balance closes exactly: the kinetic energy a
coasting car loses equals the road-load work.
"""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.plant.battery import battery_power
from isg_hil.plant.engine import friction
from isg_hil.plant.vehicle import air_drag, rolling_resistance


@compiled
def advance(p, s, steps):
    """`steps` plant steps of eq. 1, 2, 5-8 with the actuators `s.act_*` held; adds the steps'
    energies, fuel and distance to the state's integrals."""
    T_comb, T_isg, T_c, F_brk = s.act_combustion_torque, s.act_isg_torque, s.act_clutch_torque, s.act_brake_force
    w, v, soc = s.omega, s.v, s.soc
    if w == 0.0 and v == 0.0 and T_comb == 0.0 and T_isg <= 0.0 and T_isg >= 0.0:
        s.clutch_torque, s.slip, s.stuck = 0.0, 0.0, False
        return                        # engine and car at rest, no torque: every derivative is zero
    dt, fuel_k, cap_J = p.dt, s.act_fuel_per_joule, p.capacity_J
    J_e, m_v, r_v = p.J_e, p.mass_v, p.speed_ratio[s.act_gear]
    coupled = r_v > 0.0 and T_c > 0.0
    cap = p.tcu_clutch_static_friction_factor * T_c
    delta = p.tcu_clutch_stick_band_rad_s
    denom = m_v + r_v * r_v * J_e
    e_air = e_roll = e_fric = e_brk = e_clt = 0.0
    e_mot = e_gen = 0.0
    fuel = dist = 0.0
    T_clt = slip = 0.0
    stuck = False
    for _ in range(steps):
        T_f = friction(p, w)
        T_e = T_comb - T_f + T_isg                       # engine + ISG torque on the crank
        F_air = air_drag(p, v)                           # eq. 3
        F_roll = rolling_resistance(p, v)
        if coupled:
            slip = w - r_v * v                           # eq. 6
            if slip > delta:                             # eq. 5, slipping
                T_clt, stuck = T_c, False
            elif slip < -delta:
                T_clt, stuck = -T_c, False
            else:                                        # eq. 5, stick torque (see module doc)
                T_clt = (m_v * T_e + r_v * J_e * (F_air + F_roll + F_brk) + J_e * m_v * slip / dt) / denom
                stuck = -cap <= T_clt <= cap
                if not stuck:
                    T_clt = cap if T_clt > 0.0 else -cap
        else:                  # no torque through the clutch, but a gear in: the slip is still there
            T_clt, stuck = 0.0, False
            slip = w - r_v * v if r_v > 0.0 else 0.0
        # eq. 1
        w_new = w + (T_e - T_clt) * dt / J_e
        if w_new < 0.0:                                  # the crank does not turn backwards
            w_new = 0.0
        # eq. 2 (with the brakes and the rolling resistance holding a stopped car)
        F_drive = r_v * T_clt
        if v <= 0.0 and F_drive <= F_brk + p.roll_force:
            v_new = 0.0
        else:
            v_new = v + (F_drive - F_air - F_roll - F_brk) * dt / m_v
            if v_new < 0.0:
                v_new = 0.0
        v_mid = 0.5 * (v + v_new) * dt
        w_mid = 0.5 * (w + w_new) * dt
        e_air += F_air * v_mid
        e_roll += F_roll * v_mid
        e_brk += F_brk * v_mid
        e_fric += T_f * w_mid
        if not stuck and coupled:
            e_clt += abs(T_clt * slip) * dt
        # eq. 7 and 8
        p_batt = battery_power(p, T_isg * w_mid)
        if p_batt < 0.0:
            e_gen -= p_batt
        else:
            e_mot += p_batt
        soc -= p_batt / cap_J
        fuel += T_comb * w_mid * fuel_k
        dist += v_mid
        w, v = w_new, v_new
    s.omega, s.v, s.soc = w, v, soc
    s.clutch_torque, s.slip, s.stuck = T_clt, slip, stuck
    s.e_air += e_air
    s.e_roll += e_roll
    s.e_engine_loss += e_fric
    s.e_mech_brake += e_brk
    s.e_clutch_slip += e_clt
    s.e_isg_motoring += e_mot
    s.e_isg_generating += e_gen
    if s.act_isg_regen:
        s.e_regen += e_gen
    s.fuel_kg += fuel
    s.distance_m += dist
