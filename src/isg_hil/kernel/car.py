"""Compiled twins of the component models the controllers consult: the engine (`plant/engine.py`),
the ISG envelope (`plant/isg.py`), the road load (eq. 3) and the driver's knowledge of them
(`driver/knowledge.py`: eq. 44, 46-48). `p` is a parameter record (`layout.PARAMS`)."""

from __future__ import annotations

from isg_hil.kernel.compiler import compiled
from isg_hil.kernel.interp import curve, pedal_map_inverse

REG3 = 3


@compiled
def friction(p, omega):
    """T_f(omega), the engine's internal loss (>= 0)."""
    return p.c0 + (p.c1 + p.c2 * omega) * omega if omega > 0.0 else 0.0


@compiled
def engine_max_torque(p, omega):
    """T_ice^max(omega), the full-load brake torque."""
    return curve(p.full_load_n, p.full_load_x, p.full_load_y, omega)


@compiled
def fuel_per_joule(p, omega, brake_torque, engine_max):
    """kg of fuel per J of combustion work (Willans line with the full-load enrichment);
    `engine_max` is T_ice^max(omega)."""
    load = brake_torque / engine_max
    eta = curve(p.efficiency_n, p.efficiency_x, p.efficiency_y, omega)
    if load > p.knee:
        eta *= 1.0 - p.enrichment_loss * min(1.0, (load - p.knee) / (1.0 - p.knee))
    return 1.0 / (eta * p.lhv)


@compiled
def eline(p, omega):
    """The E-line of figure 5b: the brake torque of the lowest BSFC."""
    return curve(p.eline_n, p.eline_x, p.eline_y, omega)


@compiled
def isg_torque_limit(p, omega):
    """T_isg^max(omega) = min(T0, P_max / omega)."""
    return p.isg_torque_base if omega * p.isg_torque_base <= p.isg_power_max else p.isg_power_max / omega


@compiled
def road_load(p, v):
    """F_load = 1/2 rho C_d A v^2 + f_roll m g (eq. 3)."""
    return p.air_k * v * v + (p.roll_force if v > 0.0 else 0.0)


@compiled
def known_max_torque(p, omega):
    """T_isg^max + T_ice^max at omega, at least at idle speed (eq. 44)."""
    omega = max(omega, p.idle_speed)
    isg = isg_torque_limit(p, omega) if p.torque_split else 0.0
    return engine_max_torque(p, omega) + isg


@compiled
def known_pedal_travel(p, fraction, omega):
    """alpha for `fraction` of the maximum torque: linear (eq. 44) or the learned pedal map."""
    if not p.knows_pedal_map:
        return fraction
    return pedal_map_inverse(p, fraction, omega)


@compiled
def powertrain_braking(p, omega, phase):
    """Crank torque (<= 0) with the pedals at zero: T_ice^min plus T_reg^phase (0: alpha = 0+)."""
    if phase == 0 or omega < p.fuel_cut_min:
        return 0.0
    torque = -friction(p, omega)
    if p.regen == REG3:
        if phase == 1:
            wanted = curve(p.phase1_n, p.phase1_x, p.phase1_y, omega)
        else:
            wanted = curve(p.phase2_n, p.phase2_x, p.phase2_y, omega)
        limit = isg_torque_limit(p, omega) if p.torque_split else 0.0
        torque -= min(wanted, limit)
    return torque


@compiled
def thresholds(p, v_d, gear):
    """(v_pass, v1_reg, v_reg) of eq. 46, 48, 47 at the desired speed."""
    m_star = p.m_star[gear]
    r_v = p.speed_ratio[gear]
    passive = -road_load(p, v_d) / m_star
    omega = r_v * v_d
    v1_reg = passive + powertrain_braking(p, omega, 1) * r_v / m_star
    v_reg = passive + powertrain_braking(p, omega, 2) * r_v / m_star
    return passive, v1_reg, v_reg
