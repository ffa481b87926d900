"""Pedal interpretation (section 2.4.1): T_drv_dem = Phi(alpha, omega) (T^_isg_max + T_ice_max).

Phi is the nonlinear map of figure 5a (`hcu.toml [pedal]`). At alpha = 0+ (pressed, but by
almost nothing) the demand is about zero: the engine only overcomes its own losses. At or below
the release threshold the pedal is released (alpha = 0-): fuel cut and REG3 phase 1.
"""

from __future__ import annotations

from isg_hil import config
from isg_hil.maps import RPM, Table2D


class PedalInterpreter:
    def __init__(self, pedal: config.Pedal):
        self.phi = Table2D(pedal.map_alpha, [n * RPM for n in pedal.map_speed_rpm], pedal.map_phi)
        self.released_below = pedal.released_below
        self.brake_switch_above = pedal.brake_switch_above

    def released(self, alpha: float) -> bool:
        return alpha <= self.released_below

    def demand(self, alpha: float, omega: float, isg_capability: float, engine_max: float) -> float:
        """T_drv_dem (N m at the crank) for pedal travel `alpha` at crank speed `omega`."""
        return self.phi(alpha, omega) * (isg_capability + engine_max)
