"""BMS: reports SoC, terminal voltage and current, and the charge/discharge power limits, which
fall to zero at the hard SoC limits; operates the main contactor. The BMS keeps its contactor
state when HCU commands are lost (opening it under load would be the unsafe choice). An internal
fault (`s.bms_fault_open`, set by a bench scenario) opens it whatever the HCU requests."""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.plant.battery import battery_power, terminal


@compiled
def power_limits(p, s):
    """The (charge W, discharge W) allowed at this SoC, into `s.charge_limit`, `s.discharge_limit`."""
    taper, soc = p.bms_power_taper_soc, s.soc
    s.charge_limit = p.bms_charge_power_max_W * min(1.0, max(0.0, (p.bms_soc_hard_max - soc) / taper))
    s.discharge_limit = p.bms_discharge_power_max_W * min(1.0, max(0.0, (soc - p.bms_soc_hard_min) / taper))


@compiled
def bms_step(p, s, contactor_request, omega):
    """The contactor, and the terminal voltage and current of this cycle's ISG torque."""
    s.contactor_closed = contactor_request and not s.bms_fault_open
    power = battery_power(p, s.isg_torque * omega) if s.contactor_closed else 0.0
    s.bms_voltage, s.bms_current = terminal(p, s.soc, power)
