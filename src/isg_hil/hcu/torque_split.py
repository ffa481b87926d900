"""Torque split between engine and ISG (section 2.4.2, eq. 9-12)."""

from __future__ import annotations

import math

from isg_hil.jit import compiled


@compiled
def soc_factor(p, soc, engine_max, eline_torque):
    """Upsilon(SoC) of eq. 11: 1 inside [SoC_lm, SoC_hm], towards T_max/T_el below, towards 0 above."""
    if soc < p.hcu_soc_low:
        ratio = engine_max / eline_torque
        return ratio + (1.0 - ratio) * math.exp(p.hcu_soc_k_low * (soc - p.hcu_soc_low))
    if soc > p.hcu_soc_high:
        return math.exp(p.hcu_soc_k_high * (p.hcu_soc_high - soc))
    return 1.0


@compiled
def isg_capability(p, soc, isg_max):
    """T^_isg_max of eq. 12: the ISG motoring capability derated by the battery's SoC."""
    hard_low, hard_high = p.hcu_soc_hard_low, p.hcu_soc_hard_high
    if soc >= hard_high:
        return isg_max
    if soc >= hard_low:
        return isg_max * (soc - hard_low) / (hard_high - hard_low)
    return 0.0


@compiled
def split(demand, eline_target, engine_max, isg_capability, generator_limit):
    """(T_ice, T_isg) of eq. 9 and 10 for the driver demand `demand`.

    eq. 9:  T_ice = min(max(T_el Upsilon, T_dem - T^_isg_max), T_ice_max)
    eq. 10: T_isg = max(min(T_dem - T_ice, T^_isg_max), -T_isg_max)

    One guard is added to eq. 9: the engine never runs above the demand by more than the ISG can
    absorb (T_ice <= T_dem + generator limit). Without it, a low demand with the engine on the
    E-line would saturate eq. 10 and deliver more torque than the driver asked for.
    """
    t_ice = min(max(eline_target, demand - isg_capability), engine_max)
    t_ice = min(t_ice, demand + generator_limit)
    t_isg = max(min(demand - t_ice, isg_capability), -generator_limit)
    return t_ice, t_isg
