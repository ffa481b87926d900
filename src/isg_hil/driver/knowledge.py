"""What the driver knows of the car: the model behind the feed-forward terms and the thresholds.

m* (eq. 15), F_res (eq. 16), the torque envelope used to turn force into pedal travel (eq. 44,
45, 52) and the deceleration thresholds v_pass, v1_reg and v_reg (eq. 46-48). As the paper
prescribes, they are evaluated at the desired speed: omega_ice = r_v v_d and v = v_d. The driver
knows our HCU's pedal map and regeneration curves when `driver.common.knows_pedal_map` is set.
"""

from __future__ import annotations

from isg_hil.hcu.pedal import pedal_travel
from isg_hil.hcu.regen import phase_torque
from isg_hil.jit import compiled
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
def known_pedal_travel(p, share, omega):
    """alpha that gives `share` of the maximum torque: linear (eq. 44), or the learned pedal map."""
    if not p.driver_common_knows_pedal_map:
        return share
    return pedal_travel(p, share, omega)


@compiled
def powertrain_braking(p, omega, phase):
    """Crank torque (<= 0) with the pedals at zero: T_ice^min plus T_reg^phase (0: alpha = 0+)."""
    if phase == 0 or omega < p.ems_fuel_cut_min_speed_rad_s:
        return 0.0                     # idle control holds the engine: no drag, no regeneration
    torque = -friction(p, omega)       # T_ice^min
    if p.regen == RegenMode.REG3:
        limit = torque_limit(p, omega) if p.torque_split else 0.0
        torque -= min(phase_torque(p, omega, phase), limit)
    return torque


@compiled
def thresholds(p, v_d, gear):
    """(v_pass, v1_reg, v_reg) of eq. 46, 48, 47 (m/s^2) at the desired speed, `gear` 0 if declutched."""
    m_star = p.m_star[gear]
    r_v = p.speed_ratio[gear]
    passive = -road_load(p, v_d) / m_star
    omega = r_v * v_d
    v1_reg = passive + powertrain_braking(p, omega, 1) * r_v / m_star
    v_reg = passive + powertrain_braking(p, omega, 2) * r_v / m_star
    return passive, v1_reg, v_reg
