"""The high-voltage battery: eq. 7 (path efficiencies) and eq. 8 (state of charge)."""

from __future__ import annotations

from isg_hil import config


class Battery:
    def __init__(self, bms: config.Bms, mcu: config.Mcu):
        self.capacity_J = bms.capacity_Ah * 3600.0 * bms.voltage_nominal_V   # C_batt as energy
        self.eta_charge = mcu.efficiency_charge
        self.eta_discharge = mcu.efficiency_discharge
        self.v_nominal = bms.voltage_nominal_V
        self.v_per_soc = bms.voltage_per_soc_V
        self.resistance = bms.resistance_ohm
        self.soc_ref = bms.soc_initial

    def power(self, isg_torque: float, omega: float) -> float:
        """P_batt of eq. 7: T omega eta_chg when generating (< 0), T omega / eta_dis when motoring."""
        mech = isg_torque * omega
        return mech * self.eta_charge if mech < 0.0 else mech / self.eta_discharge

    def soc_rate(self, isg_torque: float, omega: float) -> float:
        """dSoC/dt of eq. 8: -P_batt / C_batt (motoring discharges, generation charges)."""
        return -self.power(isg_torque, omega) / self.capacity_J

    def open_circuit_voltage(self, soc: float) -> float:
        return self.v_nominal + self.v_per_soc * (soc - self.soc_ref)

    def terminal(self, soc: float, power: float) -> tuple[float, float]:
        """(voltage V, current A) at the terminals for a battery power `power` (W, > 0 discharging)."""
        ocv = self.open_circuit_voltage(soc)
        current = power / ocv
        return ocv - current * self.resistance, current
