"""The vehicle: equivalent mass, road load (eq. 3), friction brakes (eq. 4), speed ratios."""

from __future__ import annotations

from isg_hil import config


class VehicleModel:
    def __init__(self, vehicle: config.Vehicle, tcu: config.Tcu, engine_inertia: float, isg_inertia: float):
        self.mass = vehicle.mass_kg
        self.radius = vehicle.wheel_radius_m
        self.mass_v = vehicle.mass_kg + vehicle.wheel_inertia_kgm2 / vehicle.wheel_radius_m ** 2   # m_v (eq. 2)
        self.air_k = 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_coefficient * vehicle.frontal_area_m2
        self.roll_force = vehicle.rolling_coefficient * vehicle.mass_kg * vehicle.gravity_m_s2
        self.brake_force_max = vehicle.brake_force_max_N
        self.gear_ratios = list(tcu.gear_ratios)
        self.final_drive = tcu.final_drive_ratio
        self.engine_inertia = engine_inertia + isg_inertia                                      # J_e (eq. 1)

    def speed_ratio(self, gear: int) -> float:
        """r_v = r r_f / R (rad/m): engine speed per vehicle speed in `gear` (0 = neutral)."""
        return self.gear_ratios[gear - 1] * self.final_drive / self.radius if gear > 0 else 0.0

    def air_force(self, v: float) -> float:
        return self.air_k * v * v

    def rolling_force(self, v: float) -> float:
        return self.roll_force if v > 0.0 else 0.0

    def road_load(self, v: float) -> float:
        """F_load = 1/2 rho C_d A v^2 + f_roll m g (eq. 3)."""
        return self.air_force(v) + self.rolling_force(v)

    def brake_force(self, beta: float) -> float:
        """F_brk = F_brk^max beta (eq. 4)."""
        return self.brake_force_max * beta

    def total_equivalent_mass(self, gear: int) -> float:
        """m* = m + (J_ice + J_isg) r^2 r_f^2 / R^2 + J_wh / R^2 (eq. 15)."""
        return self.mass_v + self.engine_inertia * self.speed_ratio(gear) ** 2

    def resistance_power(self, v: float) -> float:
        """P_res(v) = (F_air + F_roll) v (eq. 16)."""
        return self.road_load(v) * v
