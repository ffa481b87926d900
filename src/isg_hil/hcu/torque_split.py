"""Torque split between engine and ISG (section 2.4.2, eq. 9-12)."""

from __future__ import annotations

import math

from isg_hil import config


def soc_factor(soc: float, c: config.SocControl, engine_max: float, eline: float) -> float:
    """Upsilon(SoC) of eq. 11: 1 inside [SoC_lm, SoC_hm], towards T_max/T_el below, towards 0 above."""
    if soc < c.low:
        ratio = engine_max / eline
        return ratio + (1.0 - ratio) * math.exp(c.k_low * (soc - c.low))
    if soc > c.high:
        return math.exp(c.k_high * (c.high - soc))
    return 1.0


def isg_capability(soc: float, c: config.SocControl, isg_max: float) -> float:
    """T^_isg_max of eq. 12: the ISG motoring capability derated by the battery's SoC."""
    if soc >= c.hard_high:
        return isg_max
    if soc >= c.hard_low:
        return isg_max * (soc - c.hard_low) / (c.hard_high - c.hard_low)
    return 0.0


def split(demand: float, eline_target: float, engine_max: float, isg_capability: float,
          generator_limit: float) -> tuple[float, float]:
    """(T_ice, T_isg) of eq. 9 and 10 for the driver demand `demand`.

    eq. 9:  T_ice = min(max(T_el Upsilon, T_dem - T^_isg_max), T_ice_max)
    eq. 10: T_isg = max(min(T_dem - T_ice, T^_isg_max), -T_isg_max)

    One guard is added to eq. 9: the engine never runs above the demand by more than the ISG can
    absorb (T_ice <= T_dem + generator limit). Without it, a low demand with the engine on the
    E-line would saturate eq. 10 and deliver more torque than the driver asked for.

    A function of scalars only: the compiled loop (`kernel/hcu.py`) compiles this very function.
    """
    t_ice = min(max(eline_target, demand - isg_capability), engine_max)
    t_ice = min(t_ice, demand + generator_limit)
    t_isg = max(min(demand - t_ice, isg_capability), -generator_limit)
    return t_ice, t_isg
