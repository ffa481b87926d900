"""Regenerative braking strategies of section 3.

REG1: the brake pedal travel sizes the regenerative torque, "only limited by the ISG machine
      torque capacity" (the paper's words).
REG2: REG1, also limited by the allowed depth of discharge (10 %).
REG3: the engine speed sizes it (figure 6): phase 1 when the gas pedal is released, phase 2 when
      the brake switch is on; ISG capacity and DoD limited. It never reads the brake pedal travel.
      Its curves fall to zero towards 1000 rpm so that the engine cannot stall.
REG1/REG2 need no such fade: the HCU asks for regeneration only while the clutch is locked, when
the wheels hold the engine speed, and drops it the cycle the clutch opens (`strategy.hcu_step`;
no stall over the NEDC with either driver). Torques returned are <= 0 (generating).
"""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.maps import curve
from isg_hil.options import RegenMode


@compiled
def derive_regen(p):
    """The top of the DoD window: SoC_lm + the allowed depth of discharge."""
    p.dod_top = p.hcu_soc_low + p.hcu_soc_dod_limit


@compiled
def phase_torque(p, omega, phase):
    """T_reg^1 or T_reg^2 of figure 6 (>= 0, magnitude) at the engine speed omega."""
    ys = p.hcu_regen_phase1_Nm if phase == 1 else p.hcu_regen_phase2_Nm
    return curve(p.hcu_regen_speed_rad_s_n, p.hcu_regen_speed_rad_s, ys, omega)


@compiled
def dod_factor(p, soc):
    """1 well inside the DoD window, falling to 0 at its top (REG2, REG3)."""
    return min(1.0, max(0.0, (p.dod_top - soc) / p.hcu_soc_dod_taper))


@compiled
def regen_torque(p, omega, speed_ratio, brake_switch, beta, generator_limit, soc):
    """The ISG's regenerative torque (<= 0) with the gas pedal released."""
    mode = p.regen
    if mode == RegenMode.OFF:
        return 0.0
    if mode == RegenMode.REG3:
        wanted = phase_torque(p, omega, 2 if brake_switch else 1)
    elif beta > 0.0 and speed_ratio > 0.0:
        wanted = p.hcu_regen_pedal_gain * beta * p.vehicle_brake_force_max_N / speed_ratio
    else:
        wanted = 0.0
    limited = min(wanted, generator_limit)
    if mode == RegenMode.REG2 or mode == RegenMode.REG3:
        limited *= dod_factor(p, soc)
    return -limited
