"""What the driver knows of the car: the model behind the feed-forward terms and the thresholds.

m* (eq. 15), F_res (eq. 16), the torque envelope used to turn force into pedal travel (eq. 44,
45, 52) and the deceleration thresholds v_pass, v1_reg and v_reg (eq. 46-48). As the paper
prescribes, they are evaluated at the desired speed: omega_ice = r_v v_d and v = v_d. The driver
knows our HCU's pedal map and regeneration curves when `driver.common.knows_pedal_map` is set, or
what it has learned of the HCU it drives when `driver.learn.enabled` is (`driver/learning.py`: the
learned tables are in the state record `s`, read here as the HCU's own tables are read).
"""

from __future__ import annotations

from isg_hil.hcu.pedal import pedal_travel
from isg_hil.hcu.regen import phase_torque
from isg_hil.jit import compiled
from isg_hil.maps import curve, table_inverse
from isg_hil.options import RegenMode
from isg_hil.plant.engine import friction, max_torque
from isg_hil.plant.isg import torque_limit
from isg_hil.plant.vehicle import road_load


@compiled
def known_max_torque(p, omega):
    """T_isg^max(omega) + T_ice^max(omega) (eq. 44), at least at idle speed."""
    omega = max(omega, p.ems_idle_speed_rad_s)
    isg = torque_limit(p, omega) if p.torque_split else 0.0
    return max_torque(p, omega) + isg


@compiled
def known_pedal_travel(p, s, share, omega):
    """alpha that gives `share` of the maximum torque: the learned map, linear (eq. 44), or our
    HCU's pedal map."""
    if p.driver_learn_enabled:
        return table_inverse(p.driver_learn_alpha_n, p.driver_learn_alpha, p.driver_learn_speed_rad_s_n,
                             p.driver_learn_speed_rad_s, s.learned_phi, share, omega)
    if not p.driver_common_knows_pedal_map:
        return share
    return pedal_travel(p, share, omega)


@compiled
def powertrain_braking(p, s, omega, phase):
    """Crank torque (<= 0) with the pedals at zero: T_ice^min plus T_reg^phase (0: alpha = 0+),
    T_reg^phase learned, or our HCU's with REG3."""
    if phase == 0 or omega < p.ems_fuel_cut_min_speed_rad_s:
        return 0.0                     # idle control holds the engine: no drag, no regeneration
    torque = -friction(p, omega)       # T_ice^min
    if p.driver_learn_enabled:
        regen = curve(p.driver_learn_regen_speed_rad_s_n, p.driver_learn_regen_speed_rad_s,
                      s.learned_regen[phase - 1], omega)
    elif p.regen == RegenMode.REG3:
        regen = phase_torque(p, omega, phase)
    else:
        return torque
    limit = torque_limit(p, omega) if p.torque_split else 0.0
    return torque - min(regen, limit)


@compiled
def thresholds(p, s, v_d, gear):
    """(v_pass, v1_reg, v_reg) of eq. 46, 48, 47 (m/s^2) at the desired speed, `gear` 0 if declutched."""
    m_star = p.m_star[gear]
    r_v = p.speed_ratio[gear]
    passive = -road_load(p, v_d) / m_star
    omega = r_v * v_d
    v1_reg = passive + powertrain_braking(p, s, omega, 1) * r_v / m_star
    v_reg = passive + powertrain_braking(p, s, omega, 2) * r_v / m_star
    return passive, v1_reg, v_reg
