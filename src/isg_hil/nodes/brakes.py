"""The friction brakes (eq. 4) and, for REG1/REG2, brake blending.

REG1 and REG2 size the regenerative torque from the brake pedal travel (section 3). That only
makes sense with a brake-by-wire system that takes the regenerative force away from the friction
brake, so that the pedal still commands the same total braking: F_brk = max(0, F_brk^max beta -
r_v |T_isg|). This is exactly why UNECE R13-H treats them as part of the service brake (category
B). With REG3 (category A) the friction brake is the plain eq. 4 and the regeneration comes on top.
"""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.options import RegenMode


@compiled
def brake_force(p, beta, regen_torque, speed_ratio):
    """Friction brake force (N): F_brk = F_brk^max beta (eq. 4), less the regenerative force of
    `regen_torque` (<= 0, at the crank) when REG1/REG2 blend."""
    demand = p.vehicle_brake_force_max_N * beta
    blended = p.regen == RegenMode.REG1 or p.regen == RegenMode.REG2
    if blended and regen_torque < 0.0:
        return max(0.0, demand + regen_torque * speed_ratio)
    return demand
