"""The ISG envelope: constant torque up to base speed, then constant power (both quadrants)."""

from __future__ import annotations

from isg_hil import config


class IsgModel:
    def __init__(self, mcu: config.Mcu):
        self.inertia = mcu.inertia_kgm2
        self.torque_base = mcu.torque_base_Nm
        self.power_max = mcu.power_max_W
        self.crank_torque = mcu.crank_torque_Nm

    def torque_limit(self, omega: float) -> float:
        """T_isg^max(omega) = min(T0, P_max / omega), the machine capability (figure 6, dashed)."""
        return self.torque_base if omega * self.torque_base <= self.power_max else self.power_max / omega
