"""The gasoline engine: full-load torque, friction (the paper's internal loss), fuel rate.

Section 2.3, assumption 2: the engine's internal loss is compensated by combustion torque under
idle speed control, and it is the torque that slows the vehicle when the fuel is cut. So the
brake torque is ``T_ice = T_comb - T_f(omega)`` with ``T_comb >= 0``; in fuel cut
``T_ice = T_ice^min = -T_f(omega)``.

Fuel follows a Willans line: the fuel power is the indicated (combustion) power over the indicated
efficiency, ``m_f = T_comb omega / (eta_i H_lhv)``, with eta_i a function of speed and a
full-load enrichment penalty. The E-line (figure 5b) is derived from it: at each speed, the brake
torque of the lowest BSFC.
"""

from __future__ import annotations

import numpy as np

from isg_hil import config
from isg_hil.maps import RPM, Curve


class EngineModel:
    """One engine of `ecus/ems.toml` (`[engine_1300]` or `[engine_1600]`)."""

    def __init__(self, engine: config.Engine, ems: config.Ems):
        self.displacement_L = engine.displacement_L
        self.inertia = engine.inertia_kgm2
        self.full_load = Curve([n * RPM for n in engine.full_load_speed_rpm], engine.full_load_torque_Nm)
        self.c0 = engine.friction_c0_Nm
        self.c1 = engine.friction_c1_Nm_per_rad_s
        self.c2 = engine.friction_c2_Nm_per_rad2_s2
        self.efficiency = Curve([n * RPM for n in engine.efficiency_speed_rpm], engine.efficiency_indicated)
        self.knee = engine.enrichment_knee_load
        self.enrichment_loss = engine.enrichment_efficiency_loss
        self.lhv = ems.fuel_lhv_J_per_kg
        self.idle_speed = ems.idle_speed_rad_s
        speeds = np.linspace(self.full_load.xs[0], self.full_load.xs[-1], 60)
        self.eline = Curve(speeds, [self._best_bsfc_torque(w) for w in speeds])

    def friction(self, omega: float) -> float:
        """Internal loss torque T_f (N m, >= 0) at crank speed omega."""
        return self.c0 + (self.c1 + self.c2 * omega) * omega if omega > 0.0 else 0.0

    def max_torque(self, omega: float) -> float:
        """T_ice^max(omega), the full-load brake torque."""
        return self.full_load(omega)

    def min_torque(self, omega: float) -> float:
        """T_ice^min(omega) = -T_f: the brake torque in fuel cut (negative)."""
        return -self.friction(omega)

    def indicated_efficiency(self, omega: float, brake_torque: float) -> float:
        load = brake_torque / self.full_load(omega)
        eta = self.efficiency(omega)
        if load > self.knee:
            eta *= 1.0 - self.enrichment_loss * min(1.0, (load - self.knee) / (1.0 - self.knee))
        return eta

    def fuel_per_joule(self, omega: float, brake_torque: float) -> float:
        """kg of fuel per J of combustion (indicated) work at this operating point."""
        return 1.0 / (self.indicated_efficiency(omega, brake_torque) * self.lhv)

    def fuel_rate(self, omega: float, brake_torque: float) -> float:
        """Fuel mass flow m_f (kg/s) delivering `brake_torque` at `omega`; 0 in fuel cut."""
        combustion = brake_torque + self.friction(omega)
        if combustion <= 0.0 or omega <= 0.0:
            return 0.0
        return combustion * omega * self.fuel_per_joule(omega, brake_torque)

    def bsfc(self, omega: float, brake_torque: float) -> float:
        """Brake specific fuel consumption (g/kWh); inf at zero brake power."""
        power = brake_torque * omega
        return self.fuel_rate(omega, brake_torque) * 3.6e9 / power if power > 0 else float("inf")

    def _best_bsfc_torque(self, omega: float) -> float:
        torques = np.linspace(0.2, 1.0, 81) * self.full_load(omega)
        return float(torques[int(np.argmin([self.bsfc(omega, t) for t in torques]))])
