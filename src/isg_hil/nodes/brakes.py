"""The friction brakes (eq. 4) and, for REG1/REG2, brake blending.

REG1 and REG2 size the regenerative torque from the brake pedal travel (section 3). That only
makes sense with a brake-by-wire system that takes the regenerative force away from the friction
brake, so that the pedal still commands the same total braking: F_brk = max(0, F_brk^max beta -
r_v |T_isg|). This is exactly why UNECE R13-H treats them as part of the service brake (category
B). With REG3 (category A) the friction brake is the plain eq. 4 and the regeneration comes on top.
"""

from __future__ import annotations


class BrakeNode:
    def __init__(self, brake_force_max: float, blended: bool):
        self.brake_force_max = brake_force_max
        self.blended = blended

    def force(self, beta: float, regen_torque: float, speed_ratio: float) -> float:
        """Friction brake force (N) for pedal travel `beta` and the ISG's regenerative torque (<= 0)."""
        demand = self.brake_force_max * beta
        if self.blended and regen_torque < 0.0:
            return max(0.0, demand + regen_torque * speed_ratio)
        return demand
