"""Regenerative braking strategies of section 3.

REG1: the brake pedal travel sizes the regenerative torque, "only limited by the ISG machine
      torque capacity" (the paper's words).
REG2: REG1, also limited by the allowed depth of discharge (10 %).
REG3: the engine speed sizes it (figure 6): phase 1 when the gas pedal is released, phase 2 when
      the brake switch is on; ISG capacity and DoD limited. It never reads the brake pedal travel.
      Its curves fall to zero towards 1000 rpm so that the engine cannot stall.
REG1/REG2 need no such fade: the HCU asks for regeneration only while the clutch is locked, when
the wheels hold the engine speed, and drops it the cycle the clutch opens (`HcuStrategy.step`;
no stall over the NEDC with either driver). Torques returned are <= 0 (generating).
"""

from __future__ import annotations

from isg_hil import config
from isg_hil.maps import RPM, Curve


class RegenStrategy:
    def __init__(self, mode: str, hcu: config.Hcu, brake_force_max: float):
        self.mode = mode
        r = hcu.regen
        speeds = [n * RPM for n in r.speed_rpm]
        self.phase1 = Curve(speeds, r.phase1_Nm)
        self.phase2 = Curve(speeds, r.phase2_Nm)
        self.pedal_gain = r.pedal_gain
        self.brake_force_max = brake_force_max
        self.dod_top = hcu.soc.low + hcu.soc.dod_limit
        self.dod_taper = hcu.soc.dod_taper

    def dod_factor(self, soc: float) -> float:
        """1 well inside the DoD window, falling to 0 at its top (REG2, REG3)."""
        return min(1.0, max(0.0, (self.dod_top - soc) / self.dod_taper))

    def torque(self, omega: float, speed_ratio: float, released: bool, brake_switch: bool, beta: float,
               generator_limit: float, soc: float) -> float:
        """ISG regenerative torque (<= 0) for this cycle."""
        if self.mode == "off" or not released:
            return 0.0
        if self.mode == "reg3":
            wanted = self.phase2(omega) if brake_switch else self.phase1(omega)
        elif beta > 0.0 and speed_ratio > 0.0:
            wanted = self.pedal_gain * beta * self.brake_force_max / speed_ratio
        else:
            wanted = 0.0
        limited = min(wanted, generator_limit)
        if self.mode in ("reg2", "reg3"):
            limited *= self.dod_factor(soc)
        return -limited
