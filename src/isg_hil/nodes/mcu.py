"""MCU: applies the HCU's ISG torque request within the machine envelope and the BMS's power
limits; cranks the engine for a start. Safe state: no torque."""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.plant.isg import torque_limit
from isg_hil.signals import IsgMode


@compiled
def mcu_limits(p, s, omega):
    """(motoring, generating) torque limits >= 0 from the envelope and the BMS's power limits of
    this cycle (`s.charge_limit`, `s.discharge_limit`); kept in `s` for the status frames."""
    if not p.has_isg or not s.contactor_closed:
        motor = generator = 0.0
    else:
        envelope = torque_limit(p, omega)
        if omega < 1.0:
            motor, generator = envelope, 0.0
        else:
            motor = min(envelope, s.discharge_limit * p.mcu_efficiency_discharge / omega)
            generator = min(envelope, s.charge_limit / (p.mcu_efficiency_charge * omega))
    s.motor_limit, s.generator_limit = motor, generator


@compiled
def mcu_step(p, s, c):
    """The ISG torque applied (`s.isg_torque`), within this cycle's limits."""
    if not p.has_isg or not s.contactor_closed or c.isg_mode == IsgMode.OFF:
        s.isg_torque = 0.0
    elif c.isg_mode == IsgMode.CRANK:
        s.isg_torque = min(p.mcu_crank_torque_Nm, s.motor_limit)
    else:
        s.isg_torque = min(max(c.isg_torque_request, -s.generator_limit), s.motor_limit)
