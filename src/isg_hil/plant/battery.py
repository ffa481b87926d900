"""The high-voltage battery: eq. 7 (path efficiencies), eq. 8 (state of charge), terminals."""

from __future__ import annotations

from isg_hil.jit import compiled


@compiled
def battery_power(p, mechanical_power):
    """P_batt of eq. 7 for the ISG's mechanical power T omega: times eta_chg when generating (< 0),
    over eta_dis when motoring. dSoC/dt = -P_batt / C_batt (eq. 8)."""
    if mechanical_power < 0.0:
        return mechanical_power * p.mcu_efficiency_charge
    return mechanical_power / p.mcu_efficiency_discharge


@compiled
def derive_battery(p):
    """C_batt as energy (J)."""
    p.capacity_J = p.bms_capacity_Ah * 3600.0 * p.bms_voltage_nominal_V


@compiled
def terminal(p, soc, power):
    """(voltage V, current A) at the terminals for a battery power `power` (W, > 0 discharging)."""
    ocv = p.bms_voltage_nominal_V + p.bms_voltage_per_soc_V * (soc - p.bms_soc_initial)
    current = power / ocv
    return ocv - current * p.bms_resistance_ohm, current
