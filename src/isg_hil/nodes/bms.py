"""BMS: reports SoC, terminal voltage and current, and the charge/discharge power limits, which
fall to zero at the hard SoC limits; operates the main contactor. The BMS keeps its contactor
state when HCU commands are lost (opening it under load would be the unsafe choice). An internal
fault (`internal_fault_open`, set by a bench scenario) opens it whatever the HCU requests."""

from __future__ import annotations

from isg_hil import config
from isg_hil.plant.battery import Battery


class BmsNode:
    def __init__(self, bms: config.Bms, battery: Battery):
        self.battery = battery
        self.soc_min, self.soc_max = bms.soc_hard_min, bms.soc_hard_max
        self.charge_max, self.discharge_max = bms.charge_power_max_W, bms.discharge_power_max_W
        self.taper = bms.power_taper_soc
        self.contactor_closed = True
        self.internal_fault_open = False
        self.voltage = battery.v_nominal
        self.current = 0.0

    def power_limits(self, soc: float) -> tuple[float, float]:
        """(charge W, discharge W) allowed at this SoC."""
        charge = self.charge_max * min(1.0, max(0.0, (self.soc_max - soc) / self.taper))
        discharge = self.discharge_max * min(1.0, max(0.0, (soc - self.soc_min) / self.taper))
        return charge, discharge

    def step(self, contactor_request: bool, soc: float, isg_torque: float, omega: float) -> None:
        self.contactor_closed = contactor_request and not self.internal_fault_open
        power = self.battery.power(isg_torque, omega) if self.contactor_closed else 0.0
        self.voltage, self.current = self.battery.terminal(soc, power)
