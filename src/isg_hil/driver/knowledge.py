"""What the driver knows of the car: the model behind the feed-forward terms and the thresholds.

m* (eq. 15), F_res and P_res (eq. 16), the torque envelope used to turn power into pedal travel
(eq. 44, 52), and the deceleration thresholds v_pass, v1_reg and v_reg (eq. 46-48). As the paper
prescribes, they are evaluated at the desired speed: omega_ice = r_v v_d and v = v_d.
"""

from __future__ import annotations

from bisect import bisect_left

from isg_hil.hcu.pedal import PedalInterpreter
from isg_hil.hcu.regen import RegenStrategy
from isg_hil.plant.engine import EngineModel
from isg_hil.plant.isg import IsgModel
from isg_hil.plant.vehicle import VehicleModel


class DriverKnowledge:
    def __init__(self, vehicle: VehicleModel, engine: EngineModel, isg: IsgModel | None, regen: RegenStrategy,
                 fuel_cut_min_speed: float, idle_speed: float, pedal: PedalInterpreter | None = None):
        self.vehicle, self.engine, self.isg, self.regen = vehicle, engine, isg, regen
        self.pedal = pedal
        self.fuel_cut_min = fuel_cut_min_speed
        self.idle_speed = idle_speed
        self.m_star = [vehicle.total_equivalent_mass(g) for g in range(len(vehicle.gear_ratios) + 1)]
        self.ratio = [vehicle.speed_ratio(g) for g in range(len(vehicle.gear_ratios) + 1)]
        self._thresholds: dict[tuple[float, int], tuple[float, float, float]] = {}

    def max_torque(self, omega: float) -> float:
        """T_isg^max(omega) + T_ice^max(omega) (eq. 44), at least at idle speed."""
        omega = max(omega, self.idle_speed)
        isg = self.isg.torque_limit(omega) if self.isg is not None else 0.0
        return self.engine.max_torque(omega) + isg

    def pedal_travel(self, fraction: float, omega: float) -> float:
        """alpha that gives `fraction` of the maximum torque: linear (eq. 44), or the learned map."""
        if self.pedal is None:
            return fraction
        table = self.pedal.phi
        phis = [(1.0 - w) * a + w * b for a, b, w in self._rows_at(table, omega)]
        alphas = table.xs
        if fraction <= phis[0]:
            return alphas[0]
        if fraction >= phis[-1]:
            return alphas[-1]
        i = bisect_left(phis, fraction)
        lo, hi = phis[i - 1], phis[i]
        return alphas[i - 1] + (alphas[i] - alphas[i - 1]) * (fraction - lo) / (hi - lo)

    @staticmethod
    def _rows_at(table, omega: float):
        ys = table.ys
        if omega <= ys[0]:
            i, w = 0, 0.0
        elif omega >= ys[-1]:
            i, w = len(ys) - 2, 1.0
        else:
            i = bisect_left(ys, omega) - 1
            w = (omega - ys[i]) / (ys[i + 1] - ys[i])
        return zip(table.rows[i].ys, table.rows[i + 1].ys, [w] * len(table.xs))

    def powertrain_braking(self, omega: float, phase: int) -> float:
        """Crank torque (<= 0) with the pedals at zero: T_ice^min plus T_reg^phase (0: alpha = 0+)."""
        if phase == 0 or omega < self.fuel_cut_min:
            return 0.0                     # idle control holds the engine: no drag, no regeneration
        torque = self.engine.min_torque(omega)
        if self.regen.mode == "reg3":
            curve = self.regen.phase1 if phase == 1 else self.regen.phase2
            limit = self.isg.torque_limit(omega) if self.isg is not None else 0.0
            torque -= min(curve(omega), limit)
        return torque

    def thresholds(self, v_d: float, gear: int) -> tuple[float, float, float]:
        """(v_pass, v1_reg, v_reg) of eq. 46, 48, 47 (m/s^2) at the desired speed, `gear` 0 if declutched.

        They depend on the drive cycle's (v_d, gear) only, which repeat (cruises, the four ECE-15s,
        repeated cycles), so each pair is computed once."""
        key = (v_d, gear)
        cached = self._thresholds.get(key)
        if cached is None:
            cached = self._thresholds[key] = self._compute_thresholds(v_d, gear)
        return cached

    def _compute_thresholds(self, v_d: float, gear: int) -> tuple[float, float, float]:
        m_star = self.m_star[gear]
        r_v = self.ratio[gear]
        passive = -self.vehicle.road_load(v_d) / m_star
        omega = r_v * v_d
        v1_reg = passive + self.powertrain_braking(omega, 1) * r_v / m_star
        v_reg = passive + self.powertrain_braking(omega, 2) * r_v / m_star
        return passive, v1_reg, v_reg
