"""MCU: applies the HCU's ISG torque request within the machine envelope and the BMS's power
limits; cranks the engine for a start. Safe state: no torque."""

from __future__ import annotations

from isg_hil.plant.battery import Battery
from isg_hil.plant.isg import IsgModel
from isg_hil.signals import HcuCommands, IsgMode


class McuNode:
    def __init__(self, isg: IsgModel | None, battery: Battery):
        self.isg = isg
        self.battery = battery
        self.torque = 0.0
        self.motor_limit = 0.0
        self.generator_limit = 0.0

    def limits(self, omega: float, charge_limit_W: float, discharge_limit_W: float, contactor: bool) -> tuple[float, float]:
        """(motoring, generating) torque limits >= 0: the envelope and the battery power limits."""
        if self.isg is None or not contactor:
            return 0.0, 0.0
        envelope = self.isg.torque_limit(omega)
        if omega < 1.0:
            return envelope, 0.0
        motor = min(envelope, discharge_limit_W * self.battery.eta_discharge / omega)
        generator = min(envelope, charge_limit_W / (self.battery.eta_charge * omega))
        return motor, generator

    def step(self, cmd: HcuCommands, motor_limit: float, generator_limit: float, contactor: bool) -> float:
        """Apply the request within this cycle's `limits` (computed once, also reported as status)."""
        self.motor_limit, self.generator_limit = motor_limit, generator_limit
        if self.isg is None or not contactor or cmd.isg_mode == IsgMode.OFF:
            self.torque = 0.0
        elif cmd.isg_mode == IsgMode.CRANK:
            self.torque = min(self.isg.crank_torque, self.motor_limit)
        else:
            self.torque = min(max(cmd.isg_torque_request, -self.generator_limit), self.motor_limit)
        return self.torque
