"""The vehicle: equivalent masses (eq. 2, 15), road load (eq. 3), speed ratios."""

from __future__ import annotations

from isg_hil.jit import compiled


@compiled
def air_drag(p, v):
    """F_air = 1/2 rho C_d A v^2 (eq. 3)."""
    return p.air_k * v * v


@compiled
def rolling_resistance(p, v):
    """F_roll = f_roll m g while rolling (eq. 3)."""
    return p.roll_force if v > 0.0 else 0.0


@compiled
def road_load(p, v):
    """F_load = F_air + F_roll (eq. 3)."""
    return air_drag(p, v) + rolling_resistance(p, v)


@compiled
def derive_vehicle(p):
    """m_v (eq. 2), the road-load factors (eq. 3), J_e (eq. 1), r_v = r r_f / R per gear (rad/m,
    0 = neutral) and m* = m_v + J_e r_v^2 (eq. 15)."""
    radius = p.vehicle_wheel_radius_m
    p.mass_v = p.vehicle_mass_kg + p.vehicle_wheel_inertia_kgm2 / radius ** 2
    p.air_k = 0.5 * p.vehicle_air_density_kg_m3 * p.vehicle_drag_coefficient * p.vehicle_frontal_area_m2
    p.roll_force = p.vehicle_rolling_coefficient * p.vehicle_mass_kg * p.vehicle_gravity_m_s2
    p.J_e = p.engine_inertia_kgm2 + (p.mcu_inertia_kgm2 if p.has_isg else 0.0)
    p.gears = p.tcu_gear_ratios_n
    p.speed_ratio[0] = 0.0
    for g in range(1, p.gears + 1):
        p.speed_ratio[g] = p.tcu_gear_ratios[g - 1] * p.tcu_final_drive_ratio / radius
    for g in range(p.gears + 1):
        p.m_star[g] = p.mass_v + p.J_e * p.speed_ratio[g] ** 2
